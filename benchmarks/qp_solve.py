"""Per-solve time and accuracy of the controller's QP solvers, on QPs recorded from wiping runs.

The QP of every control cycle of a wiping run in MuJoCo (``qpwipe.apps.bench.qp_record``; the
default scenario, and ``[scene] board_friction = 1.0`` unless ``--runs`` says otherwise) is
solved, in the run's order, by:

* ``proxsuite``: :class:`~qpwipe.control.solver.ProxQPSolver` as the controller calls it
  (dense QP built once, ``update`` + ``solve``, warm-started, eps_abs 1e-8);
* ``daqp-python``: ``daqp.solve`` (daqp's Python API, cold: it keeps no state between calls),
  the bounds written into preallocated arrays per call; ``daqp-own`` is the setup + solve time
  daqp reports for the same calls;
* ``active-set-python``: :class:`~qpwipe.control.qp.active_set_solver.ActiveSetSolver`'s
  ``solve`` (qpwipe's compiled dual active-set solver, warm-started);
* ``active-set-compiled``: the same solver's ``solve_packed`` called from a compiled loop, as
  a fused control step would call it; each solve is timed inside the loop with
  ``clock_gettime`` (``clock_pair_ns``: the cost of the two clock reads, included).

With ``--step-cycles N`` (default 10000; 0 skips it) it also times the whole
``Controller.step`` with each solver in the controller (proxsuite, the default; and
``ActiveSetSolver``), each controller closing the loop on its own plant, the one of
``benchmarks/step_latency.py`` (a Pinocchio Panda pressing a spring board at 10 N while
wiping a circle), interleaved by blocks; the step's own breakdown gives the solve's share.

The variants run interleaved, in blocks of ``--block`` cycles (each continuing its own warm
start), so machine noise hits all of them alike. The accuracy of each variant's solutions is
the largest ``|x - x_ref|`` over every cycle (x = [ddq rad/s^2; f_n N]), against the solution
proxsuite gave in the run and against proxsuite at eps_abs 1e-13, cold.

Usage::

    python benchmarks/qp_solve.py [--runs default friction-1.0] [--block 500] [--repeats 3]
                                  [--step-cycles 10000] [--json PATH] [--problems DIR]

``--problems DIR`` reads ``DIR/<run>.npz`` when it exists and writes it after a recording.
Prints a table (µs) and writes everything as JSON. Never asserts a timing.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import daqp
import numpy as np
import proxsuite
from numba import njit

from qpwipe.apps.bench.qp_record import RecordedQPs, record_wipe_qps
from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.apps.scenario import Scenario
from qpwipe.control.qp import active_set
from qpwipe.control.qp.active_set_solver import ActiveSetSolver, make_workspace
from qpwipe.control.solver import ProxQPSolver, QPProblem, QPSolver

RUNS: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "friction-1.0": {"scene": {"board_friction": 1.0}},
}
VARIANTS = ("proxsuite", "daqp-python", "active-set-python", "active-set-compiled")

_libc = ctypes.CDLL(None)
_clock_gettime = _libc.clock_gettime
_clock_gettime.argtypes = [ctypes.c_int, ctypes.c_void_p]
_clock_gettime.restype = ctypes.c_int
_CLOCK_MONOTONIC = 1


@njit(cache=False)
def _now_ns(timespec: np.ndarray) -> int:  # pragma: no cover - compiled
    _clock_gettime(_CLOCK_MONOTONIC, timespec.ctypes)
    return int(timespec[0] * 1_000_000_000 + timespec[1])


@njit(cache=False)
def _compiled_block(buffers: np.ndarray, x: np.ndarray, workspace: np.ndarray,
                    times: np.ndarray, statuses: np.ndarray,
                    timespec: np.ndarray) -> None:  # pragma: no cover - compiled
    for k in range(buffers.shape[0]):
        start = _now_ns(timespec)
        statuses[k] = active_set.solve_packed(buffers[k], x[k], workspace)
        times[k] = _now_ns(timespec) - start


@njit(cache=False)
def _clock_pairs(times: np.ndarray, timespec: np.ndarray) -> None:  # pragma: no cover
    for k in range(times.shape[0]):
        start = _now_ns(timespec)
        times[k] = _now_ns(timespec) - start


def recorded_problems(run: str, folder: Path | None) -> RecordedQPs:
    """The run's recorded QPs, from ``folder`` when saved there, else recorded (and saved)."""
    path = folder / f"{run}.npz" if folder is not None else None
    if path is not None and path.exists():
        return RecordedQPs.load(path)
    scenario = Scenario().replace("solver", name="proxsuite")  # proxsuite's solutions recorded
    for section, values in RUNS[run].items():
        scenario = scenario.replace(section, **values)
    recorded = record_wipe_qps(scenario)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        recorded.save(path)
    return recorded


def tight_proxsuite(recorded: RecordedQPs) -> np.ndarray:
    """proxsuite's solution of every cycle at eps_abs 1e-13, cold (the accuracy reference)."""
    out = np.zeros_like(recorded.x)
    problem = QPProblem(recorded.H.shape[1], recorded.C.shape[1])
    for k in range(recorded.count):
        recorded.problem(k, problem)
        qp = proxsuite.proxqp.dense.QP(problem.n, 0, problem.n_in, True)
        qp.settings.eps_abs = 1e-13
        qp.settings.eps_rel = 0.0
        qp.settings.max_iter = 10_000
        qp.init(problem.H, problem.g, None, None, problem.C, problem.l, problem.u,
                problem.lb, problem.ub)
        qp.solve()
        out[k] = qp.results.x
    return out


def percentiles_us(samples_ns: np.ndarray) -> dict[str, float]:
    a = np.asarray(samples_ns, dtype=float) * 1e-3
    return {"p50": float(np.percentile(a, 50)), "p90": float(np.percentile(a, 90)),
            "p99": float(np.percentile(a, 99)), "p99.9": float(np.percentile(a, 99.9)),
            "max": float(a.max()), "mean": float(a.mean()), "n": int(a.size)}


def run_benchmark(recorded: RecordedQPs, block: int, repeats: int) -> dict[str, Any]:
    """Every variant over every recorded cycle, ``repeats`` times, interleaved by blocks."""
    count = recorded.count
    n, n_in = recorded.H.shape[1], recorded.C.shape[1]
    problems = [recorded.problem(k) for k in range(count)]
    buffers = recorded.buffers()
    proxsuite_solver = ProxQPSolver(n, n_in)
    ours = ActiveSetSolver(n, n_in)
    workspace = make_workspace(n, n_in)
    upper = np.zeros(n + n_in)
    lower = np.zeros(n + n_in)
    sense = np.zeros(n + n_in, dtype=np.int32)
    times = {name: np.zeros((repeats, count), dtype=np.int64) for name in VARIANTS}
    daqp_own = np.zeros((repeats, count))
    x = {name: np.zeros((count, n)) for name in VARIANTS}
    failures = dict.fromkeys(VARIANTS, 0)
    timespec = np.zeros(2, dtype=np.int64)
    block_times = np.zeros(block, dtype=np.int64)
    block_status = np.zeros(block, dtype=np.int64)

    def python_block(name: str, solve: Callable[[int], bool], start: int, stop: int,
                     repeat: int) -> None:
        row = times[name][repeat]
        for k in range(start, stop):
            t0 = time.perf_counter_ns()
            ok = solve(k)
            row[k] = time.perf_counter_ns() - t0
            if not ok:
                failures[name] += 1

    def solve_proxsuite(k: int) -> bool:
        result = proxsuite_solver.solve(problems[k])
        x["proxsuite"][k] = result.x
        return result.status.value == "solved"

    def solve_ours(k: int) -> bool:
        result = ours.solve(problems[k])
        x["active-set-python"][k] = result.x
        return result.status.value == "solved"

    def solve_daqp(k: int) -> bool:
        p = problems[k]
        upper[:n] = p.ub
        upper[n:] = p.u
        lower[:n] = p.lb
        lower[n:] = p.l
        solution, _, exitflag, info = daqp.solve(p.H, p.g, p.C, upper, lower, sense)
        x["daqp-python"][k] = solution
        daqp_own[repeat_index[0], k] = info["setup_time"] + info["solve_time"]
        return bool(exitflag == 1)

    repeat_index = [0]
    order = list(VARIANTS)
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for repeat in range(repeats):
            repeat_index[0] = repeat
            for start in range(0, count, block):
                stop = min(start + block, count)
                for name in order:
                    if name == "proxsuite":
                        python_block(name, solve_proxsuite, start, stop, repeat)
                    elif name == "daqp-python":
                        python_block(name, solve_daqp, start, stop, repeat)
                    elif name == "active-set-python":
                        python_block(name, solve_ours, start, stop, repeat)
                    else:
                        size = stop - start
                        _compiled_block(buffers[start:stop], x[name][start:stop], workspace,
                                        block_times[:size], block_status[:size], timespec)
                        times[name][repeat, start:stop] = block_times[:size]
                        failures[name] += int(np.count_nonzero(
                            block_status[:size] != active_set.SOLVED))
                order = order[1:] + order[:1]  # rotate who goes first
    finally:
        if gc_was_enabled:
            gc.enable()
    clock = np.zeros(10_000, dtype=np.int64)
    _clock_pairs(clock, timespec)
    reference = tight_proxsuite(recorded)
    results: dict[str, Any] = {"cycles": count, "repeats": repeats, "block": block,
                               "clock_pair_ns": float(np.median(clock)), "variants": {}}
    base = percentiles_us(times["proxsuite"])
    for name in VARIANTS:
        stats: dict[str, Any] = percentiles_us(times[name])
        stats["ratio_p50_to_proxsuite"] = stats["p50"] / base["p50"]
        stats["failures"] = failures[name]
        stats["max_abs_dx_vs_proxsuite_as_run"] = float(
            np.max(np.abs(x[name] - recorded.x)))
        stats["max_abs_dx_vs_proxsuite_1e-13"] = float(np.max(np.abs(x[name] - reference)))
        stats["cycles_dx_above_1e-6_vs_proxsuite_1e-13"] = int(
            np.count_nonzero(np.max(np.abs(x[name] - reference), axis=1) > 1e-6))
        results["variants"][name] = stats
    own = percentiles_us((daqp_own * 1e9).astype(np.int64))
    own["ratio_p50_to_proxsuite"] = own["p50"] / base["p50"]
    results["variants"]["daqp-own"] = own
    results["proxsuite_iterations"] = np.bincount(recorded.iterations).tolist()
    return results


def step_comparison(cycles: int, block: int, warmup: int = 1000) -> dict[str, Any]:
    """``Controller.step`` with proxsuite and with the active-set solver, each on its own
    closed-loop plant (step_latency's), interleaved by blocks; per-step p50/p99 [µs]."""
    import step_latency  # benchmarks/ is the script's folder: on sys.path

    from qpwipe.backends.pinocchio_sim import PinocchioBackend
    from qpwipe.control.controller import Controller
    from qpwipe.control.tasks import N_DDQ, N_VARIABLES
    from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
    from qpwipe.robot.model import RobotModel

    robot = RobotModel()
    rotation = robot.tool_pose(robot.q_home).rotation
    circle = CircularPath(np.array([0.5, 0.0, step_latency.BOARD_Z]), 0.1)
    q0 = robot.inverse_kinematics(
        circle.position(0.0)
        - np.array([0.0, 0.0, step_latency.FORCE_N / step_latency.STIFFNESS_N_M]), rotation)
    laps = max(1, int(np.ceil(((cycles + warmup) * 1e-3 + 1.0) / 5.0)))
    reference = PathTrajectory(circle, TrapezoidalProfile(0.0, circle.length * laps,
                                                          laps * 5.0), t_start=0.2)
    variants: dict[str, QPSolver] = {"proxsuite": ProxQPSolver(N_VARIABLES, N_DDQ),
                                     "active-set": ActiveSetSolver(N_VARIABLES, N_DDQ)}
    controllers = {}
    plants = {}
    for name, solver in variants.items():
        ctrl = Controller(robot, solver=solver)
        ctrl.enter_contact(np.eye(3), step_latency.FORCE_N)
        ctrl.tracking.reference.rotation[:] = rotation
        plant = PinocchioBackend(robot, environment=step_latency.board_wrench, substeps=4)
        plant.reset(q0)
        controllers[name] = ctrl
        plants[name] = plant
    states = {name: plants[name].read() for name in variants}
    times: dict[str, list[int]] = {name: [] for name in variants}
    solve_us: dict[str, list[float]] = {name: [] for name in variants}
    tau: dict[str, list[np.ndarray]] = {name: [] for name in variants}
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    done = 0
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        while done < cycles + warmup:
            count = min(block, cycles + warmup - done)
            for name in variants:
                ctrl, plant, state = controllers[name], plants[name], states[name]
                for k in range(count):
                    reference.sample_into(state.t, p, v, a)
                    np.copyto(ctrl.tracking.reference.position, p)
                    np.copyto(ctrl.tracking.reference.velocity, v)
                    np.copyto(ctrl.tracking.reference.acceleration, a)
                    t0 = time.perf_counter_ns()
                    ctrl.step(state)
                    t1 = time.perf_counter_ns()
                    if done + k >= warmup:
                        times[name].append(t1 - t0)
                        solve_us[name].append(ctrl.diagnostics.solve_time_us)
                        tau[name].append(ctrl.command.tau_total.copy())
                    plant.write(ctrl.command)
                    state = plant.read()
                states[name] = state
            done += count
    finally:
        if gc_was_enabled:
            gc.enable()
    base = percentiles_us(np.asarray(times["proxsuite"]))
    out: dict[str, Any] = {"cycles": cycles, "block": block, "warmup": warmup, "variants": {}}
    for name in variants:
        stats: dict[str, Any] = percentiles_us(np.asarray(times[name]))
        stats["speedup_p50_vs_proxsuite"] = base["p50"] / stats["p50"]
        stats["speedup_p99_vs_proxsuite"] = base["p99"] / stats["p99"]
        stats["solve_p50_us"] = float(np.median(solve_us[name]))
        stats["failures"] = controllers[name].diagnostics.failures
        out["variants"][name] = stats
    # the two loops are separate closed loops: their torques agree while their states do
    out["max_abs_tau_difference_first_100_n_m"] = float(np.max(np.abs(
        np.asarray(tau["active-set"][:100]) - np.asarray(tau["proxsuite"][:100]))))
    return out


def print_table(run: str, results: dict[str, Any]) -> None:
    print(f"\n{run}: {results['cycles']} recorded QPs x {results['repeats']} repeats, "
          f"interleaved blocks of {results['block']} (µs per solve)")
    print(f"{'variant':22s} {'p50':>7s} {'p90':>7s} {'p99':>7s} {'p99.9':>7s} {'max':>8s} "
          f"{'p50 x':>6s} {'fail':>5s} {'dx as run':>10s} {'dx 1e-13':>10s}")
    for name, s in results["variants"].items():
        as_run = s.get("max_abs_dx_vs_proxsuite_as_run")
        tight = s.get("max_abs_dx_vs_proxsuite_1e-13")
        print(f"{name:22s} {s['p50']:7.2f} {s['p90']:7.2f} {s['p99']:7.2f} {s['p99.9']:7.2f} "
              f"{s['max']:8.1f} {s['ratio_p50_to_proxsuite']:6.3f} "
              f"{s.get('failures', 0):5d} "
              f"{'' if as_run is None else f'{as_run:10.2e}'} "
              f"{'' if tight is None else f'{tight:10.2e}'}")
    print(f"(compiled timings include one clock_gettime pair, {results['clock_pair_ns']:.0f} ns; "
          "daqp-own is daqp's reported setup + solve time)")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", nargs="+", choices=sorted(RUNS),
                        default=["default", "friction-1.0"], help="which runs' QPs")
    parser.add_argument("--block", type=int, default=500, help="cycles per interleaved block")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the recording")
    parser.add_argument("--step-cycles", type=int, default=10_000,
                        help="timed Controller.step cycles per solver (0: skip)")
    parser.add_argument("--problems", type=Path, default=None,
                        help="folder of recorded QPs (<run>.npz), read or written")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.block < 1 or args.repeats < 1 or args.step_cycles < 0:
        parser.error("--block and --repeats must be >= 1, --step-cycles >= 0")
    results: dict[str, Any] = {"machine": machine_info(),
                               "versions": {"daqp": _version("daqp"),
                                            "proxsuite": _version("proxsuite")},
                               "runs": {}}
    for run in args.runs:
        recorded = recorded_problems(run, args.problems)
        results["runs"][run] = run_benchmark(recorded, args.block, args.repeats)
        print_table(run, results["runs"][run])
    if args.step_cycles:
        step = step_comparison(args.step_cycles, args.block)
        results["step"] = step
        print(f"\nController.step, closed loop (step_latency's plant), {step['cycles']} cycles "
              f"per solver, interleaved blocks of {step['block']} (µs)")
        print(f"{'solver':12s} {'p50':>7s} {'p90':>7s} {'p99':>7s} {'p99.9':>8s} {'solve p50':>9s} "
              f"{'x p50':>6s} {'x p99':>6s}")
        for name, st in step["variants"].items():
            print(f"{name:12s} {st['p50']:7.2f} {st['p90']:7.2f} {st['p99']:7.2f} "
                  f"{st['p99.9']:8.1f} {st['solve_p50_us']:9.2f} "
                  f"{st['speedup_p50_vs_proxsuite']:6.2f} {st['speedup_p99_vs_proxsuite']:6.2f}")
        print("max |tau_active_set - tau_proxsuite| over the first 100 steps: "
              f"{step['max_abs_tau_difference_first_100_n_m']:.2e} N m")
    print(f"machine: {results['machine']}")
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


def _version(package: str) -> str:
    from importlib.metadata import version

    return version(package)


if __name__ == "__main__":
    raise SystemExit(main())
