"""The 1 kHz loop through the hardware path: pylibfranka against ``qpwipe stub`` on loopback.

Used by ``qpwipe bench --backend franka`` (``benchmarks/loop_latency.py --backend franka``).
The stub runs in its own process (pylibfranka holds the GIL while it blocks, so client and
robot cannot share one), simulates the whiteboard scene in MuJoCo and paces states at 1 kHz;
qpwipe's loop runs the wiping task with the QP controller through :class:`FrankaBackend`.
"""

from __future__ import annotations

import math
from typing import Any

from qpwipe.apps.scenario import Scenario
from qpwipe.apps.stub_process import StubProcess
from qpwipe.backends.franka.backend import FrankaBackend
from qpwipe.backends.franka.stub import StubConfig
from qpwipe.behaviours.wiping import WipingBehaviour
from qpwipe.control.controller import Controller
from qpwipe.errors import BackendError
from qpwipe.realtime.config import LoopConfig
from qpwipe.realtime.hygiene import RealtimeConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.realtime.report import LoopReport, report_from


def run_franka_benchmark(
    seconds: float,
    hygiene: RealtimeConfig | None = None,
    sleep_chunk_s: float | None = LoopConfig().sleep_chunk_s,
) -> dict[str, Any]:
    """Run the wiping task for ``seconds`` [s] of robot time through the stub; return the loop's
    summary, the stub's counters (round trip from state sent to command received,
    ``control_command_success_rate``, lost commands) and the task's end phase.

    ``sleep_chunk_s`` [s] sets how both processes wait: the client's loop before each state
    (``LoopConfig.sleep_chunk_s``) and the stub between its ticks (``sleep_chunk_us``); None
    sleeps in one piece (the client then blocks in ``read``)."""
    base = Scenario()
    laps = max(1, math.ceil((seconds - 10.0) / base.task.lap_duration_s))
    scenario = base.replace("task", laps=laps)
    robot = scenario.robot_model()
    controller = Controller(robot, scenario.controller)
    behaviour = WipingBehaviour(controller, scenario.board.board(), scenario.task)
    aborted: str | None = None
    chunk_us = 0 if sleep_chunk_s is None else max(1, round(sleep_chunk_s * 1e6))
    with StubProcess(StubConfig(robot=robot.name, plant="mujoco",
                                sleep_chunk_us=chunk_us)) as stub:
        backend = FrankaBackend(stub.host, realtime="ignore", model=robot)
        try:
            loop = ControlLoop(behaviour, backend,
                               LoopConfig(hygiene=hygiene or RealtimeConfig(),
                                          sleep_chunk_s=sleep_chunk_s,
                                          capacity=int(seconds * 1000) + 100))
            report: LoopReport | None = loop.run(duration_s=seconds)
        except BackendError as exc:
            # The robot's 20-lost-commands rule (or another reflex) ended the motion: that is
            # a result of the benchmark, reported with the figures of what ran.
            aborted = str(exc)
            report = report_from(exc)
        finally:
            backend.close()
        stub_stats = stub.stats()
    summary = report.summary(skip_first=min(200, max(report.recorded - 1, 0))) if report else {}
    summary["sleep_chunk_s"] = sleep_chunk_s
    return {
        "backend": "franka",
        "seconds": seconds,
        "stub_host": stub.host,
        "aborted": aborted,
        "loop": summary,
        "stub": stub_stats,
        "phase_at_end": behaviour.phase.name,
        "solver_failures": controller.diagnostics.failures,
        "missed_states_at_client": backend.missed_states,
    }
