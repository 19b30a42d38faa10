"""The loop benchmark's runs: each setting in real time, in rounds, summarised.

Every run records, besides :meth:`~qpwipe.realtime.report.LoopReport.summary`, the time the
hypervisor gave this VM's vCPUs to other tenants during it (``steal_ms``, the ``steal`` column
of ``/proc/stat``, summed over the CPUs), and the work (read end to the command's submit) of its
first cycle (``first_cycle_work_us``), which the percentiles leave out; the loop warms the
controller up before it (``LoopConfig.warm_up_steps``). The task runs also record the cycles on
which the behaviour logged an event, its transitions, with their compute and work
(``event_cycles``; ``event_compute_max_us``, their maximum after the first cycle;
:func:`event_cycles`); the hook that counts the events adds about 0.1-0.3 µs to a cycle's
``hook`` time.

With ``rounds`` R each setting runs R times for ``seconds / R``, the settings taking turns (in a
rotating order), so that a change of the shared host's speed hits them alike; the rounds of a
setting are merged (:func:`qpwipe.realtime.report.merge_reports`). Each round's machine gauge
(:func:`qpwipe.apps.machine.numpy_call_ns`) is recorded.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpwipe.apps.bench.host import _ClockOnly, _FixedWorkController, _SpinController
from qpwipe.apps.bench.settings import Setting, loop_config, loop_settings
from qpwipe.apps.bench.signals import BenchmarkSignals
from qpwipe.apps.bench.targets import target_verdicts
from qpwipe.apps.machine import cpu_steal_ms, numpy_call_ns
from qpwipe.apps.scenario import Scenario
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours.wiping import WipingBehaviour
from qpwipe.control.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.realtime.loop import ControlLoop
from qpwipe.realtime.report import LoopReport, StopReason, merge_reports
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState


def wiping_scenario(seconds: float) -> Scenario:
    """The default scenario with enough laps to keep wiping for most of ``seconds``."""
    base = Scenario()
    laps = max(1, math.ceil((seconds - 10.0) / base.task.lap_duration_s))
    return base.replace("task", laps=laps)


@dataclass(slots=True)
class SimRun:
    """One real-time run of the wiping task (:func:`run_sim`)."""

    report: LoopReport
    phase_at_end: str
    solver_failures: int
    states: list[RobotState]
    states_from: str
    """``"WIPE"``, or ``"before WIPE"`` when the run was too short to reach it."""
    events: list[dict[str, Any]] = field(default_factory=list)
    """The cycles of the behaviour's transitions (:func:`event_cycles`)."""


def run_sim(seconds: float, setting: Setting, record_states: int = 0) -> SimRun:
    """The wiping task for ``seconds`` [s] in real time under ``setting``, recording up to
    ``record_states`` states (of the WIPE phase when it gets there) for :func:`throughput`;
    the host baseline instead when ``setting.host_work_s`` is set."""
    if setting.host_work_s is not None:
        return _run_host(seconds, setting, setting.host_work_s)
    scenario = wiping_scenario(seconds)
    robot = scenario.robot_model()
    controller = Controller(robot, scenario.controller)
    backend = MujocoBackend(scenario.scene, scenario.sensor)
    behaviour = WipingBehaviour(controller, scenario.board.board(), scenario.task)  # as told
    recorded: list[RobotState] = []
    early: list[RobotState] = []
    config = loop_config(seconds, setting)
    # the behaviour's event count after each cycle: the cycles of its transitions
    event_counts = np.zeros(config.capacity, dtype=np.int32)
    event_counts.fill(0)  # fault its pages in now, not in the hook
    counts = event_counts.data
    capacity = config.capacity
    events = behaviour.events

    def hook(cycle: int, state: RobotState, command: Any) -> None:
        count_events(cycle, state, command)
        if len(recorded) < record_states and behaviour.phase.name == "WIPE":
            recorded.append(state.copy())
        elif len(early) < record_states and not recorded:
            early.append(state.copy())

    def count_events(cycle: int, state: RobotState, command: Any) -> None:
        if cycle < capacity:
            counts[cycle] = len(events)

    loop = ControlLoop(behaviour, backend, config,
                       on_cycle=hook if record_states else count_events)
    try:
        report = loop.run(duration_s=seconds)
    finally:
        backend.close()
    return SimRun(report, behaviour.phase.name, controller.diagnostics.failures,
                  recorded or early, "WIPE" if recorded else "before WIPE",
                  event_cycles(report, event_counts, events))


def event_cycles(report: LoopReport, event_counts: Any, events: list[tuple[float, str]]
                 ) -> list[dict[str, Any]]:
    """The cycles on which the behaviour logged events (its transitions: a new phase, the
    contact, the lift-off), each with its events and its compute and work [µs].

    Args:
        report: The run's report; its arrays must hold every cycle (``first_cycle`` 0).
        event_counts: ``len(behaviour.events)`` after each cycle, by cycle index.
        events: The behaviour's events.
    """
    if report.first_cycle != 0:
        raise QpwipeValueError("event_cycles needs a report that holds every cycle of its run")
    n = min(report.recorded, len(event_counts))
    counts = np.asarray(event_counts[:n])
    previous = np.concatenate(([0], counts[:-1]))
    return [
        {
            "cycle": int(cycle),
            "events": [text for _, text in events[int(previous[cycle]):int(counts[cycle])]],
            "compute_us": float(report.compute_ns[cycle]) * 1e-3,
            "work_us": float(report.work_ns[cycle]) * 1e-3,
        }
        for cycle in np.nonzero(counts != previous)[0]
    ]


def _run_host(seconds: float, setting: Setting, work_s: float) -> SimRun:
    """The host baseline for ``seconds`` [s] under ``setting`` (:mod:`qpwipe.apps.bench.host`)."""
    controller = (_FixedWorkController(work_s) if setting.host_fixed_work
                  else _SpinController(work_s))
    loop = ControlLoop(controller, _ClockOnly(), loop_config(seconds, setting))
    return SimRun(loop.run(duration_s=seconds), "-", 0, [], "-")


def run_settings(
    seconds: float, names: list[str], rounds: int = 1, skip_first: int = 200,
    record_states: int = 2000, signals: BenchmarkSignals | None = None,
) -> tuple[dict[str, dict[str, Any]], list[RobotState]]:
    """Each named setting for ``seconds`` [s] in all, in ``rounds`` turns; the first
    ``skip_first`` cycles of every run are left out of the percentiles. Returns the summaries
    by name and the states recorded for :func:`throughput`.

    A run stopped by SIGINT or SIGTERM (the loop's clean stop) ends the benchmark: no further
    run starts, and the summaries cover the settings that ran, the interrupted run included
    (its summary's ``stop_reason`` is ``"signal"``; ``rounds_run`` and ``interrupted`` say
    what ran). With ``signals`` (:class:`~qpwipe.apps.bench.signals.BenchmarkSignals`), a
    signal received between runs does the same, and a loop run's signal is recorded there."""
    settings = loop_settings()
    unknown = [name for name in names if name not in settings]
    if unknown:
        raise QpwipeValueError(f"unknown settings {unknown}; choose from {list(settings)}")
    if rounds < 1 or seconds / rounds <= skip_first * 1e-3:
        raise QpwipeValueError(
            f"rounds must be >= 1 with seconds / rounds > {skip_first * 1e-3} s, got "
            f"{rounds} rounds of {seconds} s"
        )
    runs: dict[str, list[SimRun]] = {name: [] for name in names}
    gauges: dict[str, list[float]] = {name: [] for name in names}
    steals: dict[str, list[float | None]] = {name: [] for name in names}
    states: list[RobotState] = []
    order = [name for r in range(rounds)
             for name in names[r % len(names):] + names[:r % len(names)]]
    stopped = False
    for name in order:
        gauge = numpy_call_ns(repeat=3)
        steal_before = cpu_steal_ms()
        if signals is not None and signals.signum is not None:
            stopped = True
            break
        gauges[name].append(gauge)
        run = run_sim(seconds / rounds, settings[name], 0 if states else record_states)
        steal_after = cpu_steal_ms()
        steals[name].append(None if steal_before is None or steal_after is None
                            else steal_after - steal_before)
        states = states or run.states
        runs[name].append(run)
        if signals is not None:
            signals.note(run.report.stop_signal)
        if run.report.stop_reason is StopReason.SIGNAL:
            stopped = True
            break
    summaries: dict[str, dict[str, Any]] = {}
    for name in names:
        if not runs[name]:
            continue
        merged = merge_reports([run.report for run in runs[name]], skip_first=skip_first)
        summary = merged.summary()
        summary["rounds"] = rounds
        summary["rounds_run"] = len(runs[name])
        summary["interrupted"] = stopped
        summary["sleep_chunk_s"] = settings[name].sleep_chunk_s
        summary["spin_margin_s"] = settings[name].spin_margin_s
        summary["late_wake_spin_s"] = settings[name].late_wake_spin_s
        summary["late_wake_spin_max_s"] = (
            None if settings[name].late_wake_spin_s is None
            else loop_config(seconds, settings[name]).late_wake_spin_max_s
        )
        summary["phases_at_end"] = [run.phase_at_end for run in runs[name]]
        summary["solver_failures"] = sum(run.solver_failures for run in runs[name])
        summary["numpy_add7_ns"] = gauges[name]
        summary["steal_ms"] = steals[name]
        # each round's first cycle: what a robot's first command waits for (after the warm-up)
        summary["first_cycle_work_us"] = [
            float(run.report.work_ns[0]) * 1e-3 if run.report.recorded else None
            for run in runs[name]
        ]
        summary["host_work_s"] = settings[name].host_work_s
        summary["host_fixed_work"] = settings[name].host_fixed_work
        # the transitions' cycles (planned ahead: no re-planning on them);
        # the maximum leaves out the first cycle, which first_cycle_work_us covers
        summary["event_cycles"] = [run.events for run in runs[name]]
        event_compute = [e["compute_us"] for run in runs[name] for e in run.events
                         if e["cycle"] > 0]
        summary["event_compute_max_us"] = max(event_compute) if event_compute else None
        summary["targets"] = target_verdicts(summary)
        summaries[name] = summary
    return summaries, states


def throughput(states: list[RobotState], seconds: float = 3.0) -> dict[str, float]:
    """``Controller.step`` alone, back to back on recorded contact states."""
    robot = RobotModel()
    ctrl = Controller(robot)
    ctrl.enter_contact(np.eye(3), 10.0)
    pose = robot.tool_pose(states[0].q)
    ctrl.tracking.set_reference(pose.translation, np.array([0.1, 0.0, 0.0]),
                                rotation=pose.rotation)
    n = 0
    start = time.perf_counter()
    deadline = start + seconds
    while time.perf_counter() < deadline:
        for state in states:
            ctrl.step(state)
        n += len(states)
    elapsed = time.perf_counter() - start
    return {"steps": n, "seconds": elapsed, "steps_per_s": n / elapsed,
            "mean_step_us": elapsed / n * 1e6}
