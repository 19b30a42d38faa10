"""TSID (stack-of-tasks/tsid) on the wiping QP of ``benchmarks/step_latency.py``, as a peer.

:class:`TsidWiping` formulates, with TSID's own objects, the problem qpwipe's ``Controller``
solves in contact, as close as TSID's building blocks allow:

* ``TaskSE3Equality`` on the tool frame with qpwipe's tracking gains (``kp_pos``, ``kd_pos``,
  ``kp_rot``, ``kd_rot``), errors in base-frame axes (``useLocalFrame(False)``), the board
  normal (z: the benchmark's board is horizontal) released with ``setMask`` in contact,
  weight ``tracking_weight``;
* in contact, qpwipe's normal-damping row (its force task's row 1): a second
  ``TaskSE3Equality`` on z alone with ``Kp = 0``, ``Kd = kd_normal``, a reference at rest,
  weight ``normal_weight``, so that the released axis is damped as qpwipe damps it rather than
  left to the posture task;
* ``TaskJointPosture`` toward ``q_home`` with qpwipe's posture gains and weight;
* ``TaskJointPosVelAccBounds`` as a hard constraint: qpwipe's position limits less
  ``position_margin_rad``, velocity limits less ``velocity_margin``, Franka's acceleration
  limits (TSID's viability bound brakes at those, qpwipe's at ``braking_fraction`` of them);
* ``TaskActuationBounds`` set every cycle to qpwipe's torque window
  (:class:`qpwipe.control.limits.torque.TorqueBounds`: the torque box intersected with the
  1 N m per cycle rate limit around this controller's previous command, with qpwipe's
  margins), a hard constraint;
* the measured wrench in ``h`` (``Measured6dWrench``, base-frame axes at the tool, TSID's sign:
  the wrench the environment applies, ``-f_ext``), so ``tau = M ddq + h + J^T f_ext``;
* TSID's eiquadprog (``SolverHQuadProgFast``), sized once.

What differs, by construction: qpwipe has a normal-force variable driven by a PI law and a
friction feedforward, TSID (without a rigid contact, which a sliding pad is not) compensates
the whole measured wrench instead, so the torques differ by ``J^T`` of the difference between
qpwipe's commanded force and the measured wrench; qpwipe's tracking has an integral term,
TSID's none; qpwipe's admittance term (0 by default) is not reproduced. The two agree where
the problems coincide (``tests/test_tsid_variant.py``): in free space, with qpwipe's integral
off, the torque and the tool acceleration match; in contact, the tool accelerations match.

TSID must be built against the installed Pinocchio (its wheel's ``RobotWrapper`` raises
``MemoryError`` with pin 4.1): see docs/benchmarks.md. :func:`build_peer` raises
:class:`TsidUnavailable` with the reason where it is not.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np
import pinocchio as pin
from numba import njit

from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.control.controller import ControllerConfig
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

CONTACT_MASK = np.array([1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
"""The SE3 task's axes in contact (base frame ``[x y z rx ry rz]``): z, the board normal, is
released."""
FREE_MASK = np.ones(6)
NORMAL_MASK = np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0])
"""The normal-damping task's one axis, z (the benchmark's board normal)."""


class TsidUnavailable(RuntimeError):
    """TSID cannot run here; the message says why and what to install."""


@njit(cache=True, nogil=True)
def _torque_window(gravity: np.ndarray, tau_d_prev: np.ndarray, tau_max: np.ndarray,
                   max_step: np.ndarray, f_ext: np.ndarray, lower: np.ndarray,
                   upper: np.ndarray, wrench: np.ndarray) -> None:  # pragma: no cover
    """qpwipe's ``TorqueBounds.update`` ([N m], total torque) into ``lower``, ``upper``, and
    TSID's measured wrench ``-f_ext`` into ``wrench``, in one compiled call."""
    for i in range(gravity.shape[0]):
        centre = gravity[i] + tau_d_prev[i]
        lo = max(centre - max_step[i], gravity[i] - tau_max[i], -tau_max[i])
        up = min(centre + max_step[i], gravity[i] + tau_max[i], tau_max[i])
        lower[i] = min(lo, up)
        upper[i] = up
    for i in range(6):
        wrench[i] = -f_ext[i]


class TsidWiping:
    """The wiping QP in TSID, built once; :meth:`step` per cycle.

    Args:
        robot: qpwipe's model (TSID's ``RobotWrapper`` is built on the same Pinocchio model).
        rotation: The tool's reference orientation, base frame (3, 3).
        config: qpwipe's controller settings whose gains, weights and margins are used.
        in_contact: Release the board normal (z) from the start (see :meth:`set_contact`).
    """

    def __init__(self, robot: RobotModel, rotation: np.ndarray,
                 config: ControllerConfig | None = None, in_contact: bool = True) -> None:
        import tsid  # the caller (build_peer) turns an ImportError into TsidUnavailable

        cfg = config if config is not None else ControllerConfig()
        self.config = cfg
        self.robot = robot
        model = robot.model
        limits = robot.limits
        frame = model.frames[robot.tool_frame_id].name
        # fixed base: TSID's two-argument (model, verbose) constructor assumes a floating
        # base and would leave 1 actuated joint of 7
        self._wrapper = tsid.RobotWrapper(model, tsid.FIXED_BASE_SYSTEM, False)
        q0, v0 = robot.q_home.copy(), np.zeros(robot.nv)
        self.formulation = tsid.InverseDynamicsFormulationAccForce("qpwipe-tsid", self._wrapper,
                                                                  False)
        self.formulation.computeProblemData(0.0, q0, v0)

        self.se3 = tsid.TaskSE3Equality("tracking", self._wrapper, frame)
        self.se3.setKp(np.array([cfg.kp_pos] * 3 + [cfg.kp_rot] * 3))
        self.se3.setKd(np.array([cfg.kd_pos] * 3 + [cfg.kd_rot] * 3))
        self.se3.useLocalFrame(False)
        self.in_contact = in_contact
        self.se3.setMask(CONTACT_MASK if in_contact else FREE_MASK)
        self.formulation.addMotionTask(self.se3, cfg.tracking_weight, 1, 0.0)
        self._sample = tsid.TrajectorySample(12, 6)
        self._pose = np.zeros(12)  # [p; vec(R)] (column-major), TSID's SE3 sample
        self._pose[3:] = np.asarray(rotation, dtype=float).reshape(9, order="F")
        self._twist = np.zeros(6)
        self._accel = np.zeros(6)

        self.normal = tsid.TaskSE3Equality("normal-damping", self._wrapper, frame)
        self.normal.setKp(np.zeros(6))
        self.normal.setKd(np.full(6, cfg.kd_normal))
        self.normal.useLocalFrame(False)
        self.normal.setMask(NORMAL_MASK)
        normal_ref = tsid.TrajectorySample(12, 6)
        normal_ref.value(self._pose)  # Kp = 0: only the velocity (0) and acceleration (0) count
        normal_ref.derivative(np.zeros(6))
        normal_ref.second_derivative(np.zeros(6))
        self.normal.setReference(normal_ref)
        if in_contact:
            self.formulation.addMotionTask(self.normal, cfg.normal_weight, 1, 0.0)

        posture = tsid.TaskJointPosture("posture", self._wrapper)
        posture.setKp(np.full(robot.nv, cfg.kp_posture))
        posture.setKd(np.full(robot.nv, cfg.kd_posture))
        posture_ref = tsid.TrajectorySample(robot.nv)
        posture_ref.value(robot.q_home.copy())
        posture_ref.derivative(np.zeros(robot.nv))
        posture_ref.second_derivative(np.zeros(robot.nv))
        posture.setReference(posture_ref)
        self.formulation.addMotionTask(posture, cfg.posture_weight, 1, 0.0)
        self._posture = posture

        bounds = tsid.TaskJointPosVelAccBounds("joint-bounds", self._wrapper, cfg.dt, False)
        bounds.setPositionBounds(limits.q_min + cfg.position_margin_rad,
                                 limits.q_max - cfg.position_margin_rad)
        bounds.setVelocityBounds(limits.dq_max * (1.0 - cfg.velocity_margin))
        bounds.setAccelerationBounds(limits.ddq_max.copy())
        self.formulation.addMotionTask(bounds, 1.0, 0, 0.0)
        self._bounds = bounds

        self.actuation = tsid.TaskActuationBounds("torque-window", self._wrapper)
        self.tau_max = limits.tau_max * (1.0 - cfg.torque_margin)
        self.max_step = limits.dtau_max * cfg.dt * (1.0 - cfg.rate_margin)
        self.actuation.setBounds(-self.tau_max, self.tau_max)
        self.formulation.addActuationTask(self.actuation, 1.0, 0, 0.0)

        self.measured = tsid.Measured6dWrench("measured-wrench", self._wrapper, frame)
        self.measured.useLocalFrame(False)
        self.formulation.addMeasuredForce(self.measured)

        self.solver = tsid.SolverHQuadProgFast("eiquadprog")
        self.solver.resize(self.formulation.nVar, self.formulation.nEq, self.formulation.nIn)

        self._gravity_data = model.createData()
        self._model = model
        self.tau_d_prev = np.zeros(robot.nv)
        """The last command without gravity [N m] (the rate limit's centre)."""
        self.tau_lower = np.zeros(robot.nv)
        self.tau_upper = np.zeros(robot.nv)
        """This cycle's torque window [N m] (total torque)."""
        self._wrench = np.zeros(6)
        self.command = TorqueCommand()
        self.solution: Any = None
        """TSID's ``HQPOutput`` of the last :meth:`step`."""
        self.set_reference(robot.tool_pose(q0).translation, np.zeros(3), np.zeros(3))

    def set_contact(self, in_contact: bool) -> None:
        """Release the board normal (z) in contact; track all six axes in free space.

        The formulation sizes a task's rows when the task is added: a mask changed afterwards
        leaves a stale row in the problem (TSID copies 5 rows into 6 without a check), so the
        task is removed and added again with its new mask."""
        if in_contact == self.in_contact:
            return
        self.formulation.removeTask(self.se3.name, 0.0)
        self.se3.setMask(CONTACT_MASK if in_contact else FREE_MASK)
        self.formulation.addMotionTask(self.se3, self.config.tracking_weight, 1, 0.0)
        if in_contact:
            self.formulation.addMotionTask(self.normal, self.config.normal_weight, 1, 0.0)
        else:
            self.formulation.removeTask(self.normal.name, 0.0)
        self.in_contact = in_contact

    def set_reference(self, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> None:
        """The tool's reference position [m], velocity [m/s] and acceleration [m/s^2], base
        frame (the orientation stays the constructor's, at rest)."""
        self._pose[:3] = p
        self._twist[:3] = v
        self._accel[:3] = a
        sample = self._sample
        sample.value(self._pose)
        sample.derivative(self._twist)
        sample.second_derivative(self._accel)
        self.se3.setReference(sample)

    def step(self, state: RobotState) -> np.ndarray:
        """One cycle: the torque window and the measured wrench, TSID's problem data, the
        eiquadprog solve; returns the total torque [N m] (a new array, as TSID returns it)."""
        gravity = pin.computeGeneralizedGravity(self._model, self._gravity_data, state.q)
        _torque_window(gravity, self.tau_d_prev, self.tau_max, self.max_step, state.f_ext,
                       self.tau_lower, self.tau_upper, self._wrench)
        self.actuation.setBounds(self.tau_lower, self.tau_upper)
        self.measured.setMeasuredContactForce(self._wrench)
        data = self.formulation.computeProblemData(state.t, state.q, state.dq)
        self.solution = self.solver.solve(data)
        tau = self.formulation.getActuatorForces(self.solution)
        np.subtract(tau, gravity, out=self.tau_d_prev)
        self.command.set_total(tau, gravity)
        return tau

    @property
    def status(self) -> int:
        """eiquadprog's status of the last solve (0: solved)."""
        return int(self.solution.status)

    def accelerations(self) -> np.ndarray:
        """The last solution's joint accelerations [rad/s^2]."""
        return np.asarray(self.formulation.getAccelerations(self.solution))


def build_peer(robot: RobotModel, rotation: np.ndarray, in_contact: bool = True,
               config: ControllerConfig | None = None) -> TsidWiping:
    """:class:`TsidWiping` for ``robot`` (in contact by default).

    Raises:
        TsidUnavailable: tsid is not importable, or its ``RobotWrapper`` cannot take this
            Pinocchio's model (the tsid wheel against pin 4.1); the message says which.
    """
    try:
        import tsid  # noqa: F401
    except ImportError as exc:
        raise TsidUnavailable(
            f"tsid is not importable ({exc}); `make tsid` builds it against the installed "
            "Pinocchio (docs/benchmarks.md, 'TSID as a peer')") from exc
    try:
        peer = TsidWiping(robot, rotation, config, in_contact)
    except MemoryError as exc:
        raise TsidUnavailable(
            "tsid.RobotWrapper raised MemoryError: this tsid was built against another "
            "Pinocchio than the installed one; `make tsid` rebuilds it from source "
            "(docs/benchmarks.md, 'TSID as a peer')") from exc
    return peer


class ReplayPlant(Backend):
    """A plant that replays another plant's states: :meth:`read` returns, in order, copies of
    what ``source.read()`` returned (a recorder is put on ``source``), :meth:`write` does
    nothing. The TSID row of the step benchmark runs on qpwipe's own states this way."""

    torque_convention = TorqueConvention.TOTAL
    paces_itself = False

    def __init__(self, source: Backend, max_pending: int = 100_000) -> None:
        self._pending: deque[RobotState] = deque(maxlen=max_pending)
        self.nonfinite_commands = 0
        """Commands written with a NaN or infinite torque: eiquadprog can return such a
        solution with TSID's status still 0 (optimal), so the count is kept here, off the
        timed step."""
        read = source.read

        def recording_read() -> RobotState:
            state = read()
            self._pending.append(state.copy())
            return state

        source.read = recording_read  # type: ignore[method-assign]
        self._last = RobotState()

    def read(self) -> RobotState:
        if self._pending:
            self._last = self._pending.popleft()
        return self._last

    def write(self, command: TorqueCommand) -> None:
        """Counts a non-finite command; the replayed states do not depend on this controller."""
        if not np.all(np.isfinite(command.tau_total)):
            self.nonfinite_commands += 1

    def reset(self, q: np.ndarray | None = None) -> RobotState:
        """Forget the pending states; returns the last one replayed."""
        self._pending.clear()
        return self._last

    def close(self) -> None:
        self._pending.clear()
