"""The wipe run's figures of merit, computed from its log, and the targets they are held to."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.wipe.log import WipeLog
from qpwipe.behaviours.board import Board, PlaneOffset, plane_offset
from qpwipe.behaviours.wiping import Phase, WipingBehaviour
from qpwipe.robot.model import RobotModel


def compute_metrics(
    log: WipeLog, behaviour: WipingBehaviour, robot: RobotModel, dt: float = 1e-3,
    board_normal: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """The run's figures of merit, computed from the log (independently of the controller).

    Keys: ``tracking_rms_mm`` and ``tracking_max_mm`` (tool position error during WIPE in the
    plane of the board of normal ``board_normal``, the real board's in a simulation; None:
    the board the behaviour wiped, ``behaviour.surface``), ``force_rms_error_n`` and
    ``force_max_n`` (during WIPE), ``force_mean_n``, ``force_std_n``, ``contact_lost_ms``,
    ``approach_peak_force_n`` (the largest force before the circle starts), ``coverage``,
    ``limit_violations`` (cycles with any joint position, velocity, torque or torque-rate limit
    exceeded), ``solver_failures``, ``sim_time_s``, ``phases`` (start time of each),
    ``completed``, ``fault_reason``.
    """
    a = log.arrays()
    n = len(a["t"])
    lim = robot.limits
    wipe = a["phase"] == int(Phase.WIPE)
    normal = behaviour.normal if board_normal is None else np.asarray(board_normal, dtype=float)
    err = a["p_des"] - a["p_act"]
    in_plane = err - np.outer(err @ normal, normal)
    e_norm = np.linalg.norm(in_plane, axis=1)
    f_err = a["f_des"] - a["f_meas"]
    metrics: dict[str, Any] = {}
    if np.any(wipe):
        metrics["tracking_rms_mm"] = float(np.sqrt(np.mean(e_norm[wipe] ** 2)) * 1e3)
        metrics["tracking_max_mm"] = float(np.max(e_norm[wipe]) * 1e3)
        metrics["force_rms_error_n"] = float(np.sqrt(np.mean(f_err[wipe] ** 2)))
        metrics["force_max_n"] = float(np.max(a["f_meas"][wipe]))
        metrics["force_mean_n"] = float(np.mean(a["f_meas"][wipe]))
        metrics["force_std_n"] = float(np.std(a["f_meas"][wipe]))
    else:
        for key in ("tracking_rms_mm", "tracking_max_mm", "force_rms_error_n", "force_max_n",
                    "force_mean_n", "force_std_n"):
            metrics[key] = None
    circle_start = behaviour.phase_starts.get("WIPE", math.inf) + behaviour.config.force_ramp_s
    before = a["t"] < circle_start
    metrics["approach_peak_force_n"] = float(np.max(a["f_meas"][before], initial=0.0))
    metrics["contact_lost_ms"] = behaviour.contact_lost_cycles * dt * 1e3
    # A robot backend has no ink model: the coverage is unknown there, not zero.
    has_ink = log.has_coverage
    metrics["coverage"] = (float(a["coverage"][-1]) if n else 0.0) if has_ink else None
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


def _offset_figures(offset: PlaneOffset) -> dict[str, float]:
    return {"height_mm": offset.height_m * 1e3, "tilt_deg": math.degrees(offset.tilt_rad),
            "tilt_x_deg": math.degrees(offset.tilt_x_rad),
            "tilt_y_deg": math.degrees(offset.tilt_y_rad)}


def board_estimate_metrics(behaviour: WipingBehaviour,
                           true_board: Board | None = None) -> dict[str, Any] | None:
    """What the probes found (None without probes, or before they all touched).

    Keys: ``estimated`` (the estimated plane against the told board: ``height_mm`` along the
    told normal through its centre, ``tilt_deg`` and its parts ``tilt_x_deg``, ``tilt_y_deg``
    about the told in-plane axes); with ``true_board`` (a simulator's), ``true`` (the same
    figures of the real board) and ``error`` (the estimate against the real board:
    ``height_mm``, the difference of the heights, and ``tilt_deg``, the angle between the
    normals), else None for both; ``probes_m`` (the pad centre at each touch, base frame),
    ``residual_mm`` (RMS of the touches off their plane), ``rim_offset_mm`` (the pad rim's
    correction), ``surface_point_m`` and ``normal`` of the estimate, and ``planning_us`` (each
    piece of the stroke's planning on it).
    """
    estimate = behaviour.board_estimate
    if estimate is None:
        return None
    told = behaviour.board
    offset = estimate.offset
    out: dict[str, Any] = {
        "estimated": _offset_figures(offset), "true": None, "error": None,
        "probes_m": estimate.contacts.tolist(), "residual_mm": estimate.residual_m * 1e3,
        "rim_offset_mm": estimate.rim_offset_m * 1e3,
        "surface_point_m": estimate.board.point.tolist(),
        "normal": estimate.board.normal.tolist(),
        "planning_us": [round(v, 1) for v in behaviour.planning_us],
    }
    if true_board is not None:
        real = plane_offset(told, true_board)
        cos = float(np.clip(estimate.board.normal @ true_board.normal, -1.0, 1.0))
        out["true"] = _offset_figures(real)
        out["error"] = {"height_mm": (offset.height_m - real.height_m) * 1e3,
                        "tilt_deg": math.degrees(math.acos(cos))}
    return out


TARGETS = {
    "tracking_rms_mm": ("<=", 1.0),
    "tracking_max_mm": ("<=", 3.0),
    "force_rms_error_n": ("<=", 1.0),
    "contact_lost_ms": ("==", 0.0),
    "approach_peak_force_n": ("<=", 15.0),
    "coverage": (">=", 0.95),
    "limit_violations": ("==", 0),
    "solver_failures": ("==", 0),
}
"""The default scenario's targets (issue 4), checked by :func:`check_targets`."""


def check_targets(metrics: dict[str, Any]) -> dict[str, bool | None]:
    """Which of :data:`TARGETS` the metrics meet (None: not measurable on this backend, e.g.
    the coverage on a robot, which has no ink model)."""
    ok: dict[str, bool | None] = {}
    for key, (op, bound) in TARGETS.items():
        value = metrics.get(key)
        if value is None and key == "coverage" and "coverage" in metrics:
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
    lines = [f"{'metric':24s} {'value':>12s}  target"]
    for key, (op, bound) in TARGETS.items():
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
    estimate = metrics.get("board_estimate")
    if estimate:
        e = estimate["estimated"]
        line = (f"board estimate: {e['height_mm']:+.2f} mm, tilted {e['tilt_deg']:.2f} deg "
                "from the told board")
        if estimate.get("error"):
            err = estimate["error"]
            line += f"; off the real one by {err['height_mm']:+.2f} mm, {err['tilt_deg']:.3f} deg"
        lines.append(line)
    if metrics.get("fault_reason"):
        lines.append(f"fault: {metrics['fault_reason']}")
    if metrics.get("interrupted"):
        lines.append(f"interrupted: {metrics['interrupted']}")
    return "\n".join(lines)
