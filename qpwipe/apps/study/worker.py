"""One run of a study in a worker process: the wipe job headless, its trace and measures."""

from __future__ import annotations

import math
import time
import traceback
from typing import TYPE_CHECKING, Any

import numpy as np

from qpwipe.apps.study.analysis import analyse_trace, filtered_equilibrium
from qpwipe.apps.study.specs import RunOutcome, RunSpec

if TYPE_CHECKING:
    from qpwipe.apps.wipe.job import WipeResult

# q: the joint positions [rad] the stiffness study's side-by-side video draws the arm from
_TRACE_KEYS = ("t", "phase", "q", "p_des", "p_act", "f_des", "f_meas")


def run_spec(spec: RunSpec) -> RunOutcome:
    """Build the run's scenario, run it headless, analyse it; never raises (an exception is a
    ``failed`` outcome with the traceback's last lines). The default runner of
    :func:`qpwipe.apps.study.pool.run_specs` (a module-level function: it pickles)."""
    start = time.perf_counter()
    try:
        from qpwipe.apps.scenario import scenario_from_dict
        from qpwipe.apps.wipe.job import run_wipe

        scenario = scenario_from_dict(spec.scenario_dict())
        result = run_wipe(scenario, out_dir=None, figures=False, progress=None)
        trace, measures = trace_and_measures(result)
        metrics = result.metrics
        return RunOutcome(spec, run_status(metrics), metrics, measures, trace,
                          time.perf_counter() - start)
    except Exception as exc:
        detail = "".join(traceback.format_exception(exc)[-6:])
        return RunOutcome(spec, f"failed: {type(exc).__name__}: {exc}",
                          wall_s=time.perf_counter() - start, error_detail=detail)


def run_status(metrics: dict[str, Any]) -> str:
    """``"fault: <reason>"`` (the task faulted), ``"incomplete"`` (it ended without
    completing: stopped by ``run.max_duration_s`` or interrupted) or ``"ok"``."""
    if metrics.get("fault_reason"):
        return f"fault: {metrics['fault_reason']}"
    if not metrics.get("completed"):
        return "incomplete"
    return "ok"


def trace_and_measures(result: WipeResult) -> tuple[dict[str, Any], dict[str, Any]]:
    """The study's trace of a finished wipe run (the log arrays the figures need, the board
    geometry and, for an impedance run, its reconstructed filtered equilibrium ``p_eq``) and
    its :func:`~qpwipe.apps.study.analysis.analyse_trace` measures.

    Raises:
        TypeError: the run's path is not the config's circle under its trapezoid (the
            measures are defined on that circle only).
    """
    from qpwipe.baselines.impedance import ImpedanceController
    from qpwipe.motion.paths import CircularPath
    from qpwipe.motion.profiles import TrapezoidalProfile

    behaviour = result.behaviour
    arrays = result.log.arrays()
    trace: dict[str, Any] = {k: np.array(arrays[k]) for k in _TRACE_KEYS}
    cfg = behaviour.config
    circle, law = behaviour.path, behaviour.time_law
    if not isinstance(circle, CircularPath) or not isinstance(law, TrapezoidalProfile):
        raise TypeError("the study analyses the config's circle under its trapezoid")
    trace.update(
        centre=np.array(circle.center), radius=float(circle.radius),
        board_R=np.array(behaviour.board_R), normal=np.array(behaviour.normal),
        board_point=np.array(behaviour.board.point),
        wipe_start=float(behaviour.phase_starts.get("WIPE", math.nan)),
        force_ramp_s=float(cfg.force_ramp_s), t_c=float(law.t_c),
        t_f=float(law.t_f), laps=int(cfg.laps),
    )
    ctrl = behaviour.controller
    if isinstance(ctrl, ImpedanceController):
        k_normal = float(ctrl.stiffness_target[2])
        factor = float(ctrl.config.filter_factor)
        depth = trace["f_des"] / k_normal if k_normal > 0.0 else 0.0 * trace["f_des"]
        target = trace["p_des"] - np.outer(depth, trace["normal"])
        ran = ~np.asarray(arrays["safe"], dtype=bool)
        p_eq = filtered_equilibrium(target, factor, ran)
        trace["p_eq"] = p_eq
        # After the last cycle the controller holds x_d[n] = the next filter step.
        last = p_eq[-1].copy() if len(p_eq) else np.zeros(3)
        if len(p_eq) and ran[-1]:
            last += factor * (target[-1] - p_eq[-1])
        check = float(np.linalg.norm(last - ctrl.position_d))
        trace["equilibrium_check_mm"] = check * 1e3
    measures = analyse_trace(trace)
    if "equilibrium_check_mm" in trace:
        measures["equilibrium_reconstruction_error_mm"] = trace["equilibrium_check_mm"]
    return trace, measures
