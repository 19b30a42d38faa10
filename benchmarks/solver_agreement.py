"""How closely the controller's two solvers agree, on whole wiping runs in MuJoCo.

For the default run and a ``[scene] board_friction = 1.0`` run, the whole task is run closed
loop three times: with proxsuite as the controller runs it (eps_abs 1e-8), with proxsuite at
eps_abs 1e-12, and with the active-set solver (through the fused step). Printed and written:

* per QP: on each cycle of the first run, the active-set solution (warm-started through the
  cycles) against proxsuite's solution in that run and against proxsuite at eps_abs 1e-13
  (cold, initialised on each QP): the largest ``|dx|`` (x = [ddq rad/s^2; f_n N]) and how
  many cycles differ by more than 1e-6;
* whole runs: the largest difference of the commanded torques [N m] over every cycle between
  the active-set run and each proxsuite run, and the cycle where it is.

Usage::

    python benchmarks/solver_agreement.py [--runs default friction-1.0] [--max-cycles N]
                                          [--json PATH]

Compares numbers only; the tests (tests/test_solver_choice.py) assert the tolerances.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np

from qpwipe.apps.bench.qp_record import RecordedQPs, record_wipe_qps
from qpwipe.apps.files import write_json
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.control.qp import ActiveSetSolver
from qpwipe.control.solver import ProxQPSolver, QPProblem, SolverSettings

RUNS = {"default": {}, "friction-1.0": {"scene": {"board_friction": 1.0}}}
SOLVERS = {"proxsuite": {"name": "proxsuite"},
           "proxsuite-1e-12": {"name": "proxsuite", "eps_abs": 1e-12},
           "active_set": {"name": "active_set"}}
TOLERANCE = 1e-6


def per_qp(run: RecordedQPs) -> dict[str, Any]:
    """The active-set solver and proxsuite at eps_abs 1e-13 (cold) on each QP of ``run``."""
    active_set = ActiveSetSolver(8, 7)
    tight = ProxQPSolver(8, 7, SolverSettings(name="proxsuite", eps_abs=1e-13, max_iter=10_000,
                                              warm_start=False, reinitialise=True))
    problem = QPProblem(8, 7)
    to_run = np.zeros(run.count)
    to_tight = np.zeros(run.count)
    run_to_tight = np.zeros(run.count)
    for k in range(run.count):
        run.problem(k, problem)
        x = active_set.solve(problem).x
        tight.solve(problem)
        to_run[k] = np.max(np.abs(x - run.x[k]))
        to_tight[k] = np.max(np.abs(x - tight.result.x))
        run_to_tight[k] = np.max(np.abs(run.x[k] - tight.result.x))
    return {
        "cycles": run.count,
        "active_set_vs_proxsuite_max": float(to_run.max()),
        "active_set_vs_proxsuite_cycle": int(to_run.argmax()),
        "active_set_vs_proxsuite_over_1e-6": int(np.sum(to_run > TOLERANCE)),
        "active_set_vs_proxsuite_1e-13_max": float(to_tight.max()),
        "proxsuite_vs_proxsuite_1e-13_max": float(run_to_tight.max()),
    }


def whole_runs(runs: dict[str, RecordedQPs]) -> dict[str, Any]:
    """The active-set run's torques against each proxsuite run's, cycle by cycle."""
    ours = runs["active_set"]
    out: dict[str, Any] = {}
    for name in ("proxsuite", "proxsuite-1e-12"):
        theirs = runs[name]
        count = min(ours.count, theirs.count)
        difference = np.abs(ours.tau[:count] - theirs.tau[:count]).max(axis=1)
        out[name] = {"cycles": count, "same_cycle_count": ours.count == theirs.count,
                     "torque_max_nm": float(difference.max()),
                     "at_cycle": int(difference.argmax()),
                     "cycles_over_1e-6": int(np.sum(difference > TOLERANCE))}
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", choices=list(RUNS), default=list(RUNS))
    parser.add_argument("--max-cycles", type=int, default=None,
                        help="stop each run after this many cycles (default: the whole task)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.max_cycles is not None and args.max_cycles < 1:
        parser.error("--max-cycles must be >= 1")
    results: dict[str, Any] = {}
    for run_name in args.runs:
        recorded = {name: record_wipe_qps(scenario_from_dict({**RUNS[run_name],
                                                              "solver": solver}),
                                          max_cycles=args.max_cycles)
                    for name, solver in SOLVERS.items()}
        results[run_name] = {"per_qp": per_qp(recorded["proxsuite"]),
                             "whole_run": whole_runs(recorded)}
        q, w = results[run_name]["per_qp"], results[run_name]["whole_run"]
        print(f"{run_name}: {q['cycles']} QPs of proxsuite's run")
        print(f"  per QP, active_set vs proxsuite (eps 1e-8): max |dx| "
              f"{q['active_set_vs_proxsuite_max']:.3g} (cycle "
              f"{q['active_set_vs_proxsuite_cycle']}), "
              f"{q['active_set_vs_proxsuite_over_1e-6']} cycles over 1e-6")
        print(f"  per QP, active_set vs proxsuite at eps 1e-13, cold: max |dx| "
              f"{q['active_set_vs_proxsuite_1e-13_max']:.3g}; proxsuite (1e-8) vs proxsuite "
              f"(1e-13): {q['proxsuite_vs_proxsuite_1e-13_max']:.3g}")
        for name, row in w.items():
            print(f"  whole run, torques active_set vs {name}: max {row['torque_max_nm']:.3g} "
                  f"N m (cycle {row['at_cycle']}), {row['cycles_over_1e-6']} cycles over 1e-6"
                  f" N m, {row['cycles']} cycles")
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
