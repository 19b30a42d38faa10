"""What the wiping task's guards cost per cycle, against the controller's step.

The behaviour checks every guard (qpwipe/behaviours/guards.py) on every 1 kHz cycle before it
moves. This benchmark runs the default task in MuJoCo to a state in the approach (the tool
above the board) and to one in contact (the reference on the board, the missing-force guard's
longer path), then times each guard's ``check`` on that state, ``--calls`` calls a repetition,
and ``Controller.step`` on the same state for scale. Each figure is the fastest of ``--reps``
repetitions (the least disturbed by other processes), in ns per call.

Usage::

    python benchmarks/guard_checks.py [--calls 20000] [--reps 30] [--json PATH]

Prints the figures and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any


def fastest_ns(call: Callable[[], object], calls: int, reps: int) -> float:
    """The fastest of ``reps`` repetitions of ``calls`` calls, per call [ns]."""
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter_ns()
        for _ in range(calls):
            call()
        best = min(best, (time.perf_counter_ns() - t0) / calls)
    return best


def time_guards(behaviour: Any, state: Any, calls: int, reps: int) -> dict[str, float]:
    """Each guard's check, all of them in turn, and the controller's step on ``state``."""
    figures = {}
    for guard in behaviour.guards:
        if guard.check(state) is not None:
            raise RuntimeError(f"{type(guard).__name__} faults on the timed state")
        figures[type(guard).__name__] = fastest_ns(partial(guard.check, state), calls, reps)
    checks = behaviour._guard_checks

    def all_checks() -> None:
        for c in checks:
            c(state)

    figures["all guards"] = fastest_ns(all_checks, calls, reps)
    step = behaviour.controller.step
    figures["Controller.step"] = fastest_ns(lambda: step(state), max(calls // 20, 1), reps)
    return figures


def measure(calls: int, reps: int) -> dict[str, Any]:
    """The task run to its two states, and each guard (and the step) timed on them."""
    from qpwipe.backends.mujoco.backend import MujocoBackend
    from qpwipe.behaviours import Board, Phase, WipingBehaviour, WipingConfig
    from qpwipe.control.controller import Controller

    backend = MujocoBackend()
    behaviour = WipingBehaviour(Controller(), Board(), WipingConfig(laps=1))
    results: dict[str, Any] = {}
    try:
        state = backend.read()  # one object, updated in place by each write
        for where, until in (("approach", lambda s: s.t >= 0.5),
                             ("contact", lambda s: behaviour.phase is Phase.WIPE)):
            for _ in range(20_000):
                if until(state):
                    break
                behaviour.step(state)
                backend.write(behaviour.command)
            results[where] = time_guards(behaviour, state, calls, reps)
    finally:
        backend.close()
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=20_000)
    parser.add_argument("--reps", type=int, default=30)
    parser.add_argument("--json", type=Path, default=Path("runs/bench/guard_checks.json"))
    args = parser.parse_args()
    from qpwipe.apps.machine import machine_info

    machine = machine_info()  # with the speed gauge: compare runs through numpy_add7_ns
    results = measure(args.calls, args.reps)
    print(f"gauge (np.add of 7) {machine['numpy_add7_ns']:.0f} ns, "
          f"load {machine['load_average_1min']:.1f}")
    for where, figures in results.items():
        print(f"{where}:")
        for name, ns in figures.items():
            print(f"  {name:20s} {ns:9.0f} ns")
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"machine": machine, "calls": args.calls,
                                     "reps": args.reps, "ns_per_call": results}, indent=2))
    print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
