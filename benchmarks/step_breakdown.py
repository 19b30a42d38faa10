"""Where ``Controller.step`` spends its time with each solver, call by call, back to back.

A controller with the default solver closes the loop on step_latency's plant (a Pinocchio arm
pressing a spring board at 10 N while wiping a circle) for ``--cycles`` cycles; its states and
references are kept, then replayed. On each replayed state, in order and each timed alone:

* ``check``: the state check (``Controller.check_state``);
* ``computeAllTerms``: Pinocchio's call;
* ``assemble``: the compiled assembly (7 array arguments);
* ``solve (ActiveSetSolver.solve)``: the active-set solve from Python, warm-started;
* ``solve_packed``: the same solve's compiled entry point called directly (3 arrays);
* ``finish``: the torque after the solve (6 arrays);
* ``proxsuite solve``: :class:`~qpwipe.control.solver.ProxQPSolver` on the same QP;
* ``fused_step``: state check, assembly, solve and finish in one compiled call (4 arrays and
  the time);
* ``FusedStep.step``: that call with the status and timing around it (what the step calls);
* ``Controller.step (active_set)`` and ``Controller.step (proxsuite)``: the whole step of a
  controller with each solver, given the state and the reference;

and the floors: ``perf_counter_ns`` (the timer, included in every figure), an empty compiled
function taking 4 arrays and one taking 19 (numba's dispatcher).

Back to back, everything is in the caches; ``benchmarks/step_latency.py`` measures the step in
the closed loop, where the plant's dynamics run between two steps.

Usage::

    python benchmarks/step_breakdown.py [--cycles 4000] [--json PATH]

Prints medians and p99 (µs) and writes them as JSON. Never asserts a timing.
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
import step_latency
from numba import njit

from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.assembly import assemble, finish
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.control.qp import ActiveSetSolver, active_set
from qpwipe.control.qp.fused_step import FusedStep, fused_step
from qpwipe.control.solver import ProxQPSolver, SolverSettings
from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState


@njit(nogil=True)
def _empty4(a, b, c, d):  # type: ignore[no-untyped-def]  # pragma: no cover - compiled
    return 0


@njit(nogil=True)
def _empty19(a, b, c, d, e, f, g, h, i, j, k, l, m, n, o, p, q, r, s):  # type: ignore[no-untyped-def]  # noqa: E741
    return 0


def record(robot: RobotModel, cycles: int) -> list[tuple[RobotState, np.ndarray, np.ndarray,
                                                           np.ndarray]]:
    """``cycles`` closed-loop states and references of the wiping circle in contact."""
    rotation = robot.tool_pose(robot.q_home).rotation
    circle = CircularPath(np.array([0.5, 0.0, step_latency.BOARD_Z]), 0.1)
    q0 = robot.inverse_kinematics(
        circle.position(0.0)
        - np.array([0.0, 0.0, step_latency.FORCE_N / step_latency.STIFFNESS_N_M]), rotation)
    profile = TrapezoidalProfile(0.0, circle.length, 5.0)
    reference = PathTrajectory(circle, profile, t_start=0.2)
    ctrl = Controller(robot)
    ctrl.enter_contact(np.eye(3), step_latency.FORCE_N)
    ctrl.tracking.reference.rotation[:] = rotation
    plant = PinocchioBackend(robot, environment=step_latency.board_wrench, substeps=4)
    plant.reset(q0)
    state = plant.read()
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    kept = []
    for _ in range(cycles):
        reference.sample_into(state.t, p, v, a)
        np.copyto(ctrl.tracking.reference.position, p)
        np.copyto(ctrl.tracking.reference.velocity, v)
        np.copyto(ctrl.tracking.reference.acceleration, a)
        kept.append((state.copy(), p.copy(), v.copy(), a.copy()))
        ctrl.step(state)
        plant.write(ctrl.command)
        state = plant.read()
    return kept


def make_controller(robot: RobotModel, name: str) -> Controller:
    ctrl = Controller(robot, ControllerConfig(solver=SolverSettings(name=name)))
    ctrl.enter_contact(np.eye(3), step_latency.FORCE_N)
    ctrl.tracking.reference.rotation[:] = robot.tool_pose(robot.q_home).rotation
    return ctrl


def run(cycles: int) -> dict[str, object]:
    robot = RobotModel()
    replay = record(robot, cycles)
    parts = make_controller(robot, "active_set")
    solver = parts.solver
    assert isinstance(solver, ActiveSetSolver)
    fused = parts._fused
    assert isinstance(fused, FusedStep)
    proxsuite = ProxQPSolver(8, 7)
    whole = {name: make_controller(robot, name) for name in ("active_set", "proxsuite")}
    terms = parts.terms
    addresses = terms.pinocchio_addresses
    problem = parts.problem
    x = solver.result.x
    arrays19 = [np.zeros(3) for _ in range(19)]
    arrays4 = arrays19[:4]
    times: dict[str, list[int]] = {}

    def timed(name: str, call: Callable[..., object], *args: object) -> None:
        t0 = time.perf_counter_ns()
        call(*args)
        t1 = time.perf_counter_ns()
        times.setdefault(name, []).append(t1 - t0)

    def set_reference(ctrl: Controller, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        np.copyto(ctrl.tracking.reference.position, p)
        np.copyto(ctrl.tracking.reference.velocity, v)
        np.copyto(ctrl.tracking.reference.acceleration, a)

    def nothing() -> None:
        return None

    gc.collect()
    gc.disable()
    try:
        for state, p, v, a in replay:
            set_reference(parts, p, v, a)
            q, dq, f_ext = state.q, state.dq, state.f_ext
            timed("perf_counter_ns", nothing)
            timed("empty compiled call, 4 arrays", _empty4, *arrays4)
            timed("empty compiled call, 19 arrays", _empty19, *arrays19)
            timed("check", parts.check_state, state)
            timed("computeAllTerms", pin.computeAllTerms, terms.model, terms.data, q, dq)
            timed("assemble", assemble, q, dq, f_ext, addresses, terms.buffer,
                  parts.parts_buffer, problem.buffer)
            timed("solve (ActiveSetSolver.solve)", solver.solve, problem)
            timed("solve_packed", active_set.solve_packed, problem.buffer, x, solver.workspace)
            timed("finish", finish, x, parts.parts_buffer, problem.buffer, terms.buffer,
                  parts._command_buffer, parts._active)
            timed("proxsuite solve", proxsuite.solve, problem)
            timed("fused_step", fused_step, q, dq, f_ext, state.t, fused.table)
            timed("FusedStep.step", fused.step, state)
            for name, ctrl in whole.items():
                set_reference(ctrl, p, v, a)
                timed(f"Controller.step ({name})", ctrl.step, state)
    finally:
        gc.enable()
    rows = {}
    for name, samples in times.items():
        us = np.asarray(samples) * 1e-3
        rows[name] = {"p50": float(np.percentile(us, 50)), "p99": float(np.percentile(us, 99)),
                      "n": len(us)}
    return {"machine": machine_info(), "cycles": cycles, "calls": rows}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=4000, help="states recorded and replayed")
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    args = parser.parse_args(argv)
    if args.cycles < 1:
        parser.error("--cycles must be >= 1")
    results = run(args.cycles)
    print(f"back to back on {args.cycles} closed-loop states (µs, the timer included)")
    print(f"{'call':34s} {'p50':>7s} {'p99':>7s}")
    for name, row in results["calls"].items():  # type: ignore[attr-defined]
        print(f"{name:34s} {row['p50']:7.2f} {row['p99']:7.2f}")
    print(f"machine: {results['machine']}")
    if args.json is not None:
        write_json(args.json, results)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
