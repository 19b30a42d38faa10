"""Cost per 1 kHz cycle of the estimated external wrench (``ForceSensorConfig.mode =
"estimated"``) against the ideal contact wrench.

The arm presses the pad on the board with 10 N (gravity plus ``J^T`` of the wrench, held by the
model) in the MuJoCo scene. Timed, interleaved in blocks so that machine noise hits all alike:

* ``backend_ideal`` and ``backend_estimated``: one ``MujocoBackend.write`` (the 1 ms step, the
  friction, the contact gate, the state) in each mode; their difference is the estimate's
  cost inside the backend;
* ``estimate``: ``EstimatedWrench.update`` alone (joint torque sample and observer);
* its parts: ``dynamics_terms`` (``computeAllTerms`` and the tool terms on the controller's
  model), ``coriolis`` (``computeCoriolisMatrix``), ``observer_kernel`` (the compiled
  update and the ``pinv(J^T)`` solve), ``joint_sensor`` (the ``tau_J`` sample).

Usage::

    python benchmarks/force_sensor.py [--cycles 5000] [--block 10] [--json PATH]

Prints the medians and 99th percentiles (µs) and, with ``--json``, writes them as JSON. Never
asserts a timing.
"""

from __future__ import annotations

import argparse
import gc
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin

from qpwipe.apps.files import write_json
from qpwipe.apps.machine import machine_info
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.backends.mujoco.config import ForceSensorConfig, SceneConfig
from qpwipe.backends.mujoco.sensor import observer_step
from qpwipe.robot.model import Q_HOME, RobotModel
from qpwipe.robot.state import TorqueCommand


def pressing_command(robot: RobotModel, q: np.ndarray, command: TorqueCommand) -> None:
    """Gravity plus J^T of a 10 N press, base frame, from the model at ``q`` [rad]."""
    J = pin.computeFrameJacobian(
        robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    )
    g = robot.gravity(q)
    command.set_total(g + J[2] * -10.0, g)


def timed(fn: Callable[[], None]) -> float:
    """Wall time [µs] of one call."""
    start = time.perf_counter_ns()
    fn()
    return (time.perf_counter_ns() - start) * 1e-3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=5000)
    parser.add_argument("--block", type=int, default=10)
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args()

    robot = RobotModel()
    q_touch = robot.inverse_kinematics(
        np.array([0.5, 0.0, 0.02]), robot.tool_pose(Q_HOME).rotation
    )
    scene = SceneConfig(robot_meshes=False)
    backends = {
        "backend_ideal": MujocoBackend(scene),
        "backend_estimated": MujocoBackend(scene, ForceSensorConfig(mode="estimated")),
    }
    commands = {name: TorqueCommand() for name in backends}
    for backend in backends.values():
        backend.reset(q_touch)
    estimator = backends["backend_estimated"]._estimator
    if estimator is None:
        raise RuntimeError("the estimated backend has no estimator")
    observer, sensor = estimator.observer, estimator.joint_sensor
    state = backends["backend_estimated"].read()
    parts: dict[str, Callable[[], None]] = {
        "estimate": lambda: estimator.update(state.q, state.dq),
        "dynamics_terms": lambda: observer.terms.update(state.q, state.dq),
        "coriolis": lambda: pin.computeCoriolisMatrix(
            observer._model, observer._coriolis_data, state.q, state.dq
        ),
        "observer_kernel": lambda: observer_step(
            observer.terms.buffer, observer._coriolis, state.dq, sensor.tau_J, observer._state,
            observer._gain, observer.period_s, False,
        ),
        "joint_sensor": sensor.measure,
    }
    samples: dict[str, list[float]] = {name: [] for name in [*backends, *parts]}

    def step(name: str) -> None:
        backend = backends[name]
        pressing_command(robot, backend.read().q, commands[name])
        samples[name].append(timed(lambda: backend.write(commands[name])))

    for _ in range(200):  # warm up (numba's and Pinocchio's first calls, the contact)
        for name in backends:
            step(name)
    gc.disable()
    try:
        done = 0
        while done < args.cycles:
            n = min(args.block, args.cycles - done)
            for name in backends:
                for _ in range(n):
                    step(name)
            for name, fn in parts.items():
                for _ in range(n):
                    samples[name].append(timed(fn))
            done += n
    finally:
        gc.enable()
    # the timed parts ran the observer on repeated states: restart it before reporting
    estimator.reset(state.q, state.dq)

    figures = {
        name: {"p50_us": float(np.median(v)), "p99_us": float(np.percentile(v, 99))}
        for name, v in samples.items()
    }
    extra = figures["backend_estimated"]["p50_us"] - figures["backend_ideal"]["p50_us"]
    print(f"{'':20s} {'p50 µs':>9s} {'p99 µs':>9s}")
    for name, f in figures.items():
        print(f"{name:20s} {f['p50_us']:9.2f} {f['p99_us']:9.2f}")
    print(f"estimated - ideal backend step, median: {extra:.2f} µs")
    if args.json is not None:
        write_json(args.json, {"cycles": args.cycles, "machine": machine_info(),
                               "figures": figures, "estimated_minus_ideal_p50_us": extra})
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
