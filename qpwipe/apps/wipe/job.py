"""The main job: run the wiping task on a backend, log every cycle, and report how it went.

:func:`run_wipe` builds the robot model, the controller (QP or impedance baseline), the coverage
plan of ``[task] pattern`` over the ``[ink]`` (:func:`~qpwipe.apps.wipe.plan.scenario_plan`),
the wiping behaviour and the backend (the simulator's ink grid on the same ink mask) from a
:class:`~qpwipe.apps.scenario.Scenario`, runs the task through
:class:`~qpwipe.realtime.loop.ControlLoop` (lockstep as fast as possible, or paced at 1 kHz),
logs every cycle (:class:`~qpwipe.apps.wipe.log.WipeLog`) and writes into the output folder:

* ``scenario.toml``: the settings of the run (written first, before anything moves);
* ``log.stream``: the per-cycle log streamed during the run, one chunk a second
  (:mod:`~qpwipe.apps.wipe.log_stream`); removed once ``log.npz`` is written, which holds all
  of it (it stays when the process died before, or when it could not be written);
* ``log.npz``: every cycle's time, phase, q, dq, tau, tool position desired and actual, force
  desired, measured and (in simulation) true, solver status and solve time; the board's pose
  (``board_center`` [m] and ``board_rotation``, base frame: the simulator's own board, the
  told one on a robot), the told board's (``told_board_center``, ``told_board_rotation``) and,
  after probing, the estimated board's (``estimated_board_center``,
  ``estimated_board_rotation``); with a simulator's ink, each inked cell's centre
  (``ink_cells_xy`` [m], board frame), side (``ink_cell_m``) and first-wiped time
  (``ink_wiped_t`` [s], NaN for never), so a renderer needs no simulator to draw the ink;
* ``metrics.json``: the figures of merit (see :func:`~qpwipe.apps.wipe.metrics.compute_metrics`),
  written before the log and the figures;
* PNG figures (see :mod:`qpwipe.apps.wipe.plots`);
* on request (``[output] video`` / ``rerun``), after those files: ``run.mp4`` and ``run.rrd``
  (see :func:`qpwipe.apps.render.replay.render_outputs`), their outcome recorded in
  ``metrics.json``.

Before the robot moves the output folder is created and checked writable with room for the
run (:func:`~qpwipe.apps.files.prepare_output_folder`): a bad ``out_dir`` fails then, not
after the run. Every file is written atomically (:mod:`qpwipe.apps.files`), so an interrupted
run leaves readable files of what ran, with the interruption recorded in ``metrics.json``; a
crash or a full disk mid-run leaves ``log.stream`` up to its last complete chunk. A stream
that cannot be written stops the run as a stop request does (the robot gets the hold) and is
reported (``metrics["interrupted"]``, ``metrics["log_stream"]["error"]``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from qpwipe.apps.files import (
    atomic_write,
    check_free_space,
    prepare_output_folder,
    write_json,
    write_npz,
)
from qpwipe.apps.scenario import Scenario, scenario_ink_scene, scenario_to_toml
from qpwipe.apps.wipe.ink_metrics import cleaning_metrics
from qpwipe.apps.wipe.log import WipeLog
from qpwipe.apps.wipe.log_stream import STREAM_NAME, LogStream
from qpwipe.apps.wipe.metrics import (
    board_estimate_metrics,
    check_targets,
    command_losses,
    compute_metrics,
    targets_for,
)
from qpwipe.apps.wipe.plan import scenario_plan
from qpwipe.backends.base import Backend
from qpwipe.baselines.impedance import ImpedanceController
from qpwipe.behaviours.wiping import Board, Phase, WipingBehaviour
from qpwipe.control.controller import Controller
from qpwipe.control.solver import SolveStatus
from qpwipe.realtime.config import LoopConfig, wait_settings
from qpwipe.realtime.hygiene import RealtimeConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.realtime.report import LoopReport, report_from
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

if TYPE_CHECKING:
    from qpwipe.apps.render.live import LiveView


@dataclass
class WipeResult:
    """What :func:`run_wipe` returns.

    Attributes:
        metrics: :func:`~qpwipe.apps.wipe.metrics.compute_metrics` plus run information.
        log: The per-cycle :class:`~qpwipe.apps.wipe.log.WipeLog`.
        behaviour: The state machine (phases, events, fault reason).
        loop_report: The loop's timing report (None if the loop never started).
        out_dir: Where the files went (None when not written).
        backend: The backend the run used (closed).
        output_errors: The files that could not be written at the end, each with why.
    """

    metrics: dict[str, Any]
    log: WipeLog
    behaviour: WipingBehaviour
    loop_report: LoopReport | None
    out_dir: Path | None
    backend: Backend | None = None
    output_errors: list[str] = field(default_factory=list)


def make_backend(scenario: Scenario, robot: RobotModel | None = None) -> Backend:
    """The backend a scenario asks for (``run.backend``); the simulator's ink is the
    ``[ink]`` mask; a Franka robot is checked against ``robot`` (default: the scenario's
    ``[robot]`` model with its pad) before anything moves."""
    if scenario.run.backend == "sim":
        from qpwipe.backends.mujoco.backend import MujocoBackend

        return MujocoBackend(scenario_ink_scene(scenario), scenario.sensor)
    from qpwipe.backends.franka.backend import FrankaBackend

    mode: Literal["ignore", "enforce"] = (
        "enforce" if scenario.run.realtime_config == "enforce" else "ignore"
    )
    model = robot if robot is not None else scenario.robot_model()
    return FrankaBackend(scenario.run.robot_ip, realtime=mode, model=model,
                         connect_timeout_s=scenario.run.connect_timeout_s)


def make_controller(scenario: Scenario, robot: RobotModel) -> Controller | ImpedanceController:
    """The controller a scenario asks for (``run.controller``)."""
    if scenario.run.controller == "impedance":
        return ImpedanceController(robot, scenario.impedance)
    return Controller(robot, scenario.controller)


def true_board(backend: Backend | None) -> Board | None:
    """Where the board really is: a simulator's own board (``board_surface_point``,
    ``board_rotation``), None for a robot, which does not know."""
    point = getattr(backend, "board_surface_point", None)
    rotation = getattr(backend, "board_rotation", None)
    if point is None or rotation is None:
        return None
    p = np.asarray(point, dtype=float)
    return Board((float(p[0]), float(p[1]), float(p[2])),
                 tuple(tuple(float(v) for v in r) for r in np.asarray(rotation).tolist()))


def run_wipe(
    scenario: Scenario | None = None,
    out_dir: str | Path | None = None,
    realtime: bool = False,
    backend: Backend | None = None,
    progress: Callable[[str], None] | None = None,
    figures: bool = True,
    hygiene: RealtimeConfig | None = None,
    log_chunk_cycles: int = 1000,
    view: LiveView | None = None,
) -> WipeResult:
    """Run the wiping task once.

    Args:
        scenario: The settings (defaults when None).
        out_dir: Where to write the log, metrics and figures (nothing written when None).
        realtime: Pace a lockstep simulator at 1 kHz in real time (a robot paces itself).
        backend: Use this backend instead of building one from the scenario; closed at the end.
        progress: Called with one line per phase change and per event (None: silent).
        figures: Write the PNG figures (with ``out_dir``).
        hygiene: Real-time hygiene of the loop (default: the scenario's ``[realtime]``, which
            freezes and disables the GC).
        log_chunk_cycles: Cycles a chunk of ``log.stream`` (with ``out_dir``).
        view: An opened live view (:class:`~qpwipe.apps.render.live.LiveView`), attached to
            the run's log before the loop runs and detached after it; it reads the log from
            its own thread, never from the loop's cycle. The caller closes it.

    Returns:
        A :class:`WipeResult`. An exception or Ctrl-C still writes the files of what ran (the
        interruption recorded in ``metrics["interrupted"]``), then propagates. With
        ``out_dir`` and ``scenario.output.video`` / ``rerun``, a run that was not interrupted
        is then rendered from its written log; the outcome (or the renderer's error) is in
        ``metrics["render"]`` and ``metrics.json``.

    Raises:
        OutputError: ``out_dir`` cannot be written (a file, a folder under a file, read-only,
            too little room); raised before the backend is built and anything moves.
    """
    scenario = scenario if scenario is not None else Scenario()
    plan = scenario_plan(scenario)  # before anything is built: a pattern that cannot fit
    if plan is not None and progress is not None:
        kinds = [t.kind for t in plan.transitions]
        progress(f"  plan: {plan.pattern}, {len(plan.passes)} pass(es), "
                 f"{kinds.count('slide')} slide(s), {kinds.count('lift')} lift(s), "
                 f"{plan.contact_length_m:.3f} m in contact, {plan.planned_time_s():.2f} s "
                 f"(lower bound {plan.time_lower_bound_s():.2f} s)")
    out = Path(out_dir) if out_dir is not None else None
    if out is not None:
        prepare_output_folder(out)
        atomic_write(out / "scenario.toml", lambda p: p.write_text(scenario_to_toml(scenario)))
    robot = scenario.robot_model()
    controller = make_controller(scenario, robot)
    owned = backend is None
    backend = make_backend(scenario, robot) if backend is None else backend
    wall_start = time.perf_counter()
    report: LoopReport | None = None
    interrupted: str | None = None
    stream: LogStream | None = None
    output_errors: list[str] = []
    try:
        # the behaviour gets the board it is told about; the simulator's own is only for the
        # figures of merit
        real = true_board(backend)
        behaviour = WipingBehaviour(controller, scenario.board.board(), scenario.task, plan=plan)
        limit_s = scenario.run.max_duration_s or behaviour.expected_duration_s
        capacity = math.ceil(limit_s / backend.period_s) + 10
        log = WipeLog(capacity, behaviour,
                      true_force=hasattr(backend, "pad_contact_normal_force_n"))
        if out is not None:
            row_bytes = sum(getattr(log, name).nbytes for name in log.field_names) // capacity
            # the stream and log.npz, each the whole log, and the figures
            check_free_space(out, 2 * capacity * row_bytes + 10_000_000)
        coverage = getattr(backend, "coverage", None)
        if coverage is not None:
            log.set_coverage_source(lambda: float(backend.coverage))  # type: ignore[attr-defined]
        last_phase = [-1]
        n_events = [0]

        def hook(cycle: int, state: RobotState, command: TorqueCommand) -> None:
            log.record(cycle, state, command)
            if progress is not None and (behaviour.phase != last_phase[0]
                                         or len(behaviour.events) != n_events[0]):
                for t_event, text in behaviour.events[n_events[0]:]:
                    if not text.startswith("enter "):
                        progress(f"  t={t_event:7.3f} s  {text}")
                if behaviour.phase != last_phase[0]:
                    progress(f"  t={state.t:7.3f} s  phase {behaviour.phase.name}")
                last_phase[0] = int(behaviour.phase)
                n_events[0] = len(behaviour.events)

        fault_stop = [0]

        def should_stop() -> bool:
            if behaviour.done:
                return True
            if behaviour.phase is Phase.FAULT:
                fault_stop[0] += 1
                return fault_stop[0] > 200  # hold 200 ms, then end the run
            return False

        loop = ControlLoop(
            behaviour, backend,
            LoopConfig(realtime=realtime, capacity=capacity,
                       hygiene=hygiene if hygiene is not None else scenario.realtime,
                       **wait_settings(scenario.run.wait)),
            on_cycle=hook,
        )
        if out is not None:
            stream = LogStream(out / STREAM_NAME, log, chunk_rows=log_chunk_cycles,
                               extra_header=_code_names())
            stream.on_error = lambda exc: loop.request_stop()
            stream.start()
        if view is not None:
            shown = real or behaviour.board  # the ink's board: the simulator's own, if any
            view.attach(log, shown.point, shown.R, getattr(backend, "ink", None))
        try:
            report = loop.run(max_cycles=capacity - 5, should_stop=should_stop)
            if report.stop_reason.value in ("signal", "request_stop"):
                interrupted = f"stopped by {report.stop_reason.value}"
                if report.stop_signal is not None:
                    interrupted = f"stopped by signal {report.stop_signal}"
        except BaseException as exc:
            report = report_from(exc)
            interrupted = f"{type(exc).__name__}: {exc}"
            raise
        finally:
            if view is not None:
                view.detach()
            if stream is not None:
                stream.close()
                if stream.error is not None:
                    interrupted = (f"the log stream could not be written ({stream.error}); "
                                   f"the run was stopped ({interrupted or 'at its end'})")
                    if progress is not None:
                        progress(f"  log stream failed: {stream.error}; run stopped")
            metrics = compute_metrics(log, behaviour, robot, backend.period_s,
                                      board_normal=None if real is None else real.normal)
            metrics["board_estimate"] = board_estimate_metrics(behaviour, real)
            if log.has_coverage:
                # the board after the last step: the log's rows hold the state each command
                # answered, before its step
                metrics["coverage"] = float(backend.coverage)  # type: ignore[attr-defined]
            metrics.update(cleaning_metrics(log.arrays(), behaviour,
                                            getattr(backend, "ink", None),
                                            scenario.scene.pad.radius_m))
            metrics["wall_time_s"] = time.perf_counter() - wall_start
            metrics["controller"] = scenario.run.controller
            metrics["backend"] = scenario.run.backend
            metrics["robot"] = robot.name
            metrics["realtime"] = realtime
            metrics["wait"] = scenario.run.wait
            metrics["interrupted"] = interrupted
            metrics["events"] = [(round(t, 4), e) for t, e in behaviour.events[:200]]
            if stream is not None:
                metrics["log_stream"] = {
                    "file": STREAM_NAME, "rows": stream.rows_written,
                    "chunks": stream.chunks_written, "chunk_cycles": stream.chunk_rows,
                    "error": None if stream.error is None else str(stream.error),
                }
            if report is not None:
                metrics.update(command_losses(report, log.t[:log.n], backend))
                s = report.summary(skip_first=100)
                metrics["loop"] = {k: s[k] for k in ("compute_us", "work_us", "plant_us",
                                                     "plant_timed", "period_us", "misses",
                                                     "miss_fraction", "longest_miss_run",
                                                     "late_wakes", "spun_waits", "realtime")
                                   if k in s}
            targets = targets_for(scenario.task.wipe_force_n)
            metrics["targets"] = {key: list(target) for key, target in targets.items()}
            metrics["targets_met"] = check_targets(metrics, targets)
            if out is not None:
                output_errors = write_outputs(out, scenario, log, metrics, backend, figures)
                saved = not any(line.startswith("log.npz") for line in output_errors)
                if stream is not None and stream.error is None and saved:
                    (out / STREAM_NAME).unlink(missing_ok=True)  # log.npz holds it all
    finally:
        if owned:
            backend.close()
    if out is not None and interrupted is None and (scenario.output.video
                                                     or scenario.output.rerun):
        # After every other file is on disk: a failed render loses nothing of the run; its
        # error goes into metrics.json (the CLI exits non-zero on it).
        from qpwipe.apps.render.replay import render_outputs

        if progress is not None:
            progress("  rendering " + " and ".join(
                name for name, on in (("the video", scenario.output.video),
                                      ("the Rerun recording", scenario.output.rerun)) if on))
        metrics["render"] = render_outputs(out, scenario.output)
        write_json(out / "metrics.json", metrics)
    return WipeResult(metrics, log, behaviour, report, out, backend, output_errors)


def _code_names() -> dict[str, list[str]]:
    return {"phase_names": [p.name for p in Phase],
            "status_names": [s.value for s in SolveStatus]}


def write_outputs(out: Path, scenario: Scenario, log: WipeLog, metrics: dict[str, Any],
                  backend: Backend | None, figures: bool = True) -> list[str]:
    """Write scenario.toml, metrics.json, log.npz and the figures into ``out``, each
    atomically and in that order (the small files first); a file that fails does not stop
    the next ones.

    Returns:
        One line per file that could not be written (its name and why); empty when all were.
    """
    failed: list[str] = []

    def attempt(name: str, write: Callable[[], object]) -> None:
        try:
            write()
        except OSError as exc:
            failed.append(f"{name}: {exc}")

    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return [f"{out}: {exc}"]
    attempt("scenario.toml", lambda: atomic_write(
        out / "scenario.toml", lambda p: p.write_text(scenario_to_toml(scenario))))
    attempt("metrics.json", lambda: write_json(out / "metrics.json", metrics))
    arrays = log.arrays()
    arrays["phase_names"] = np.array([p.name for p in Phase])
    arrays["status_names"] = np.array([s.value for s in SolveStatus])
    behaviour = log.behaviour
    board = true_board(backend) or behaviour.board  # the ink's board in a simulation
    arrays["board_center"] = board.point
    arrays["board_rotation"] = board.R
    arrays["told_board_center"] = behaviour.board.point
    arrays["told_board_rotation"] = behaviour.board.R
    if behaviour.board_estimate is not None:
        arrays["estimated_board_center"] = behaviour.board_estimate.board.point
        arrays["estimated_board_rotation"] = behaviour.board_estimate.board.R
    ink = getattr(backend, "ink", None)
    if ink is not None:
        arrays["ink_cells_xy"] = ink.cell_centers()
        arrays["ink_cell_m"] = np.array(ink.cell_m)
        arrays["ink_wiped_t"] = ink.first_wiped_t()
    attempt("log.npz", lambda: write_npz(out / "log.npz", arrays))
    if figures and log.n > 1:
        from qpwipe.apps.wipe import plots  # matplotlib only when figures are drawn

        ink = getattr(backend, "ink", None)
        attempt("figures", lambda: plots.write_run_figures(out, log, log.behaviour, ink,
                                                            atomic_write))
    return failed
