"""The first cycle of a run, with and without the controller's warm-up.

The first ``Controller.step`` of a process pays Pinocchio's, numba's and proxsuite's first
calls (proxsuite's ``init`` allocates and factorises); on a robot, that cycle's command is the
first one the robot waits for. ``ControlLoop`` therefore calls ``controller.warm_up`` on
``backend.peek()``'s state before its first tick (``LoopConfig.warm_up_steps``). This benchmark
runs the wiping task's first ``--cycles`` cycles at 1 kHz with the MuJoCo backend, each trial in
a fresh Python process (so every first call is a first call), alternating
``warm_up_steps=0`` and the default, and reports the work (read end to the command's
hand-over) and compute of the first cycles and the time of the warm-up.

Usage::

    python benchmarks/first_cycle.py [--trials 5] [--cycles 50] [--json PATH]

Prints the figures (µs) and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

SHOWN = 3
"""First cycles reported one by one."""


def child(warm_up_steps: int, cycles: int) -> dict[str, Any]:
    """One run in this process: the first ``cycles`` cycles of the wiping task."""
    from qpwipe.apps.scenario import Scenario
    from qpwipe.backends.mujoco.backend import MujocoBackend
    from qpwipe.behaviours.wiping import Board, WipingBehaviour
    from qpwipe.control.controller import Controller
    from qpwipe.realtime.config import LoopConfig
    from qpwipe.realtime.loop import ControlLoop

    scenario = Scenario()
    robot = scenario.robot_model()
    backend = MujocoBackend(scenario.scene, scenario.sensor)
    point = backend.board_surface_point
    board = Board((float(point[0]), float(point[1]), float(point[2])),
                  tuple(tuple(r) for r in backend.board_rotation.tolist()))
    behaviour = WipingBehaviour(Controller(robot, scenario.controller), board, scenario.task)
    loop = ControlLoop(behaviour, backend, LoopConfig(warm_up_steps=warm_up_steps))
    try:
        report = loop.run(max_cycles=cycles)
    finally:
        backend.close()
    return {
        "warm_up_steps": warm_up_steps,
        "warm_up_us": report.warm_up_ns * 1e-3,
        "work_us": (report.work_ns[:SHOWN] * 1e-3).tolist(),
        "compute_us": (report.compute_ns[:SHOWN] * 1e-3).tolist(),
        "rest_work_p50_us": float(np.median(report.work_ns[SHOWN:]) * 1e-3),
        "misses": report.misses,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=5, help="processes per setting")
    parser.add_argument("--cycles", type=int, default=50, help="cycles per run (> 3)")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    parser.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.cycles <= SHOWN:
        parser.error(f"--cycles must be > {SHOWN}")
    if args.trials < 1:
        parser.error("--trials must be >= 1")
    if args.child is not None:
        print(json.dumps(child(args.child, args.cycles)))
        return 0

    from qpwipe.apps.files import write_json
    from qpwipe.apps.machine import machine_info
    from qpwipe.realtime.config import LoopConfig

    settings = {"no warm-up": 0, "warm-up": LoopConfig().warm_up_steps}
    trials: dict[str, list[dict[str, Any]]] = {name: [] for name in settings}
    for _ in range(args.trials):
        for name, steps in settings.items():
            done = subprocess.run(
                [sys.executable, __file__, "--child", str(steps), "--cycles", str(args.cycles)],
                capture_output=True, text=True, timeout=120, check=False,
            )
            if done.returncode != 0:
                print(done.stderr, file=sys.stderr)
                return done.returncode
            trials[name].append(json.loads(done.stdout.strip().splitlines()[-1]))
    results: dict[str, Any] = {"machine": machine_info(), "cycles": args.cycles,
                               "trials": trials, "summary": {}}
    print(f"first cycles of the wiping task, {args.trials} fresh process(es) each (us)")
    for name, runs in trials.items():
        first = [run["work_us"][0] for run in runs]
        summary = {
            "first_work_us_median": float(np.median(first)),
            "first_work_us_max": float(np.max(first)),
            "second_work_us_median": float(np.median([run["work_us"][1] for run in runs])),
            "rest_work_p50_us_median": float(np.median([r["rest_work_p50_us"] for r in runs])),
            "warm_up_us_median": float(np.median([run["warm_up_us"] for run in runs])),
            "first_cycle_misses": sum(run["work_us"][0] > 1000.0 for run in runs),
        }
        results["summary"][name] = summary
        s = summary
        print(f"  {name:10s}: first cycle work median {s['first_work_us_median']:7.1f} max "
              f"{s['first_work_us_max']:7.1f}, second {s['second_work_us_median']:6.1f}, later "
              f"p50 {s['rest_work_p50_us_median']:6.1f}; warm-up {s['warm_up_us_median']:6.1f}; "
              f"first cycle over 1 ms in {s['first_cycle_misses']} of {len(runs)}")
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
