"""The wipe run's figures of merit, computed from its log, and the targets they are held to."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.wipe.log import WipeLog
from qpwipe.backends.base import Backend
from qpwipe.behaviours.board import Board, PlaneOffset, plane_offset
from qpwipe.behaviours.wiping import Phase, WipingBehaviour
from qpwipe.realtime.report import LoopReport
from qpwipe.robot.model import RobotModel

_FORCE_STATS = ("force_rms_error", "force_max", "force_mean", "force_std")
_CLEANING_KEYS = ("pattern", "ink_cells", "time_to_clean_s", "plan_time_lower_bound_s",
                  "path_length_m", "overwipe")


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
    log: WipeLog, behaviour: WipingBehaviour, robot: RobotModel, dt: float = 1e-3,
    board_normal: NDArray[np.float64] | None = None,
) -> dict[str, Any]:
    """The run's figures of merit, computed from the log (independently of the controller).

    Keys: ``tracking_rms_mm`` and ``tracking_max_mm`` (tool position error during WIPE in the
    plane of the board of normal ``board_normal``, the real board's in a simulation; None:
    the board the behaviour wiped, ``behaviour.surface``); ``force_rms_error_n``,
    ``force_max_n``, ``force_mean_n``, ``force_std_n`` (during
    WIPE) from the *true* pressing force, which only a simulator knows (None on a robot), and
    the same four from the measured force (what the controller reads, noise and filter
    included) as ``force_rms_error_measured_n``, ``force_max_measured_n``,
    ``force_mean_measured_n``, ``force_std_measured_n``; ``contact_lost_ms``,
    ``approach_peak_force_n`` (the largest measured force before the circle starts, the
    probes' touches included), ``coverage``, ``true_force_known`` (the backend gave the true
    force), ``limit_violations`` (cycles with any joint position, velocity, torque or
    torque-rate limit exceeded), ``solver_failures``, ``sim_time_s``,
    ``phases`` (start time of each), ``completed``, ``fault_reason``.
    """
    a = log.arrays()
    n = len(a["t"])
    lim = robot.limits
    wipe = a["phase"] == int(Phase.WIPE)
    normal = behaviour.normal if board_normal is None else np.asarray(board_normal, dtype=float)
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


SUCCESS_RATE_TOLERANCE = 0.95
"""Franka's tolerance of lost commands: libfranka's ``examples/communication_test.cpp`` warns
"MANY PACKETS GOT LOST!" when the robot's mean ``control_command_success_rate`` is below 0.95
(and "THIS SETUP IS PROBABLY NOT SUFFICIENT FOR FCI!" below 0.90). The same share bounds the
skipped states and the late commands (each at most 5 % of the states)."""
CONSECUTIVE_LOST_LIMIT = 20
"""Commands lost in a row after which the robot stops with
``communication_constraints_violation`` (Franka's "Minimum system and network requirements":
"after 20 consecutively dropped packets, your robot will stop")."""
_OFFSET_WINDOW = 100
"""Cycles over which the robot's clock is aligned with this computer's (a 0.1 s window keeps a
100 ppm clock drift under 10 us, and follows a stub that resets its schedule after a stall)."""


def _late_against_robot_clock(report: LoopReport, robot_t: NDArray[np.float64]) -> int | None:
    """Commands that left more than one period after their state arrived, the arrival taken
    from the robot's clock (``RobotState.t``) aligned with this computer's by the earliest read
    return in each window of :data:`_OFFSET_WINDOW` cycles (a read that waited returns as the
    state arrives). None when the report's arrays do not cover the log's rows."""
    m = min(len(robot_t), report.recorded)
    if report.first_cycle != 0 or m == 0:
        return None
    read_end = (report.start_ns[:m] + report.read_ns[:m]).astype(np.float64)
    sent = read_end + report.compute_ns[:m] + report.write_ns[:m]
    offset = read_end - robot_t[:m] * 1e9
    windows = -(-m // _OFFSET_WINDOW)
    padded = np.full(windows * _OFFSET_WINDOW, np.inf)
    padded[:m] = offset
    floor = np.repeat(padded.reshape(windows, _OFFSET_WINDOW).min(axis=1), _OFFSET_WINDOW)[:m]
    arrival = robot_t[:m] * 1e9 + floor
    return int(np.sum(sent - arrival > report.nominal_period_ns))


def command_losses(report: LoopReport, robot_t: NDArray[np.float64], backend: Backend
                   ) -> dict[str, Any]:
    """What was lost between the controller and the robot, for ``metrics.json``.

    Keys:
        ``skipped_states``: states the robot sent that were never answered (a robot: from
            libfranka's durations, ``FrankaBackend.missed_states``, else the gaps in the
            state's clock; a simulator paced at 1 kHz: ticks dropped by the loop);
        ``late_commands``: commands that left more than one period after their state arrived
            (a robot: the arrival from the robot's clock, see :func:`_late_against_robot_clock`;
            otherwise cycles past their deadline, ``lateness > 0``). A robot's clock keeps
            time; the robot stub's falls behind on an overloaded host, and then states arrive
            late through no fault of this side and count here too;
        ``command_success_rate``: this side's share of the robot's states answered in time,
            ``(cycles - late_commands) / (cycles + skipped_states)``;
        ``control_command_success_rate``: the robot's own figure, ``{"min", "mean",
            "samples"}`` over the motion's states (a Franka backend; None otherwise);
        ``longest_miss_run``: the longest run of ticks without an on-time command;
        ``loss_warnings``: which of these are beyond Franka's tolerance
            (:data:`SUCCESS_RATE_TOLERANCE`, :data:`CONSECUTIVE_LOST_LIMIT`), one line each.
    """
    cycles = report.cycles
    skipped = getattr(backend, "missed_states", None)
    if not isinstance(skipped, int):
        skipped = report.skipped_ticks
    late: int | None = None
    if backend.paces_itself:
        late = _late_against_robot_clock(report, robot_t)
    if late is None:
        late = int(np.sum(report.lateness_ns > 0))
    states = cycles + skipped
    rate = (cycles - late) / states if states else None
    robot_rate: dict[str, Any] | None = None
    if getattr(backend, "success_rate_samples", 0):
        robot_rate = {"min": backend.success_rate_min,  # type: ignore[attr-defined]
                      "mean": backend.success_rate_mean,  # type: ignore[attr-defined]
                      "samples": backend.success_rate_samples}  # type: ignore[attr-defined]
    losses: dict[str, Any] = {
        "skipped_states": int(skipped),
        "late_commands": int(late),
        "command_success_rate": rate,
        "control_command_success_rate": robot_rate,
        "longest_miss_run": report.longest_miss_run,
    }
    losses["loss_warnings"] = loss_warnings(losses, states)
    return losses


def loss_warnings(losses: dict[str, Any], states: int) -> list[str]:
    """The figures of :func:`command_losses` beyond Franka's tolerance, one line each."""
    share = 1.0 - SUCCESS_RATE_TOLERANCE
    source = ("Franka's tolerance: libfranka's communication_test warns below a "
              f"{SUCCESS_RATE_TOLERANCE} success rate")
    warnings = []
    for key, what in (("skipped_states", "states skipped (never answered)"),
                      ("late_commands", "commands late")):
        count = losses.get(key) or 0
        if states and count / states > share:
            warnings.append(f"{count} {what}, {count / states:.1%} of {states} states: above "
                            f"{share:.0%} ({source})")
    rate = losses.get("command_success_rate")
    if rate is not None and rate < SUCCESS_RATE_TOLERANCE:
        warnings.append(f"command success rate (this side) {rate:.3f} < "
                        f"{SUCCESS_RATE_TOLERANCE} ({source})")
    robot = losses.get("control_command_success_rate")
    if robot is not None and robot["mean"] < SUCCESS_RATE_TOLERANCE:
        warnings.append(f"the robot's control_command_success_rate: mean {robot['mean']:.3f}, "
                        f"min {robot['min']:.3f} < {SUCCESS_RATE_TOLERANCE} ({source})")
    run = losses.get("longest_miss_run") or 0
    if run >= CONSECUTIVE_LOST_LIMIT // 2:
        warnings.append(f"{run} ticks in a row without an on-time command: the robot stops "
                        f"after {CONSECUTIVE_LOST_LIMIT} (communication_constraints_violation)")
    return warnings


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
    for key in _CLEANING_KEYS:  # the cleaning figures (qpwipe.apps.wipe.ink_metrics)
        value = metrics.get(key)
        if value is not None:
            text = f"{value:12.3f}" if isinstance(value, float) else f"{value!s:>12s}"
            lines.append(f"{key:24s} {text}")
    hygiene = metrics.get("loop", {}).get("realtime") or {}
    if hygiene.get("refused"):
        refused = "; ".join(f"{name}: {why}" for name, why in hygiene["refused"].items())
        lines.append(f"real-time measures refused (the run went on without them): {refused}")
    if "skipped_states" in metrics:
        rate = metrics.get("command_success_rate")
        robot = metrics.get("control_command_success_rate")
        lines.append(f"{'skipped_states':24s} {metrics['skipped_states']:12d}")
        lines.append(f"{'late_commands':24s} {metrics['late_commands']:12d}")
        lines.append(f"{'command_success_rate':24s} "
                     f"{'n/a' if rate is None else f'{rate:.4f}':>12s}  (this side)")
        if robot is not None:
            lines.append(f"{'robot success rate':24s} {robot['mean']:12.4f}  mean (min "
                         f"{robot['min']:.4f}, control_command_success_rate)")
        for warning in metrics.get("loss_warnings", []):
            lines.append(f"WARNING: {warning}")
    stream = metrics.get("log_stream") or {}
    if stream.get("error"):
        lines.append(f"log stream failed after {stream['rows']} cycles: {stream['error']}")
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
