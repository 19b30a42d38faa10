"""MuJoCo lockstep simulator backend: the wiping scene of :mod:`qpwipe.backends.mujoco.scene` at
1 kHz.

Each :meth:`MujocoBackend.write` applies the command's *total* torque (gravity included, as a
simulator needs) and advances exactly one control period (1 ms of simulated time, in
``SceneConfig.substeps`` physics steps); :meth:`MujocoBackend.read` returns the state after it.
A torque beyond the robot's limits is refused, as a Franka robot refuses it (nothing of that
command applied), unless the backend is built to clip it (``torque_limit="clip"``).

The external wrench ``RobotState.f_ext`` mimics libfranka's ``O_F_ext_hat_K``: base frame, moments
about the tool point (the centre of the pad's contact face), and Franka's sign: it is the wrench
*the robot applies to the environment*, so pressing down on a horizontal board reads
``f_ext[2] < 0``. It is the pad-board interaction only, like an ideal force-torque sensor between
pad and board: the normal contact forces (a MuJoCo ``contact`` sensor, ``reduce="netforce"``,
moved to the tool point) plus the friction, with the opposite sign of what the board applies to
the pad. A wrench applied with :meth:`MujocoBackend.apply_external_wrench` is not part of it.
That is the default, ``ForceSensorConfig.mode = "ideal"``; ``"estimated"`` computes it as
Franka does instead, from the joint torques and the controller's model
(:class:`~qpwipe.backends.mujoco.sensor.EstimatedWrench`: it sees every external wrench, lags,
and is biased where the model is wrong), and reports those joint torques as ``tau_J``.
Gaussian noise and a first-order low-pass filter are optional
(:class:`~qpwipe.backends.mujoco.config.ForceSensorConfig`, applied by
:class:`~qpwipe.backends.mujoco.sensor.ForceSensorModel`). The true contact wrench is always
:attr:`SimRobotState.contact_wrench`.

Friction: the pad-board pair is frictionless in MuJoCo and this backend applies an elasto-plastic
Coulomb friction at the tool point at the start of each cycle
(:class:`~qpwipe.backends.mujoco.friction.PadFriction`, which says why and how).

Timing of the samples: MuJoCo computes contact forces at the start of a physics step, so the
``f_ext`` returned after a ``write`` is the one of the cycle's last substep (0.5 ms old with the
default 2 substeps), while ``q``, ``dq`` and ``t`` are the state at the end of the cycle.
"""

from __future__ import annotations

import math
from typing import Literal

import mujoco
import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import finite_vector
from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.backends.mujoco.config import ForceSensorConfig, SceneConfig
from qpwipe.backends.mujoco.contact_gate import PlaneContactGate
from qpwipe.backends.mujoco.friction import PadFriction
from qpwipe.backends.mujoco.ink import InkGrid
from qpwipe.backends.mujoco.scene import build_scene
from qpwipe.backends.mujoco.sensor import EstimatedWrench, ForceSensorModel
from qpwipe.backends.mujoco.state import SimRobotState
from qpwipe.backends.mujoco.tool_push import ToolPush
from qpwipe.errors import BackendError, QpwipeValueError, TorqueLimitError
from qpwipe.robot.description import robot_description
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import N_JOINTS, TorqueCommand


class MujocoBackend(Backend):
    """The simulated arm (``SceneConfig.robot``) wiping a whiteboard, in lockstep (1 ms per
    :meth:`write`).

    Besides stepping MuJoCo, each cycle the backend applies the pad's friction (module docstring),
    updates the ink under a pad pressing with at least ``SceneConfig.wipe_force_threshold_n``
    and, with the default plane collision, enables the pad-board pair only while the pad's centre
    is over the board rectangle (an infinite plane would hold the pad up beside the board; a pad
    that went off the board and is more than 1 mm below its surface is not caught again when it
    comes back over it, as if it had hit the board's side). :attr:`contact_enabled` tells which.

    Args:
        config: The scene (defaults: :class:`qpwipe.backends.mujoco.config.SceneConfig`).
        sensor: Where ``f_ext`` comes from, its noise and filter (defaults: the exact contact
            wrench).
        q0: Initial configuration [rad] (default: the scene robot's home,
            ``robot_description(config.robot).q_home``).
        model: The controller's model, which the estimated mode's observer uses (default: the
            nominal ``RobotModel(pad=config.pad, robot=config.robot)``; unused in the ideal
            mode).
        torque_limit: What a torque beyond the robot's limits ``tau_max`` gets: ``"refuse"``
            (the default, as a Franka robot does): :meth:`submit` raises
            :class:`~qpwipe.errors.TorqueLimitError` naming the joint and nothing of the
            command is applied; ``"clip"``: it is clipped to the limits and counted, the
            motors' saturation (the robot stub's plant, whose own checks come first).

    Attributes:
        model: The compiled ``mujoco.MjModel``.
        data: Its ``mujoco.MjData`` (read it, but step only through :meth:`write` or
            :meth:`advance`).
        info: The scene's :class:`~qpwipe.backends.mujoco.scene.SceneInfo` (ids, geometry,
            damping, armature).
        ink: The :class:`~qpwipe.backends.mujoco.ink.InkGrid` of the board.
        clipped_cycles: Number of cycles since the last reset whose command was clipped to the
            torque limits (``torque_limit="clip"``).
        cycles: Number of cycles (steps: :meth:`write` or :meth:`advance`) since the last reset.
    """

    torque_convention = TorqueConvention.TOTAL
    paces_itself = False
    period_s = 1e-3

    def __init__(
        self,
        config: SceneConfig | None = None,
        sensor: ForceSensorConfig | None = None,
        q0: NDArray[np.float64] | None = None,
        model: RobotModel | None = None,
        torque_limit: Literal["refuse", "clip"] = "refuse",
    ) -> None:
        if torque_limit not in ("refuse", "clip"):
            raise QpwipeValueError(
                f"torque_limit must be 'refuse' or 'clip', got {torque_limit!r}"
            )
        self.torque_limit = torque_limit
        self._refuse = torque_limit == "refuse"
        self.config = config if config is not None else SceneConfig()
        self.sensor = sensor if sensor is not None else ForceSensorConfig()
        self.model, self.info = build_scene(self.config)
        self._q_home = robot_description(self.config.robot).q_home
        self.data = mujoco.MjData(self.model)
        self.ink: InkGrid = self.config.make_ink_grid()
        self._closed = False
        info = self.info
        self._substeps = self.config.substeps

        # Zero-copy views into MjData (the arm's joints/actuators are contiguous and first).
        q0_adr, v0_adr = info.qpos_adr[0], info.dof_adr[0]
        if info.qpos_adr != tuple(range(q0_adr, q0_adr + N_JOINTS)) or info.dof_adr != tuple(
            range(v0_adr, v0_adr + N_JOINTS)
        ):
            raise BackendError("MujocoBackend: the arm's joints are not contiguous in qpos/qvel")
        a0 = info.actuator_ids[0]
        self._qpos = self.data.qpos[q0_adr : q0_adr + N_JOINTS]
        self._qvel = self.data.qvel[v0_adr : v0_adr + N_JOINTS]
        self._ctrl = self.data.ctrl[a0 : a0 + N_JOINTS]
        self._act_force = self.data.actuator_force[a0 : a0 + N_JOINTS]
        self._bias = self.data.qfrc_bias[v0_adr : v0_adr + N_JOINTS]
        s = info.contact_sensor_adr
        self._sensor = self.data.sensordata[s : s + 10]
        self._tool_pos = self.data.site_xpos[info.tool_site_id]
        self._push = ToolPush(self._tool_pos, self.data.xipos[info.pad_body_id],
                              self.data.xfrc_applied[info.pad_body_id])
        self._tau_max = np.array(info.tau_max)
        self._tau_min = -self._tau_max

        # Board frame, as Python floats for the per-cycle projection.
        R = np.array(info.board_rotation)
        self._board_R = R
        self._board_c = np.array(info.board_center)
        self._normal = R[:, 2].copy()
        self._board_R_list: list[list[float]] = R.tolist()
        self._board_c_list: list[float] = self._board_c.tolist()
        self._normal_list: list[float] = self._normal.tolist()
        self._tau_max_list: list[float] = self._tau_max.tolist()

        # Per-cycle buffers (no allocation on the 1 kHz path).
        self._wrench = np.zeros(6)  # exact contact wrench, Franka's sign
        self._wrench_sensor = ForceSensorModel(self.sensor, self.period_s)
        self._exact_sensor = self._wrench_sensor.exact
        self._estimator: EstimatedWrench | None = None
        if self.sensor.mode == "estimated":
            robot = model if model is not None else RobotModel(pad=self.config.pad,
                                                                 robot=self.config.robot)
            self._estimator = EstimatedWrench(self.data, info, robot, self.sensor, self.period_s)
        self._pad_force = 0.0
        self._tool_board = (0.0, 0.0, 0.0)
        self._gate = PlaneContactGate(self.model, info.contact_pair_id, self.config.board_size)
        self._gate_contact = self.config.board_collision == "plane"

        self._friction = PadFriction(self.model, self.data, self.config, info)

        self._tau_J = np.zeros(N_JOINTS)  # the state's tau_J, kept typed as an array
        self._state = SimRobotState(
            tau_J=self._tau_J, perturbed=info.perturbed, contact_wrench=self._wrench
        )
        self.clipped_cycles = 0
        self.cycles = 0
        self._pending = False  # a submitted command waits for advance()
        self._pending_clipped = False
        self.reset(q0)

    # ------------------------------------------------------------------ Backend interface

    def read(self) -> SimRobotState:
        """The state after the last step (:meth:`write` or :meth:`advance`) or :meth:`reset`,
        updated in place.

        ``t`` [s] is the simulated time, ``q`` [rad], ``dq`` [rad/s], ``f_ext`` [N, N m] (base
        frame, about the tool point, robot-on-environment sign), ``tau_J`` [N m] the actuator
        torques actually applied (after clipping; in the estimated mode, what the joint torque
        sensors measure).
        """
        self._check_open()
        return self._state

    def write(self, command: TorqueCommand) -> None:
        """Apply ``command.tau_total`` [N m] and advance 1 ms: the same as :meth:`submit` then
        :meth:`advance`.

        Raises:
            QpwipeValueError: the torque is not 7 finite numbers.
            TorqueLimitError: a torque beyond ``tau_max`` (``torque_limit="refuse"``); nothing
                is applied and time does not advance.
            BackendError: the backend is closed, or the simulation diverged.
        """
        self.submit(command)
        self.advance()

    def submit(self, command: TorqueCommand) -> None:
        """Take ``command.tau_total`` [N m] as the actuators' torque for the next
        :meth:`advance`, without advancing time: the state stays the one the command answers.
        A second ``submit`` before ``advance`` replaces the first. A torque beyond ``tau_max``
        is refused or clipped (``torque_limit``).

        Raises:
            QpwipeValueError: the torque is not 7 finite numbers (nothing is changed then).
            TorqueLimitError: a torque beyond ``tau_max`` with ``torque_limit="refuse"``:
                nothing is changed, the actuators keep the last command taken.
            BackendError: the backend is closed.
        """
        if self._closed:
            raise BackendError("MujocoBackend is closed")
        tau = command.tau_total
        if tau.shape != (N_JOINTS,):
            raise QpwipeValueError(f"TorqueCommand.tau_total must have shape (7,), got {tau.shape}")
        # Python scalars: for 7 numbers this is several times cheaper than numpy ufunc calls.
        values = tau.tolist()
        if self._refuse:
            for i, limit in enumerate(self._tau_max_list):
                v = values[i]
                if not -limit <= v <= limit:  # NaN fails this too
                    self._refuse_torque(values, i)
            self._ctrl[:] = values
            self._pending = True
            self._pending_clipped = False
            return
        clipped = False
        for i, limit in enumerate(self._tau_max_list):
            v = values[i]
            if v > limit:
                values[i] = limit
                clipped = True
            elif v < -limit:
                values[i] = -limit
                clipped = True
            elif v != v:  # NaN (infinities are caught by the two branches above)
                raise QpwipeValueError(
                    f"TorqueCommand.tau_total must be finite, got {tau.tolist()}"
                )
        if clipped:
            for v in tau.tolist():
                if not math.isfinite(v):
                    raise QpwipeValueError(
                        f"TorqueCommand.tau_total must be finite, got {tau.tolist()}"
                    )
        self._ctrl[:] = values
        self._pending = True
        self._pending_clipped = clipped

    def advance(self) -> None:
        """Step the simulation 1 ms with the torque :meth:`submit` took (the external wrench,
        the contact gate and the pad's friction included) and update the state.

        Raises:
            BackendError: the backend is closed, no command was submitted since the last step,
                or the simulation diverged.
        """
        if self._closed:
            raise BackendError("MujocoBackend is closed")
        if not self._pending:
            raise BackendError(
                "MujocoBackend.advance: no command submitted since the last step "
                "(call submit(command) first, or write(command) for both)"
            )
        self._pending = False
        clipped = self._pending_clipped
        if clipped:
            self.clipped_cycles += 1
        if self._push.active:
            self._push.apply()
        if self._gate_contact:
            self._gate.update(self._tool_board)
        x_b, y_b, _ = self._tool_board
        self._friction.apply(self._pad_force, x_b, y_b)
        mujoco.mj_step(self.model, self.data, nstep=self._substeps)
        self.cycles += 1
        self._update_state(clipped)
        if not math.isfinite(self._state.dq.sum()):
            raise BackendError(
                f"MuJoCo simulation diverged at t = {self.data.time:.4f} s (non-finite velocity)"
            )

    def reset(self, q: NDArray[np.float64] | None = None) -> SimRobotState:
        """Put the arm at rest at ``q`` [rad] (default: the scene robot's home), time 0.

        The actuators are left holding the arm against gravity (``ctrl`` = gravity torque, clipped)
        until the first :meth:`write`, so ``f_ext`` and ``tau_J`` describe a held arm. The ink,
        the wrench filter, the noise generators, the external wrench and the counters are reset;
        the estimated mode's observer restarts from its static estimate of the held arm.
        """
        self._check_open()
        q = self._q_home.copy() if q is None else finite_vector("q", q, N_JOINTS)
        mujoco.mj_resetData(self.model, self.data)
        self._gate.enable()
        self._qpos[:] = q
        self._qvel[:] = 0.0
        self._push.clear()
        self.data.xfrc_applied[:] = 0.0
        self.data.qfrc_applied[:] = 0.0
        self._friction.reset()
        mujoco.mj_forward(self.model, self.data)  # qfrc_bias = gravity at rest
        np.clip(self._bias, self._tau_min, self._tau_max, out=self._ctrl)
        mujoco.mj_forward(self.model, self.data)
        self.ink.reset()
        self._wrench_sensor.reset()
        self.clipped_cycles = 0
        self.cycles = 0
        self._pending = False
        self._pending_clipped = False
        self._update_state(False, wipe=False, prime=True)
        if self._gate_contact:
            self._gate.update(self._tool_board)
            mujoco.mj_forward(self.model, self.data)
            self._update_state(False, wipe=False, prime=True)
        return self._state

    def close(self) -> None:
        """Release the simulator; safe to call twice. Later reads and writes raise."""
        if self._closed:
            return
        self._closed = True
        del self._qpos, self._qvel, self._ctrl, self._act_force, self._bias
        del self._sensor, self._tool_pos, self._push
        self._friction.close()
        self._estimator = None  # it holds views into the data
        self.data = None

    # ------------------------------------------------------------------ extras

    @property
    def perturbed(self) -> bool:
        """True when the simulated robot is deliberately different from the controller's model."""
        return self.info.perturbed

    @property
    def coverage(self) -> float:
        """Fraction of the ink wiped so far, in [0, 1]."""
        return self.ink.coverage

    @property
    def pad_contact_normal_force_n(self) -> float:
        """True pressing force [N] of the pad on the board, along the board's inward normal."""
        return self._pad_force

    @property
    def contact_wrench(self) -> NDArray[np.float64]:
        """True pad-board wrench [N, N m] of the last step, as :attr:`SimRobotState.contact_wrench`
        (a copy)."""
        return self._wrench.copy()

    @property
    def sim_time_s(self) -> float:
        """Simulated time [s] since the last reset."""
        self._check_open()
        return float(self.data.time)

    @property
    def board_surface_point(self) -> NDArray[np.float64]:
        """Centre of the board's writing surface, base frame [m] (a copy)."""
        return self._board_c.copy()

    @property
    def board_normal(self) -> NDArray[np.float64]:
        """Outward unit normal of the board's writing surface, base frame (a copy)."""
        return self._normal.copy()

    @property
    def board_rotation(self) -> NDArray[np.float64]:
        """Board frame axes in the base frame, columns x, y, normal (a copy)."""
        return self._board_R.copy()

    @property
    def tool_position(self) -> NDArray[np.float64]:
        """Position [m] of the tool site (pad contact face centre), base frame, at the last
        kinematics evaluation (a copy)."""
        self._check_open()
        return np.array(self._tool_pos)

    def board_point_to_base(self, p_board: NDArray[np.float64]) -> NDArray[np.float64]:
        """Base-frame coordinates [m] of a point given in the board frame [m]."""
        return self.info.board_to_base(finite_vector("p_board", p_board, 3))

    def base_point_to_board(self, p_base: NDArray[np.float64]) -> NDArray[np.float64]:
        """Board-frame coordinates [m] of a point given in the base frame [m]."""
        return self.info.base_to_board(finite_vector("p_base", p_base, 3))

    def apply_external_wrench(
        self,
        force: NDArray[np.float64] | None = None,
        torque: NDArray[np.float64] | None = None,
    ) -> None:
        """Push on the tool from outside: ``force`` [N] at the tool point, ``torque`` [N m].

        Both in the base frame, the wrench the *environment applies to the robot* at the tool
        point (the centre of the pad's contact face). It is applied through
        ``MjData.xfrc_applied`` of the pad's body, re-expressed about that body's centre of mass
        at the start of every cycle, and stays on until changed; pass nothing (or zeros) to
        remove it. It is not part of ``f_ext``, which reads the pad-board contact only.
        """
        self._check_open()
        self._push.set(np.zeros(3) if force is None else finite_vector("force", force, 3),
                       np.zeros(3) if torque is None else finite_vector("torque", torque, 3))

    # ------------------------------------------------------------------ internals

    def _refuse_torque(self, values: list[float], joint: int) -> None:
        """Raise for the torque of ``joint`` (index) in ``values`` [N m]."""
        if not all(math.isfinite(v) for v in values):
            raise QpwipeValueError(f"TorqueCommand.tau_total must be finite, got {values}")
        limit = self._tau_max_list[joint]
        raise TorqueLimitError(
            f"MujocoBackend.submit at t = {self.data.time:.4f} s: joint {joint + 1} torque "
            f"{values[joint]:.6g} N m is beyond its limit +-{limit} N m (tau_max); the command "
            "was refused and nothing of it applied (the actuators keep the last command taken)"
        )

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError("MujocoBackend is closed")

    @property
    def contact_enabled(self) -> bool:
        """False while the pad is off the board (plane collision only): no contact then."""
        return self._gate.enabled

    @property
    def friction_wrench(self) -> NDArray[np.float64]:
        """Friction the board applied to the pad during the last cycle: force [N] at the tool
        point and torque [N m] about the board normal, base frame, ``[f; m]`` (a copy)."""
        return np.concatenate([self._friction.force, self._friction.torque])

    def _update_state(self, clipped: bool, wipe: bool = True, prime: bool = False) -> None:
        state = self._state
        state.t = self.data.time
        state.q[:] = self._qpos
        state.dq[:] = self._qvel
        self._tau_J[:] = self._act_force

        # Net contact wrench the pad exerts on the board (sensor: found, force, torque, pos),
        # moved from the force-weighted contact centroid to the tool point. Python floats: six
        # numbers, cheaper than numpy calls.
        found, fx, fy, fz, tx, ty, tz, cx, cy, cz = self._sensor.tolist()
        px, py, pz = self._tool_pos.tolist()
        if found > 0.0:
            rx, ry, rz = cx - px, cy - py, cz - pz
            nx, ny, nz = self._normal_list
            self._pad_force = max(0.0, -(fx * nx + fy * ny + fz * nz))
            mx = tx + ry * fz - rz * fy
            my = ty + rz * fx - rx * fz
            mz = tz + rx * fy - ry * fx
        else:
            fx = fy = fz = mx = my = mz = 0.0
            self._pad_force = 0.0
        friction = self._friction
        if friction.active:  # the pad pushes the board back with minus its friction
            gx, gy, gz = friction.force.tolist()
            hx, hy, hz = friction.torque.tolist()
            fx, fy, fz, mx, my, mz = fx - gx, fy - gy, fz - gz, mx - hx, my - hy, mz - hz
        wrench = (fx, fy, fz, mx, my, mz)
        self._wrench[:] = wrench

        estimator = self._estimator
        if estimator is not None:
            if prime:  # a reset: no time has passed
                estimator.reset(state.q, state.dq)
            else:
                estimator.update(state.q, state.dq)
            self._tau_J[:] = estimator.tau_J
            self._wrench_sensor.measure_into(estimator.wrench, state.f_ext)
        elif self._exact_sensor:
            state.f_ext[:] = wrench
        else:
            self._wrench_sensor.measure_into(self._wrench, state.f_ext)

        # Tool point in the board frame (x, y on the surface, z = height above it).
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._board_R_list
        bx, by, bz = self._board_c_list
        dx, dy, dz = px - bx, py - by, pz - bz
        x_b = r00 * dx + r10 * dy + r20 * dz
        y_b = r01 * dx + r11 * dy + r21 * dz
        self._tool_board = (x_b, y_b, r02 * dx + r12 * dy + r22 * dz)
        if wipe and self._pad_force >= self.ink.force_threshold_n:
            self.ink.update(x_b, y_b, self._pad_force, state.t)

        state.pad_normal_force_n = self._pad_force
        state.coverage = self.ink.coverage
        state.torque_clipped = clipped


__all__ = ["MujocoBackend", "SimRobotState"]
