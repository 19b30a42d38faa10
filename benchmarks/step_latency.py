"""Latency of ``Controller.step`` for the whiteboard-wiping QP in contact.

The controllers run side by side, each on its own plant, interleaved in blocks of cycles so
that machine noise hits all of them alike:

* ``qpwipe-active_set``: the controller with ``[solver] name = "active_set"``: after
  Pinocchio's ``computeAllTerms``, the assembly, qpwipe's compiled dual active-set solve
  (warm-started) and the torque in one compiled call;
* ``qpwipe-proxsuite``: the controller with ``[solver] name = "proxsuite"`` (proxsuite dense QP
  built once, ``update`` + warm start, between the compiled assembly and the torque);

  the controller's default solver comes first, and the ratios are to it;
* ``qpsolvers-proxqp``: the same QP through ``qpsolvers.solve_problem(..., solver="proxqp")``;
* ``init-every-cycle``: proxsuite with ``init()`` on every cycle and no warm start (how TSID's
  proxsuite wrapper uses it);
* ``impedance``: the closed-form Cartesian impedance law of franka_ros (the seed's controller);
* ``qpwipe+compiled-row`` and ``qpwipe+python-row``: the shipped controller with one more task
  of one row (a damping of joint 4, :class:`ElbowDamping`), whose law is compiled (it runs on
  the built-ins' path) or Python (``compute_jacobian``/``compute_target``): what a task of
  your own adds to the step.
* ``tsid``: TSID's formulation of the same QP (``benchmarks/tsid_variant.py``) on qpwipe's own
  states, replayed; skipped, with the reason printed, where TSID is not installed.

The plant is a Pinocchio forward-dynamics Panda whose pad presses on a board (a stiff spring
with regularised Coulomb friction, mu = 0.5) while the controller wipes the seed's circle at
10 N; only the controller's ``step`` is timed.

Usage::

    python benchmarks/step_latency.py [--cycles 20000] [--block 500] [--warm-cycles 5000]
                                      [--json PATH]

Each controller's steps are timed (wall clock, and the thread's CPU time, which leaves out
the time the host took the CPU away) in the closed loop (its plant's forward dynamics between
two steps, as in a real loop: the step starts with cold caches) and, with ``--warm-cycles``,
back to back: the closed loop's last states and references replayed one step after another
without the plant, interleaved by blocks as well (``warm`` in the JSON).

With ``--warm-cycles``, a host gauge is timed too: a fixed compiled computation of about
``GAUGE_TARGET_US`` (the same arithmetic on the same 64 numbers every call), back to back in
blocks between the warm steps' blocks. Its p99 / p50 and p99.9 / p50 are the host's tail on
work that never varies: a step's tail up to those ratios is the host's, not the step's.

Prints a table (µs) and, for the qpwipe controllers, where the time goes (dynamics terms, QP
build, solve, rest; with the active-set solver the build is inside the fused call, counted as
solve), and writes everything as JSON. Never asserts a timing.

With a task of one's own the default controller steps through the assembly, the solve and the
torque one by one (the task's rows go in between): what the one-row task adds to the median
step includes that.
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numba import njit

from qpwipe._compiled import Layout
from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.baselines.impedance import ImpedanceConfig, ImpedanceController
from qpwipe.control._jit import compiled
from qpwipe.control.controller import Controller
from qpwipe.control.parameters import Scalar, offsets
from qpwipe.control.qp.solvers import make_solver
from qpwipe.control.solver import SOLVER_NAMES, ProxQPSolver, QpsolversSolver, SolverSettings
from qpwipe.control.tasks import N_DDQ, N_VARIABLES, ROWS_SIGNATURE, TASK_FIELDS, Task
from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
from qpwipe.robot.dynamics import DynamicsTerms
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState

BOARD_Z = 0.02
STIFFNESS_N_M = 20_000.0
DAMPING_N_S_M = 100.0
MU = 0.5
FORCE_N = 10.0


def board_wrench(tool: pin.SE3, twist: np.ndarray) -> np.ndarray:
    """Board reaction on the pad [N], base frame: spring-damper normal, regularised Coulomb."""
    wrench = np.zeros(6)
    depth = BOARD_Z - tool.translation[2]
    if depth <= 0.0:
        return wrench
    normal = max(STIFFNESS_N_M * depth - DAMPING_N_S_M * twist[2], 0.0)
    v_t = twist[:2]
    wrench[2] = normal
    wrench[:2] = -MU * normal * v_t / np.sqrt(v_t @ v_t + 1e-6)
    return wrench


GAUGE_TARGET_US = 10.0
"""How long the host gauge's fixed work takes at its median [µs] (about a warm step)."""


@njit("float64(float64[::1], int64)", cache=True)
def _fixed_work(x: np.ndarray, rounds: int) -> float:  # pragma: no cover - compiled
    """The host gauge's work: the same arithmetic on the same 64 numbers every call."""
    acc = 0.0
    n = x.shape[0]
    for _ in range(rounds):
        for i in range(n):
            x[i] = 0.5 * x[i] + 0.25 * x[(i + 1) % n] + 1e-3
            acc += x[i]
    return acc


def calibrate_gauge(x: np.ndarray, target_us: float = GAUGE_TARGET_US) -> int:
    """The rounds of :func:`_fixed_work` that take ``target_us`` at the median, measured here."""
    rounds = 64
    for _ in range(3):
        samples = []
        for _ in range(200):
            t0 = time.perf_counter_ns()
            _fixed_work(x, rounds)
            samples.append(time.perf_counter_ns() - t0)
        median_us = float(np.median(samples)) * 1e-3
        rounds = max(1, round(rounds * target_us / max(median_us, 1e-3)))
    return rounds


ELBOW = Layout(*TASK_FIELDS, ("kd", ()))
_E = offsets(ELBOW)


@compiled(ROWS_SIGNATURE)
def elbow_rows(
    buffer: np.ndarray, terms: np.ndarray, q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray,
    dt: float, A: np.ndarray, b: np.ndarray, w: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """One row: ``ddq_4 = -kd dq_4``."""
    for k in range(A.shape[1]):
        A[0, k] = 0.0
    A[0, 3] = 1.0
    b[0] = -buffer[_E.kd] * dq[3]
    w[0] = buffer[_E.weight]


class ElbowDamping(Task):
    """A one-row task of one's own with a compiled law: damp joint 4 [1/s], small weight."""

    layout = ELBOW
    rows_function = elbow_rows
    kd = Scalar("Damping of joint 4 [1/s].", minimum=0.0)

    def __init__(self, weight: float = 1e-4, kd: float = 5.0) -> None:
        super().__init__("elbow", weight, rows=1)
        self.kd = kd


class PythonElbowDamping(ElbowDamping):
    """The same row on the Python path."""

    rows_function = None

    def __init__(self, weight: float = 1e-4, kd: float = 5.0) -> None:
        super().__init__(weight, kd)
        self._jacobian = np.zeros((1, N_VARIABLES))
        self._jacobian[0, 3] = 1.0
        self._target = np.zeros(1)

    def compute_jacobian(self, terms: DynamicsTerms, state: RobotState) -> np.ndarray:
        return self._jacobian

    def compute_target(self, terms: DynamicsTerms, state: RobotState, dt: float) -> np.ndarray:
        self._target[0] = -self.kd * state.dq[3]
        return self._target


@dataclass
class Variant:
    """One controller on its own plant, with its timing record."""

    name: str
    step: Callable[[RobotState], np.ndarray]
    set_reference: Callable[[np.ndarray, np.ndarray, np.ndarray], None]
    plant: PinocchioBackend
    command_source: object
    times_ns: list[int] = field(default_factory=list)
    warm_ns: list[int] = field(default_factory=list)
    cpu_ns: list[int] = field(default_factory=list)
    replay: list[tuple[RobotState, np.ndarray, np.ndarray, np.ndarray]] = field(
        default_factory=list)
    breakdown: list[tuple[float, float, float, float]] = field(default_factory=list)


def make_variants(robot: RobotModel, q0: np.ndarray, rotation: np.ndarray) -> list[Variant]:
    variants: list[Variant] = []

    def qp_variant(name: str, solver: object | None, tasks: tuple[Task, ...] = ()) -> Variant:
        ctrl = Controller(robot, solver=solver, tasks=tasks)  # type: ignore[arg-type]
        ctrl.enter_contact(np.eye(3), FORCE_N)
        reference = ctrl.tracking.reference
        reference.rotation[:] = rotation

        def set_ref(p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
            np.copyto(reference.position, p)
            np.copyto(reference.velocity, v)
            np.copyto(reference.acceleration, a)

        plant = PinocchioBackend(robot, environment=board_wrench, substeps=4)
        plant.reset(q0)
        return Variant(name, ctrl.step, set_ref, plant, ctrl)

    default = SolverSettings().name
    for name in sorted(SOLVER_NAMES, key=lambda name: name != default):
        variants.append(qp_variant(f"qpwipe-{name}", make_solver(
            SolverSettings(name=name), N_VARIABLES, N_DDQ)))
    variants.append(qp_variant("qpsolvers-proxqp", QpsolversSolver(N_VARIABLES, N_DDQ, "proxqp")))
    variants.append(qp_variant("init-every-cycle", ProxQPSolver(
        N_VARIABLES, N_DDQ, SolverSettings(warm_start=False, reinitialise=True))))

    imp = ImpedanceController(robot, ImpedanceConfig(translational_stiffness=250.0))
    depth = FORCE_N / 250.0
    target = np.zeros(3)

    def set_imp(p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        np.copyto(target, p)
        target[2] -= depth
        imp.set_target(target, rotation)

    plant = PinocchioBackend(robot, environment=board_wrench, substeps=4)
    plant.reset(q0)
    variants.append(Variant("impedance", imp.step, set_imp, plant, imp))
    variants.append(qp_variant("qpwipe+compiled-row", None, (ElbowDamping(),)))
    variants.append(qp_variant("qpwipe+python-row", None, (PythonElbowDamping(),)))
    return variants


def add_tsid_variant(variants: list[Variant], robot: RobotModel,
                     rotation: np.ndarray) -> str | None:
    """Append the TSID peer, replaying the first variant's (qpwipe's) states; returns why it
    was skipped, or None."""
    from tsid_variant import ReplayPlant, TsidUnavailable, build_peer

    try:
        peer = build_peer(robot, rotation, in_contact=True)
    except TsidUnavailable as exc:
        print(f"tsid row skipped: {exc}")
        return str(exc)
    plant: Any = ReplayPlant(variants[0].plant)
    variants.append(Variant("tsid", peer.step, peer.set_reference, plant, peer))
    return None


def percentiles_us(samples_ns: list[int]) -> dict[str, float]:
    a = np.asarray(samples_ns, dtype=float) * 1e-3
    return {
        "p50": float(np.percentile(a, 50)),
        "p90": float(np.percentile(a, 90)),
        "p99": float(np.percentile(a, 99)),
        "p99.9": float(np.percentile(a, 99.9)),
        "max": float(a.max()),
        "mean": float(a.mean()),
        "n": len(a),
    }


def run(cycles: int, block: int, warmup: int, warm_cycles: int = 0) -> dict[str, object]:
    robot = RobotModel()
    rotation = robot.tool_pose(robot.q_home).rotation
    centre = np.array([0.5, 0.0, BOARD_Z])
    circle = CircularPath(centre, 0.1)
    touch = circle.position(0.0)
    q0 = robot.inverse_kinematics(touch - np.array([0.0, 0.0, FORCE_N / STIFFNESS_N_M]), rotation)
    duration = (cycles + warmup) * 1e-3 + 1.0
    lap_time = 5.0
    laps = max(1, int(np.ceil(duration / lap_time)))
    profile = TrapezoidalProfile(0.0, circle.length * laps, laps * lap_time)
    reference = PathTrajectory(circle, profile, t_start=0.2)
    variants = make_variants(robot, q0, rotation)
    tsid_skipped = add_tsid_variant(variants, robot, rotation)
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    states = {var.name: var.plant.read() for var in variants}
    done = 0
    gauge_x = np.linspace(0.0, 1.0, 64)
    gauge_rounds = calibrate_gauge(gauge_x) if warm_cycles else 0
    gauge_ns: list[int] = []
    gc_was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        while done < cycles + warmup:
            n = min(block, cycles + warmup - done)
            for var in variants:
                state = states[var.name]
                ctrl = var.command_source
                diag = getattr(ctrl, "diagnostics", None)
                for k in range(n):
                    reference.sample_into(state.t, p, v, a)
                    var.set_reference(p, v, a)
                    c0 = time.thread_time_ns()
                    t0 = time.perf_counter_ns()
                    var.step(state)
                    t1 = time.perf_counter_ns()
                    c1 = time.thread_time_ns()
                    if done + k >= warmup:
                        var.times_ns.append(t1 - t0)
                        var.cpu_ns.append(c1 - c0)
                        if done + k >= warmup + cycles - warm_cycles:
                            var.replay.append((state.copy(), p.copy(), v.copy(), a.copy()))
                        if diag is not None:
                            var.breakdown.append((diag.dynamics_time_us, diag.build_time_us,
                                                  diag.solve_time_us, diag.step_time_us))
                    var.plant.write(ctrl.command)  # type: ignore[attr-defined]
                    state = var.plant.read()
                states[var.name] = state
            done += n
        # back to back: the last states replayed without the plant between two steps, and
        # the host gauge's fixed work in blocks between theirs
        for start in range(0, warm_cycles, block):
            for var in variants:
                for state, p_k, v_k, a_k in var.replay[start:start + block]:
                    var.set_reference(p_k, v_k, a_k)
                    t0 = time.perf_counter_ns()
                    var.step(state)
                    t1 = time.perf_counter_ns()
                    var.warm_ns.append(t1 - t0)
            for _ in range(min(block, warm_cycles - start)):
                t0 = time.perf_counter_ns()
                _fixed_work(gauge_x, gauge_rounds)
                t1 = time.perf_counter_ns()
                gauge_ns.append(t1 - t0)
    finally:
        if gc_was_enabled:
            gc.enable()
    results: dict[str, object] = {"machine": machine_info(), "cycles": cycles, "block": block,
                                  "warmup": warmup, "warm_cycles": warm_cycles,
                                  "default": variants[0].name, "variants": {}}
    base = percentiles_us(variants[0].times_ns)
    if gauge_ns:
        gauge = percentiles_us(gauge_ns)
        results["host_gauge"] = {
            "is": ("a fixed compiled computation (the same arithmetic every call, no memory "
                   "beyond 64 numbers) timed back to back in blocks between the warm steps' "
                   "blocks: its tail is the host's, not the code's"),
            "rounds": gauge_rounds, **gauge,
            "p99_over_p50": gauge["p99"] / gauge["p50"],
            "p99.9_over_p50": gauge["p99.9"] / gauge["p50"]}
    for var in variants:
        times = percentiles_us(var.times_ns)
        stats: dict[str, object] = dict(times)
        stats["ratio_p50_to_default"] = times["p50"] / base["p50"]
        stats["ratio_p99_to_default"] = times["p99"] / base["p99"]
        if var.warm_ns:
            stats["warm"] = percentiles_us(var.warm_ns)
        stats["cpu"] = percentiles_us(var.cpu_ns)
        stats["steps_over_1ms"] = int(np.sum(np.asarray(var.times_ns) > 1_000_000))
        ctrl = var.command_source
        diag = getattr(ctrl, "diagnostics", None)
        if diag is not None:
            stats["solver_failures"] = diag.failures
        if var.breakdown:
            b = np.asarray(var.breakdown)
            rest = b[:, 3] - b[:, 0] - b[:, 1] - b[:, 2]
            stats["breakdown_p50_us"] = {
                "dynamics": float(np.median(b[:, 0])),
                "qp_build": float(np.median(b[:, 1])),
                "solve": float(np.median(b[:, 2])),
                "rest": float(np.median(rest)),
            }
        results["variants"][var.name] = stats  # type: ignore[index]
    p50 = {name: s["p50"] for name, s in results["variants"].items()}  # type: ignore[attr-defined]
    results["one_row_task_adds_p50_us"] = {
        "compiled": p50["qpwipe+compiled-row"] - p50[variants[0].name],
        "python": p50["qpwipe+python-row"] - p50[variants[0].name],
    }
    tsid_stats = results["variants"].get("tsid")  # type: ignore[attr-defined]
    results["tsid_ratio"] = (base["p50"] / tsid_stats["p50"]) if tsid_stats else None
    results["tsid_ratio_is"] = (f"{variants[0].name} p50 / tsid p50 on the same states "
                                "(below 1: qpwipe faster)")
    results["tsid_skipped"] = tsid_skipped
    tsid_plant = next((var.plant for var in variants if var.name == "tsid"), None)
    results["tsid_nonfinite_steps"] = (getattr(tsid_plant, "nonfinite_commands", None)
                                       if tsid_plant is not None else None)
    results["final_force_n"] = {var.name: float(-states[var.name].f_ext[2])
                                for var in variants}
    return results


def print_table(results: dict[str, object]) -> None:
    variants = results["variants"]
    assert isinstance(variants, dict)
    print(f"Controller.step latency, wiping QP in contact, {results['cycles']} cycles per "
          f"controller, interleaved blocks of {results['block']} (µs)")
    print(f"ratios to the default, {results['default']}; warm: back to back, "
          f"{results['warm_cycles']} cycles")
    print(f"{'controller':18s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s} "
          f"{'p50 x':>7s} {'p99 x':>7s} {'warm p50':>9s} {'warm p99':>9s}")
    for name, s in variants.items():
        warm = s.get("warm", {"p50": float("nan"), "p99": float("nan")})
        print(f"{name:18s} {s['p50']:8.1f} {s['p90']:8.1f} {s['p99']:8.1f} {s['p99.9']:8.1f} "
              f"{s['max']:9.1f} {s['ratio_p50_to_default']:7.2f} "
              f"{s['ratio_p99_to_default']:7.2f} {warm['p50']:9.1f} {warm['p99']:9.1f}")
    print("the thread's CPU time per step (time descheduled left out; the timer's resolution "
          "and its own cost included), and the steps over 1 ms of wall time:")
    for name, s in variants.items():
        c = s["cpu"]
        print(f"{name:18s} cpu p50 {c['p50']:7.1f}  p99 {c['p99']:7.1f}  p99.9 {c['p99.9']:7.1f}"
              f"  max {c['max']:8.1f}   over 1 ms: {s['steps_over_1ms']}")
    for name, s in variants.items():
        b = s.get("breakdown_p50_us")
        if b and name.startswith("qpwipe-"):
            print(f"{name} step, median breakdown (µs): " +
                  ", ".join(f"{k} {v:.1f}" for k, v in b.items()))
    gauge = results.get("host_gauge")
    if isinstance(gauge, dict):
        print(f"host gauge (fixed compiled work, back to back): p50 {gauge['p50']:.1f}, p99 "
              f"{gauge['p99']:.1f} ({gauge['p99_over_p50']:.2f}x), p99.9 {gauge['p99.9']:.1f} "
              f"({gauge['p99.9_over_p50']:.2f}x): the host's own tail on unvarying work")
    added = results["one_row_task_adds_p50_us"]
    assert isinstance(added, dict)
    print(f"a one-row task of one's own adds to the median step: {added['compiled']:.1f} µs "
          f"(compiled law), {added['python']:.1f} µs (Python)")
    if results.get("tsid_ratio") is not None:
        print(f"qpwipe / TSID p50: {results['tsid_ratio']:.2f} (same states)")
        bad = results.get("tsid_nonfinite_steps")
        if bad:
            print(f"TSID returned a non-finite torque on {bad} steps (warm-up and timed): its "
                  "timings do not measure a solved problem in this run")
    else:
        print(f"TSID: skipped ({results.get('tsid_skipped')})")
    print(f"machine: {results['machine']}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=20_000,
                        help="timed cycles per controller (after warm-up)")
    parser.add_argument("--block", type=int, default=500, help="cycles per interleaved block")
    parser.add_argument("--warmup", type=int, default=1000, help="untimed cycles first")
    parser.add_argument("--warm-cycles", type=int, default=5000,
                        help="the closed loop's last cycles replayed back to back (0: none)")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.cycles < 1 or args.block < 1 or args.warmup < 0 or not (
            0 <= args.warm_cycles <= args.cycles):
        parser.error("--cycles and --block must be >= 1, --warmup >= 0, "
                     "0 <= --warm-cycles <= --cycles")
    results = run(args.cycles, args.block, args.warmup, args.warm_cycles)
    print_table(results)
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
