"""The wipe run's figures of merit, computed from its log, and the targets they are held to."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.wipe.log import WipeLog
from qpwipe.behaviours.wiping import Phase, WipingBehaviour
from qpwipe.robot.model import RobotModel

_FORCE_STATS = ("force_rms_error", "force_max", "force_mean", "force_std")


def _force_statistics(f_des: NDArray[np.float64], force: NDArray[np.float64],
                      suffix: str) -> dict[str, float]:
    """RMS error, max, mean and std [N] of a pressing force against its setpoint."""
    return {
        f"force_rms_error{suffix}": float(np.sqrt(np.mean((f_des - force) ** 2))),
        f"force_max{suffix}": float(np.max(force)),
        f"force_mean{suffix}": float(np.mean(force)),
        f"force_std{suffix}": float(np.std(force)),
    }


def compute_metrics(
    log: WipeLog, behaviour: WipingBehaviour, robot: RobotModel, dt: float = 1e-3
) -> dict[str, Any]:
    """The run's figures of merit, computed from the log (independently of the controller).

    Keys: ``tracking_rms_mm`` and ``tracking_max_mm`` (in-plane tool position error during
    WIPE); ``force_rms_error_n``, ``force_max_n``, ``force_mean_n``, ``force_std_n`` (during
    WIPE) from the *true* pressing force, which only a simulator knows (None on a robot), and
    the same four from the measured force (what the controller reads, noise and filter
    included) as ``force_rms_error_measured_n``, ``force_max_measured_n``,
    ``force_mean_measured_n``, ``force_std_measured_n``; ``contact_lost_ms``,
    ``approach_peak_force_n`` (the largest measured force before the circle starts),
    ``coverage``, ``true_force_known`` (the backend gave the true force),
    ``limit_violations`` (cycles with any joint position, velocity, torque or torque-rate
    limit exceeded), ``solver_failures``, ``sim_time_s``,
    ``phases`` (start time of each), ``completed``, ``fault_reason``.
    """
    a = log.arrays()
    n = len(a["t"])
    lim = robot.limits
    wipe = a["phase"] == int(Phase.WIPE)
    normal = behaviour.normal
    err = a["p_des"] - a["p_act"]
    in_plane = err - np.outer(err @ normal, normal)
    e_norm = np.linalg.norm(in_plane, axis=1)
    metrics: dict[str, Any] = {}
    force_keys = [f"{name}{suffix}" for suffix in ("_n", "_measured_n") for name in _FORCE_STATS]
    for key in ("tracking_rms_mm", "tracking_max_mm", *force_keys):
        metrics[key] = None
    if np.any(wipe):
        metrics["tracking_rms_mm"] = float(np.sqrt(np.mean(e_norm[wipe] ** 2)) * 1e3)
        metrics["tracking_max_mm"] = float(np.max(e_norm[wipe]) * 1e3)
        f_des = a["f_des"][wipe]
        metrics.update(_force_statistics(f_des, a["f_meas"][wipe], "_measured_n"))
        if log.has_true_force:
            metrics.update(_force_statistics(f_des, a["f_true"][wipe], "_n"))
    circle_start = behaviour.phase_starts.get("WIPE", math.inf) + behaviour.config.force_ramp_s
    before = a["t"] < circle_start
    metrics["approach_peak_force_n"] = float(np.max(a["f_meas"][before], initial=0.0))
    metrics["contact_lost_ms"] = behaviour.contact_lost_cycles * dt * 1e3
    # A robot backend has no ink model: the coverage is unknown there, not zero.
    has_ink = log.has_coverage
    metrics["coverage"] = (float(a["coverage"][-1]) if n else 0.0) if has_ink else None
    metrics["true_force_known"] = log.has_true_force
    # limits, from the logged state and commands
    tol = 1e-6
    q_bad = np.any((a["q"] > lim.q_max + tol) | (a["q"] < lim.q_min - tol), axis=1)
    dq_bad = np.any(np.abs(a["dq"]) > lim.dq_max + tol, axis=1)
    tau_bad = np.any(np.abs(a["tau"]) > lim.tau_max + tol, axis=1)
    cmd_bad = np.any(np.abs(a["tau_cmd"]) > lim.tau_max + tol, axis=1)
    prev = np.vstack([np.zeros((1, 7)), a["tau_cmd"][:-1]]) if n else np.zeros((0, 7))
    rate_bad = np.any(np.abs(a["tau_cmd"] - prev) > lim.dtau_max * dt + tol, axis=1)
    violations = q_bad | dq_bad | tau_bad | cmd_bad | rate_bad
    metrics["limit_violations"] = int(np.sum(violations))
    metrics["limit_violation_breakdown"] = {
        "position": int(np.sum(q_bad)), "velocity": int(np.sum(dq_bad)),
        "torque": int(np.sum(tau_bad | cmd_bad)), "torque_rate": int(np.sum(rate_bad)),
    }
    diag = getattr(behaviour.controller, "diagnostics", None)
    metrics["solver_failures"] = int(diag.failures) if diag is not None else 0
    metrics["safe_hold_cycles"] = int(np.sum(a["safe"]))
    metrics["sim_time_s"] = float(a["t"][-1]) if n else 0.0
    metrics["cycles"] = n
    metrics["phases"] = dict(behaviour.phase_starts)
    metrics["completed"] = bool(behaviour.done)
    metrics["fault_reason"] = behaviour.fault_reason
    if n and np.any(a["step_us"]):
        metrics["step_us_p50"] = float(np.percentile(a["step_us"], 50))
        metrics["step_us_p99"] = float(np.percentile(a["step_us"], 99))
    return metrics


def targets_for(wipe_force_n: float) -> dict[str, tuple[str, float]]:
    """The targets of a run pressing with ``wipe_force_n`` [N] (issue 15): the true force's RMS
    error within ``max(1 N, 10 %)`` of the setpoint, the approach's peak within 1.5 times it;
    the tracking, contact, coverage, limit and solver targets do not depend on it."""
    return {
        "tracking_rms_mm": ("<=", 1.0),
        "tracking_max_mm": ("<=", 3.0),
        "force_rms_error_n": ("<=", max(1.0, 0.1 * wipe_force_n)),
        "contact_lost_ms": ("==", 0.0),
        "approach_peak_force_n": ("<=", 1.5 * wipe_force_n),
        "coverage": (">=", 0.95),
        "limit_violations": ("==", 0),
        "solver_failures": ("==", 0),
    }


TARGETS = targets_for(10.0)
"""The default scenario's targets (10 N), checked by :func:`check_targets`."""

def check_targets(
    metrics: dict[str, Any], targets: dict[str, tuple[str, float]] | None = None
) -> dict[str, bool | None]:
    """Which of ``targets`` (default :data:`TARGETS`) the metrics meet (None: not measurable on
    this backend: the coverage on a robot, which has no ink model, and the true force's error,
    which only a simulator knows)."""
    ok: dict[str, bool | None] = {}
    for key, (op, bound) in (TARGETS if targets is None else targets).items():
        value = metrics.get(key)
        unknown = {"coverage": "coverage" in metrics,
                   "force_rms_error_n": metrics.get("true_force_known") is False}
        if value is None and unknown.get(key, False):
            ok[key] = None
        elif value is None:
            ok[key] = False
        elif op == "<=":
            ok[key] = value <= bound
        elif op == ">=":
            ok[key] = value >= bound
        else:
            ok[key] = value == bound
    return ok


def format_summary(metrics: dict[str, Any]) -> str:
    """A short table of the metrics against the targets."""
    met = metrics.get("targets_met", {})
    targets = metrics.get("targets") or TARGETS
    lines = [f"{'metric':24s} {'value':>12s}  target"]
    for key, (op, bound) in targets.items():
        value = metrics.get(key)
        text = "n/a" if value is None else (f"{value:.3f}" if isinstance(value, float)
                                             else str(value))
        flag = "n/a" if met.get(key, False) is None else ("ok" if met.get(key) else "MISSED")
        lines.append(f"{key:24s} {text:>12s}  {op} {bound}  {flag}")
    lines.append(f"{'sim_time_s':24s} {metrics.get('sim_time_s', 0.0):12.3f}")
    lines.append(f"{'wall_time_s':24s} {metrics.get('wall_time_s', 0.0):12.3f}")
    hygiene = metrics.get("loop", {}).get("realtime") or {}
    if hygiene.get("refused"):
        refused = "; ".join(f"{name}: {why}" for name, why in hygiene["refused"].items())
        lines.append(f"real-time measures refused (the run went on without them): {refused}")
    if metrics.get("fault_reason"):
        lines.append(f"fault: {metrics['fault_reason']}")
    if metrics.get("interrupted"):
        lines.append(f"interrupted: {metrics['interrupted']}")
    return "\n".join(lines)
