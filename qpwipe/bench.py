"""The 1 kHz loop, measured (``qpwipe bench``, ``benchmarks/loop_latency.py``).

The wiping task in real time, with and without real-time hygiene.

For each hygiene setting the benchmark runs the wiping task (more laps to fill ``--seconds``)
with qpwipe's QP controller on the MuJoCo backend, paced at 1 kHz in real time by
:class:`qpwipe.loop.ControlLoop`, and reports the cycle period (p50/p99/max, jitter), the
compute latency of ``Controller.step`` (p50/p90/p99/p99.9/max), deadline misses (count and
fraction) and the longest run of consecutive misses (the robot stops after 20). Settings:

* ``full``: GC disabled and frozen, memory locked, pinned to one CPU, SCHED_FIFO 80;
* ``no-rt-sched``: GC disabled and frozen, no affinity, no SCHED_FIFO, no memory lock;
* ``no-gc``: affinity, SCHED_FIFO and memory lock, but the garbage collector left running;
* ``off``: none of the measures.

It also runs ``Controller.step`` alone at full speed on states recorded from the sim (the
throughput ceiling of one core). With ``--backend franka`` it runs the same loop through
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


def hygiene_configs() -> dict[str, RealtimeConfig]:
    """The hygiene settings compared, by name."""
    cpu = max(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    cpus = None if cpu is None else {cpu}
    return {
        "full": RealtimeConfig(disable_gc=True, freeze_gc=True, cpus=cpus, fifo_priority=80,
                               lock_memory=True),
        "no-rt-sched": RealtimeConfig(disable_gc=True, freeze_gc=True),
        "no-gc": RealtimeConfig(disable_gc=False, freeze_gc=False, cpus=cpus, fifo_priority=80,
                                lock_memory=True),
        "off": RealtimeConfig.off(),
    }


def wiping_scenario(seconds: float) -> Scenario:
    """The default scenario with enough laps to keep wiping for most of ``seconds``."""
    base = Scenario()
    laps = max(1, math.ceil((seconds - 10.0) / base.task.lap_duration_s))
    return base.replace("task", laps=laps)


def run_sim(seconds: float, hygiene: RealtimeConfig, record_states: int = 0
            ) -> tuple[dict[str, Any], list[RobotState]]:
    scenario = wiping_scenario(seconds)
    robot = RobotModel(pad=scenario.scene.pad)
    controller = Controller(robot, scenario.controller)
    backend = MujocoBackend(scenario.scene, scenario.sensor)
    point = backend.board_surface_point
    board = Board((float(point[0]), float(point[1]), float(point[2])),
                  tuple(tuple(r) for r in backend.board_rotation.tolist()))
    behaviour = WipingBehaviour(controller, board, scenario.task)
    recorded: list[RobotState] = []

    def hook(cycle: int, state: RobotState, command: Any) -> None:
        if len(recorded) < record_states and behaviour.phase.name == "WIPE":
            recorded.append(state.copy())

    loop = ControlLoop(behaviour, backend,
                       LoopConfig(realtime=True, hygiene=hygiene,
                                  capacity=int(seconds * 1000) + 100),
                       on_cycle=hook if record_states else None)
    try:
        report = loop.run(duration_s=seconds)
    finally:
        backend.close()
    summary = report.summary(skip_first=200)
    summary["phase_at_end"] = behaviour.phase.name
    summary["solver_failures"] = controller.diagnostics.failures
    return summary, recorded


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
