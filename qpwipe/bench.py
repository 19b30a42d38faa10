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

import argparse
import json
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


def _fmt(block: dict[str, Any], keys: tuple[str, ...]) -> str:
    return " ".join(f"{k} {block[k]:7.1f}" if block.get(k) is not None else f"{k} -"
                    for k in keys)


def print_summary(name: str, s: dict[str, Any]) -> None:
    print(f"[{name}] {s['cycles']} cycles, {s['elapsed_s']:.1f} s")
    print(f"  period us   {_fmt(s['period_us'], ('p50', 'p99', 'max'))}  jitter std "
          f"{s['jitter_us']['std']:.1f} max {s['jitter_us']['max_abs']:.1f}")
    print(f"  compute us  {_fmt(s['compute_us'], ('p50', 'p90', 'p99', 'p99.9', 'max'))}")
    print(f"  total us    {_fmt(s['total_us'], ('p50', 'p99', 'p99.9', 'max'))}")
    print(f"  misses {s['misses']} ({100 * s['miss_fraction']:.3f} %), longest run "
          f"{s['longest_miss_run']}, late {s['late_cycles']}, solver failures "
          f"{s['solver_failures']}")
    applied = s["realtime"].get("applied", {})
    refused = s["realtime"].get("refused", {})
    print(f"  hygiene applied {sorted(applied)} refused {refused or '{}'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=30.0, help="length of each run [s]")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--configs", nargs="+", default=None,
                        help="hygiene settings to run (default: all of full, no-rt-sched, "
                             "no-gc, off)")
    parser.add_argument("--backend", choices=["sim", "franka"], default="sim")
    parser.add_argument("--throughput-seconds", type=float, default=3.0)
    args = parser.parse_args(argv)
    if args.seconds <= 0:
        parser.error("--seconds must be > 0")
    if args.backend == "franka":
        from qpwipe.franka_bench import run_franka_benchmark

        results = run_franka_benchmark(args.seconds)
        results["machine"] = machine_info()
        loop, stub = results["loop"], results["stub"]
        if results["aborted"]:
            print(f"[franka via stub] ABORTED: {results['aborted']}")
        if loop:
            print_summary("franka via stub",
                          {**loop, "solver_failures": results["solver_failures"]})
        print(f"  stub: round trip mean {stub.get('round_trip_mean_us', 0.0):.1f} us, max "
              f"{stub.get('round_trip_max_us', 0.0):.1f} us; commands in time "
              f"{stub.get('commands_in_time')}, lost {stub.get('commands_lost')} (excused "
              f"{stub.get('commands_lost_excused')}), success rate {stub.get('success_rate')}, "
              f"max lost in a row {stub.get('max_lost_in_a_row')}; states missed by the "
              f"client {results['missed_states_at_client']}")
    else:
        configs = hygiene_configs()
        names = args.configs or list(configs)
        unknown = [n for n in names if n not in configs]
        if unknown:
            parser.error(f"unknown --configs {unknown}; choose from {list(configs)}")
        results = {"machine": machine_info(), "backend": "sim", "seconds": args.seconds,
                   "runs": {}}
        states: list[RobotState] = []
        for name in names:
            summary, recorded = run_sim(args.seconds, configs[name],
                                        record_states=0 if states else 2000)
            states = states or recorded
            results["runs"][name] = summary
            print_summary(name, summary)
        if states:
            tp = throughput(states, args.throughput_seconds)
            results["throughput"] = tp
            print(f"[throughput] Controller.step alone: {tp['steps_per_s']:.0f} steps/s "
                  f"({tp['mean_step_us']:.1f} us each) on one core")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(results, indent=2, default=str) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
