"""The 1 kHz loop, measured (``qpwipe bench``, ``benchmarks/loop_latency.py``).

The wiping task in real time, with and without real-time hygiene.

For each hygiene setting the benchmark runs the wiping task (more laps to fill ``--seconds``)
with qpwipe's QP controller on the MuJoCo backend, paced at 1 kHz in real time by
:class:`qpwipe.loop.ControlLoop`, and reports the cycle period (p50/p99/max, jitter), the
compute latency of ``Controller.step`` (p50/p90/p99/p99.9/max), deadline misses (count and
fraction) and the longest run of consecutive misses (the robot stops after 20). Settings:

* ``full``: GC disabled and frozen, memory locked, pinned to one CPU, SCHED_FIFO 80, and the
  wait before each tick slept in pieces of at most 100 µs (``LoopConfig.sleep_chunk_s``);
* ``one-sleep``: as ``full``, but the wait slept in one piece;
* ``no-rt-sched``: GC disabled and frozen, chunked sleeps, no affinity, no SCHED_FIFO, no
  memory lock;
* ``no-gc``: as ``full``, but the garbage collector left running;
* ``off``: none of the measures (GC running, one sleep per wait).

It also runs ``Controller.step`` alone at full speed on states recorded from the sim (the
throughput ceiling of one core); the states come from the WIPE phase, or from before it when
a run is too short to reach it. With ``--backend franka`` it runs the same loop through
``pylibfranka`` against ``qpwipe stub`` on loopback (see ``--help``).

Usage::

    python benchmarks/loop_latency.py [--seconds 30] [--json PATH] [--configs full off ...]

Prints the figures and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpwipe.backends.mujoco import MujocoBackend
from qpwipe.controller import Controller
from qpwipe.loop import ControlLoop, LoopConfig
from qpwipe.model import RobotModel
from qpwipe.realtime import RealtimeConfig
from qpwipe.scenario import Scenario
from qpwipe.state import RobotState
from qpwipe.wiping import Board, WipingBehaviour


def machine_info() -> dict[str, object]:
    """The machine a benchmark ran on: CPU model, cores, Python and library versions."""
    import platform

    import pinocchio as pin
    import proxsuite

    cpu = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": sys.version.split()[0],
        "platform": platform.platform(),
        "numpy": np.__version__,
        "pinocchio": pin.__version__,
        "proxsuite": proxsuite.__version__,
        "load_average_1min": os.getloadavg()[0],
        "numpy_add7_ns": _numpy_call_ns(),
    }


def _numpy_call_ns() -> float:
    """A speed gauge of the machine at benchmark time: one 7-element ``np.add(out=)`` [ns].

    The controller's step is about a hundred such calls; on these shared machines this figure
    has been seen between 350 and 1000 ns, so compare runs through it."""
    import timeit

    a, b = np.zeros(7), np.ones(7)
    n = 200_000
    best = min(timeit.repeat(lambda: np.add(a, b, out=a), number=n, repeat=5))
    return best / n * 1e9


@dataclass(frozen=True, slots=True)
class Setting:
    """One compared setting: the process hygiene and how the loop sleeps before a tick.

    Attributes:
        hygiene: GC, affinity, SCHED_FIFO and memory lock around the run.
        sleep_chunk_s: ``LoopConfig.sleep_chunk_s`` [s] (None: one sleep per wait).
    """

    hygiene: RealtimeConfig
    sleep_chunk_s: float | None = LoopConfig().sleep_chunk_s


def hygiene_configs() -> dict[str, Setting]:
    """The settings compared, by name (see the module docstring)."""
    cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    cpus = None if cpu is None else {cpu}
    full = RealtimeConfig(disable_gc=True, freeze_gc=True, cpus=cpus, fifo_priority=80,
                          lock_memory=True)
    return {
        "full": Setting(full),
        "one-sleep": Setting(full, sleep_chunk_s=None),
        "no-rt-sched": Setting(RealtimeConfig(disable_gc=True, freeze_gc=True)),
        "no-gc": Setting(RealtimeConfig(disable_gc=False, freeze_gc=False, cpus=cpus,
                                        fifo_priority=80, lock_memory=True)),
        "off": Setting(RealtimeConfig.off(), sleep_chunk_s=None),
    }


def wiping_scenario(seconds: float) -> Scenario:
    """The default scenario with enough laps to keep wiping for most of ``seconds``."""
    base = Scenario()
    laps = max(1, math.ceil((seconds - 10.0) / base.task.lap_duration_s))
    return base.replace("task", laps=laps)


def run_sim(seconds: float, setting: Setting, record_states: int = 0
            ) -> tuple[dict[str, Any], list[RobotState]]:
    """The wiping task for ``seconds`` [s] in real time under ``setting``: the loop's summary
    (and up to ``record_states`` states of the WIPE phase, for :func:`throughput`)."""
    scenario = wiping_scenario(seconds)
    robot = RobotModel(pad=scenario.scene.pad)
    controller = Controller(robot, scenario.controller)
    backend = MujocoBackend(scenario.scene, scenario.sensor)
    point = backend.board_surface_point
    board = Board((float(point[0]), float(point[1]), float(point[2])),
                  tuple(tuple(r) for r in backend.board_rotation.tolist()))
    behaviour = WipingBehaviour(controller, board, scenario.task)
    recorded: list[RobotState] = []
    early: list[RobotState] = []  # states before WIPE, used when the run never wipes

    def hook(cycle: int, state: RobotState, command: Any) -> None:
        if len(recorded) < record_states and behaviour.phase.name == "WIPE":
            recorded.append(state.copy())
        elif len(early) < record_states and not recorded:
            early.append(state.copy())

    loop = ControlLoop(behaviour, backend,
                       LoopConfig(realtime=True, hygiene=setting.hygiene,
                                  sleep_chunk_s=setting.sleep_chunk_s,
                                  capacity=int(seconds * 1000) + 100),
                       on_cycle=hook if record_states else None)
    try:
        report = loop.run(duration_s=seconds)
    finally:
        backend.close()
    summary = report.summary(skip_first=200)
    summary["sleep_chunk_s"] = setting.sleep_chunk_s
    summary["phase_at_end"] = behaviour.phase.name
    summary["solver_failures"] = controller.diagnostics.failures
    summary["throughput_states"] = "WIPE" if recorded else "before WIPE"
    return summary, recorded or early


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
