"""Latency of ``Controller.step`` for the whiteboard-wiping QP in contact.

Four controllers run side by side, each on its own plant, interleaved in blocks of cycles so
that machine noise hits all of them alike:

* ``qpwipe``: the controller as shipped (proxsuite dense QP built once, ``update`` + warm start);
* ``qpsolvers-proxqp``: the same QP through ``qpsolvers.solve_problem(..., solver="proxqp")``;
* ``init-every-cycle``: proxsuite with ``init()`` on every cycle and no warm start (how TSID's
  proxsuite wrapper uses it);
* ``impedance``: the closed-form Cartesian impedance law of franka_ros (the seed's controller);
* ``tsid``: TSID's formulation of the same QP (``benchmarks/tsid_variant.py``) on qpwipe's own
  states, replayed; skipped, with the reason printed, where TSID is not installed.

The plant is a Pinocchio forward-dynamics Panda whose pad presses on a board (a stiff spring
with regularised Coulomb friction, mu = 0.5) while the controller wipes the seed's circle at
10 N; only the controller's ``step`` is timed.

Usage::

    python benchmarks/step_latency.py [--cycles 20000] [--block 500] [--json PATH]

Prints a table (µs) and, for ``qpwipe``, where the time goes (dynamics terms, QP build, solve,
rest), and writes everything as JSON. Never asserts a timing.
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

from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.baselines.impedance import ImpedanceConfig, ImpedanceController
from qpwipe.control.controller import Controller
from qpwipe.control.solver import ProxQPSolver, QpsolversSolver, SolverSettings
from qpwipe.control.tasks import N_DDQ, N_VARIABLES
from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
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


@dataclass
class Variant:
    """One controller on its own plant, with its timing record."""

    name: str
    step: Callable[[RobotState], np.ndarray]
    set_reference: Callable[[np.ndarray, np.ndarray, np.ndarray], None]
    plant: PinocchioBackend
    command_source: object
    times_ns: list[int] = field(default_factory=list)
    breakdown: list[tuple[float, float, float, float]] = field(default_factory=list)


def make_variants(robot: RobotModel, q0: np.ndarray, rotation: np.ndarray) -> list[Variant]:
    variants: list[Variant] = []

    def qp_variant(name: str, solver: object | None) -> Variant:
        ctrl = Controller(robot, solver=solver)  # type: ignore[arg-type]
        ctrl.enter_contact(np.eye(3), FORCE_N)
        ctrl.tracking.R_ref[:] = rotation

        def set_ref(p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
            np.copyto(ctrl.tracking.p_ref, p)
            np.copyto(ctrl.tracking.v_ref, v)
            np.copyto(ctrl.tracking.a_ref, a)

        plant = PinocchioBackend(robot, environment=board_wrench, substeps=4)
        plant.reset(q0)
        return Variant(name, ctrl.step, set_ref, plant, ctrl)

    variants.append(qp_variant("qpwipe", None))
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


def run(cycles: int, block: int, warmup: int) -> dict[str, object]:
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
                    t0 = time.perf_counter_ns()
                    var.step(state)
                    t1 = time.perf_counter_ns()
                    if done + k >= warmup:
                        var.times_ns.append(t1 - t0)
                        if diag is not None:
                            var.breakdown.append((diag.dynamics_time_us, diag.build_time_us,
                                                  diag.solve_time_us, diag.step_time_us))
                    var.plant.write(ctrl.command)  # type: ignore[attr-defined]
                    state = var.plant.read()
                states[var.name] = state
            done += n
    finally:
        if gc_was_enabled:
            gc.enable()
    results: dict[str, object] = {"machine": machine_info(), "cycles": cycles, "block": block,
                                  "warmup": warmup, "variants": {}}
    base = percentiles_us(variants[0].times_ns)
    for var in variants:
        times = percentiles_us(var.times_ns)
        stats: dict[str, object] = dict(times)
        stats["ratio_p50_to_qpwipe"] = times["p50"] / base["p50"]
        stats["ratio_p99_to_qpwipe"] = times["p99"] / base["p99"]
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
    tsid_stats = results["variants"].get("tsid")  # type: ignore[attr-defined]
    results["tsid_ratio"] = (base["p50"] / tsid_stats["p50"]) if tsid_stats else None
    results["tsid_ratio_is"] = "qpwipe p50 / tsid p50 on the same states (below 1: qpwipe faster)"
    results["tsid_skipped"] = tsid_skipped
    final = states["qpwipe"]
    results["qpwipe_final_force_n"] = float(-final.f_ext[2])
    return results


def print_table(results: dict[str, object]) -> None:
    variants = results["variants"]
    assert isinstance(variants, dict)
    print(f"Controller.step latency, wiping QP in contact, {results['cycles']} cycles per "
          f"controller, interleaved blocks of {results['block']} (µs)")
    print(f"{'controller':18s} {'p50':>8s} {'p90':>8s} {'p99':>8s} {'p99.9':>8s} {'max':>9s} "
          f"{'p50 x':>7s} {'p99 x':>7s}")
    for name, s in variants.items():
        print(f"{name:18s} {s['p50']:8.1f} {s['p90']:8.1f} {s['p99']:8.1f} {s['p99.9']:8.1f} "
              f"{s['max']:9.1f} {s['ratio_p50_to_qpwipe']:7.2f} {s['ratio_p99_to_qpwipe']:7.2f}")
    b = variants["qpwipe"].get("breakdown_p50_us")
    if b:
        print("qpwipe step, median breakdown (µs): " +
              ", ".join(f"{k} {v:.1f}" for k, v in b.items()))
    if results.get("tsid_ratio") is not None:
        print(f"qpwipe / TSID p50: {results['tsid_ratio']:.2f} (same states)")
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
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.cycles < 1 or args.block < 1 or args.warmup < 0:
        parser.error("--cycles and --block must be >= 1, --warmup >= 0")
    results = run(args.cycles, args.block, args.warmup)
    print_table(results)
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
