"""The simulated external-wrench reading ``f_ext``: ideal or estimated Franka's way, then noisy.

Franka's ``O_F_ext_hat_K`` is not a force sensor's reading: it is *estimated* from the joint
torque sensors and the robot's model. :class:`~qpwipe.backends.mujoco.config.ForceSensorConfig`
chooses between the exact pad-board contact wrench (``mode = "ideal"``) and that estimate
(``"estimated"``, :class:`EstimatedWrench`); :class:`ForceSensorModel` then adds white gaussian
noise and a first-order low-pass filter (with the default configuration, none).

The estimate, each 1 ms cycle ``k`` (period ``T``), base frame, tool point:

1. ``tau_J`` (:class:`JointTorqueSensor`): the torque the joint torque sensors measure, the
   actuator torque minus the simulated joint losses (damping, dry friction, armature) that act
   before the sensor, as the mean over the cycle, plus optional noise;
2. ``tau_ext_hat`` (:class:`MomentumObserver`): De Luca's generalized-momentum observer on the
   *controller's* model (M, C, g from Pinocchio), ``r = K_O (p - p(0) - int(tau_J + C^T dq - g +
   r) dt)`` with ``p = M dq``, discretised so that ``r`` follows the external joint torque as a
   first-order filter of bandwidth ``K_O``;
3. ``f_ext = -pinv(J^T) r``: the wrench at the tool, with Franka's sign (the robot on the
   environment: ``r`` is the torque the environment applies to the robot).

A model that differs from the simulated robot (masses, pad) leaves a bias ``pinv(J^T) (g_sim -
g_model)`` at rest that depends on the configuration, as on the real robot.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe._compiled import A2, F1, R1, B, F, Layout, compiled, void
from qpwipe.backends.mujoco.config import ForceSensorConfig
from qpwipe.backends.mujoco.scene import SceneInfo
from qpwipe.robot.dynamics import DynamicsTerms, terms_views
from qpwipe.robot.model import RobotModel

N = 7
"""Arm joints."""

PINV_REGULARISATION = 1e-10
"""``lambda`` of ``pinv(J^T) = (J J^T + lambda I)^-1 J``: it keeps the 6x6 solve defined at a
singular configuration, and changes the wrench by a relative ``lambda / sigma_min(J)^2``
(below 1e-7 over the wiping workspace, where ``sigma_min(J)^2`` is above 1e-3)."""

OBSERVER = Layout(
    ("integral", (N,)), ("tau_ext", (N,)), ("gamma", (N,)), ("wrench", (6,)), ("JJt", (6, 6)),
    ("rhs", (6,)),
)
""":class:`MomentumObserver`'s state: ``p(0) + int(...)`` [N m s], the estimate ``r`` [N m],
the last ``C^T dq - g`` [N m], the wrench [N, N m] and the pseudo-inverse's scratch."""
_O_INT, _O_TAU, _O_GAMMA, _O_WRENCH, _O_JJT, _O_RHS = OBSERVER.offsets.values()

JOINT_SENSOR = Layout(
    ("armature", (N,)), ("damping", (N,)), ("dry", (N,)), ("dq_prev", (N,)), ("noise", (N,)),
    ("tau_J", (N,)),
)
""":class:`JointTorqueSensor`'s buffer: the sim's armature [kg m^2] and damping [N m s/rad],
the last dry friction [N m], velocity [rad/s] and noise sample [N m], and ``tau_J`` [N m]."""
_J_ARM, _J_DAMP, _J_DRY, _J_DQ, _J_NOISE, _J_TAU = JOINT_SENSOR.offsets.values()


@compiled(void(F1, A2, R1, R1, F1, F, F, B))
def observer_step(
    terms: np.ndarray, coriolis: np.ndarray, dq: np.ndarray, tau_J: np.ndarray,
    state: np.ndarray, gain: float, period: float, prime: bool,
) -> None:  # pragma: no cover - compiled
    """One cycle of :class:`MomentumObserver` on ``state`` (OBSERVER), from the model's terms
    at ``(q_k, dq_k)`` (``terms``: TERMS, after :meth:`DynamicsTerms.update`), its Coriolis
    matrix ``C`` and the cycle's ``tau_J``:

    * ``gamma_k = C^T dq_k - g_k``, ``p_k = M_k dq_k``;
    * ``s_k = s_{k-1} + T (tau_J + (gamma_k + gamma_{k-1}) / 2 + r_{k-1})``, ``r_k = K (p_k -
      s_k)``, with ``s_0 = p_0`` (``s`` is ``p(0) + int(...)``), so that ``r_k = (1 - K T)
      r_{k-1} + K T tau_ext``;
    * ``prime``: instead, set ``r`` to the quasi-static residual ``-(tau_J + gamma)`` (the
      external torque when the momentum is constant) and ``s`` to match it;
    * the wrench ``-(J J^T + lambda I)^-1 J r`` (Cholesky of the 6x6 matrix).
    """
    M, _, g, J, _, _, _, _ = terms_views(terms)
    integral = state[_O_INT:_O_INT + N]
    r = state[_O_TAU:_O_TAU + N]
    gamma_prev = state[_O_GAMMA:_O_GAMMA + N]
    wrench = state[_O_WRENCH:_O_WRENCH + 6]
    L = state[_O_JJT:_O_JJT + 36].reshape((6, 6))
    rhs = state[_O_RHS:_O_RHS + 6]
    for i in range(N):
        gamma = -g[i]
        p = 0.0
        for j in range(N):
            gamma += coriolis[j, i] * dq[j]
            p += M[i, j] * dq[j]
        if prime:
            r[i] = -(tau_J[i] + gamma)
            integral[i] = p - r[i] / gain
        else:
            integral[i] += period * (tau_J[i] + 0.5 * (gamma + gamma_prev[i]) + r[i])
            r[i] = gain * (p - integral[i])
        gamma_prev[i] = gamma
    for a in range(6):
        s = 0.0
        for k in range(N):
            s += J[a, k] * r[k]
        rhs[a] = s
        for b in range(a + 1):
            s = PINV_REGULARISATION if a == b else 0.0
            for k in range(N):
                s += J[a, k] * J[b, k]
            for k in range(b):
                s -= L[a, k] * L[b, k]
            L[a, b] = math.sqrt(s) if a == b else s / L[b, b]
    for a in range(6):  # L y = rhs
        s = rhs[a]
        for k in range(a):
            s -= L[a, k] * rhs[k]
        rhs[a] = s / L[a, a]
    for a in range(5, -1, -1):  # L^T w = y
        s = rhs[a]
        for k in range(a + 1, 6):
            s -= L[k, a] * rhs[k]
        rhs[a] = s / L[a, a]
        wrench[a] = -rhs[a]


@compiled(void(R1, R1, F1, F, F, B))
def joint_torque_step(
    actuator: np.ndarray, dq: np.ndarray, buffer: np.ndarray, sensed_loss: float, period: float,
    noisy: bool,
) -> None:  # pragma: no cover - compiled
    """``tau_J`` of :class:`JointTorqueSensor` into ``buffer`` (JOINT_SENSOR): the actuator
    torque minus ``sensed_loss`` times the cycle's mean joint loss ``A (dq - dq_prev) / T +
    D (dq + dq_prev) / 2 - f_dry``, plus the noise sample (``noisy``); then ``dq_prev = dq``."""
    armature = buffer[_J_ARM:_J_ARM + N]
    damping = buffer[_J_DAMP:_J_DAMP + N]
    dry = buffer[_J_DRY:_J_DRY + N]
    dq_prev = buffer[_J_DQ:_J_DQ + N]
    noise = buffer[_J_NOISE:_J_NOISE + N]
    tau_J = buffer[_J_TAU:_J_TAU + N]
    for i in range(N):
        loss = (armature[i] * (dq[i] - dq_prev[i]) / period
                + damping[i] * 0.5 * (dq[i] + dq_prev[i]) - dry[i])
        tau_J[i] = actuator[i] - sensed_loss * loss
        if noisy:
            tau_J[i] += noise[i]
        dq_prev[i] = dq[i]


class MomentumObserver:
    """Franka's external joint torque estimate ``tau_ext_hat``, and the wrench it maps to.

    The generalized-momentum disturbance observer (De Luca and Mattone, ICRA 2003; Haddadin, De
    Luca and Albu-Schäffer, T-RO 2017) on the model ``robot``: with ``p = M(q) dq`` and the
    robot's dynamics ``M ddq + C dq + g = tau_J + tau_ext``, ``dp/dt = tau_J + C^T dq - g +
    tau_ext`` (as ``dM/dt = C + C^T``), so the residual

        r(t) = K_O (p(t) - p(0) - int_0^t (tau_J + C^T dq - g + r) ds)

    obeys ``dr/dt = K_O (tau_ext - r)``: a first-order low-pass filter of the external torque,
    of bandwidth ``K_O`` [1/s], without differentiating the velocity. Discretised at the period
    ``T`` (:func:`observer_step`: trapezoidal rule on ``C^T dq - g``, ``tau_J`` taken as the
    cycle's mean), with ``K = (1 - exp(-K_O T)) / T`` so that the discrete pole is exactly
    ``exp(-K_O T)``: ``r_k = exp(-K_O T) r_{k-1} + (1 - exp(-K_O T)) tau_ext``. The wrench is
    ``-pinv(J^T) r`` at the tool point, base frame (minus: the robot on the environment).

    Each cycle costs two Pinocchio passes on the model (``computeAllTerms`` through
    :class:`~qpwipe.robot.dynamics.DynamicsTerms`, and ``computeCoriolisMatrix``) and one
    compiled call; the state lives in preallocated buffers.

    Args:
        robot: The model the estimate uses (the controller's, not the simulator's).
        gain_per_s: ``K_O`` [1/s].
        period_s: ``T`` [s].

    Attributes:
        tau_ext: The estimate ``r`` [N m] (7,): the joint torque the environment applies to the
            robot (updated in place).
        wrench: ``-pinv(J^T) r`` [N, N m] (6,), base frame, moments about the tool point: the
            wrench the robot applies to the environment (updated in place).
        terms: The model's :class:`~qpwipe.robot.dynamics.DynamicsTerms` at the last update.
    """

    def __init__(self, robot: RobotModel, gain_per_s: float, period_s: float) -> None:
        self.robot = robot
        self.terms = DynamicsTerms(robot)
        self._model = robot.model
        self._coriolis_data = robot.model.createData()
        self._coriolis = self._coriolis_data.C  # a view: computeCoriolisMatrix writes it
        self._state = np.zeros(OBSERVER.size)
        views = OBSERVER.views(self._state)
        self.tau_ext: NDArray[np.float64] = views["tau_ext"]
        self.wrench: NDArray[np.float64] = views["wrench"]
        self.gain_per_s = gain_per_s
        self.period_s = period_s
        self._gain = -math.expm1(-gain_per_s * period_s) / period_s

    def reset(
        self, q: NDArray[np.float64], dq: NDArray[np.float64], tau_J: NDArray[np.float64]
    ) -> None:
        """Start at ``(q, dq)`` [rad, rad/s] with the quasi-static estimate ``g - C^T dq -
        tau_J`` (exact at rest), as an observer that has been running for a while."""
        self._step(q, dq, tau_J, True)

    def update(
        self, q: NDArray[np.float64], dq: NDArray[np.float64], tau_J: NDArray[np.float64]
    ) -> None:
        """Advance one period: the state ``(q, dq)`` [rad, rad/s] at its end and the mean
        measured joint torque ``tau_J`` [N m] over it."""
        self._step(q, dq, tau_J, False)

    def _step(
        self,
        q: NDArray[np.float64],
        dq: NDArray[np.float64],
        tau_J: NDArray[np.float64],
        prime: bool,
    ) -> None:
        self.terms.update(q, dq)
        pin.computeCoriolisMatrix(self._model, self._coriolis_data, q, dq)
        observer_step(
            self.terms.buffer, self._coriolis, dq, tau_J, self._state, self._gain,
            self.period_s, prime,
        )


class JointTorqueSensor:
    """The simulated arm's joint torque sensors: ``tau_J`` [N m], one sample per cycle.

    The sample is the torque transmitted through the sensor, averaged over the cycle (the mean
    an integrating converter gives, and what the observer's integral needs): the actuator's
    torque minus the part ``1 - link_side_loss_fraction`` of the joint's losses that acts
    before the sensor. MuJoCo's joint, ``(M + A) ddq = tau_act - D dq + f_dry + ...``, puts the
    armature ``A`` (rotor inertia), the damping ``D`` and the dry friction ``f_dry`` on the
    joint itself; on a Franka they are the motor's and the gearbox's, before the torque sensor
    between gearbox and link, so by default (fraction 0) the sensor sees none of them:

        tau_J = tau_act - (1 - s) (A (dq_k - dq_{k-1}) / T + D (dq_k + dq_{k-1}) / 2 - f_dry)

    ``f_dry`` is MuJoCo's friction-loss force of the cycle's last substep; the damping term
    uses the mean of the cycle's end velocities (the implicit integrator applies it at each
    substep's end velocity: they differ by ``D dq'' T / 4``, below 1e-4 N m while wiping).

    Args:
        data: The scene's ``MjData`` (read after each cycle).
        info: The scene's ids and joint parameters.
        config: ``link_side_loss_fraction``, ``joint_torque_noise_std_nm`` and ``seed``.
        period_s: The cycle [s].

    Attributes:
        tau_J: The last sample [N m] (7,), updated in place.
    """

    def __init__(
        self, data: mujoco.MjData, info: SceneInfo, config: ForceSensorConfig, period_s: float
    ) -> None:
        a0, v0 = info.actuator_ids[0], info.dof_adr[0]
        self._data = data
        self._actuator = data.actuator_force[a0:a0 + N]
        self._qvel = data.qvel[v0:v0 + N]
        self._v0 = v0
        self._buffer = np.zeros(JOINT_SENSOR.size)
        views = JOINT_SENSOR.views(self._buffer)
        views["armature"][:] = info.joint_armature
        views["damping"][:] = info.joint_damping
        self._dry = views["dry"]
        self._dq_prev = views["dq_prev"]
        self._noise = views["noise"]
        self.tau_J: NDArray[np.float64] = views["tau_J"]
        self._has_dry = bool(np.any(info.joint_frictionloss > 0.0))
        self._sensed_loss = 1.0 - config.link_side_loss_fraction
        self._period = period_s
        self._noise_std = config.joint_torque_noise_std_nm
        self._seed = config.seed
        self._rng = np.random.default_rng((config.seed, 1))

    def reset(self) -> None:
        """Re-seed the noise and take the current velocity as the last one (no armature torque
        in the next sample)."""
        self._rng = np.random.default_rng((self._seed, 1))
        self._dq_prev[:] = self._qvel

    def measure(self) -> None:
        """Take the sample of the cycle that just ended into :attr:`tau_J`."""
        if self._has_dry:
            self._read_dry_friction()
        noisy = self._noise_std > 0.0
        if noisy:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self._noise_std
        joint_torque_step(
            self._actuator, self._qvel, self._buffer, self._sensed_loss, self._period, noisy
        )

    def _read_dry_friction(self) -> None:
        # MuJoCo's friction-loss rows follow the equality rows; each acts on one dof (efc_id)
        # with a unit Jacobian, so its force is the joint's friction torque.
        data = self._data
        self._dry[:] = 0.0
        start = int(data.ne)
        ids = data.efc_id[start:start + int(data.nf)].tolist()
        forces = data.efc_force[start:start + int(data.nf)].tolist()
        for dof, force in zip(ids, forces, strict=True):
            joint = dof - self._v0
            if 0 <= joint < N:
                self._dry[joint] = force


class EstimatedWrench:
    """``f_ext`` estimated as Franka does: :class:`JointTorqueSensor` then
    :class:`MomentumObserver` on the controller's model (module docstring).

    Args:
        data, info: The simulated scene (for the joint torque sensors).
        robot: The model the observer uses (the controller's).
        config: The sensor's settings (observer gain, joint torque noise, loss fraction, seed).
        period_s: The cycle [s].

    Attributes:
        joint_sensor: The :class:`JointTorqueSensor`.
        observer: The :class:`MomentumObserver`.
    """

    def __init__(
        self,
        data: mujoco.MjData,
        info: SceneInfo,
        robot: RobotModel,
        config: ForceSensorConfig,
        period_s: float,
    ) -> None:
        self.joint_sensor = JointTorqueSensor(data, info, config, period_s)
        self.observer = MomentumObserver(robot, config.observer_gain_per_s, period_s)

    @property
    def tau_J(self) -> NDArray[np.float64]:
        """The last joint torque sample [N m] (the sensor's buffer)."""
        return self.joint_sensor.tau_J

    @property
    def wrench(self) -> NDArray[np.float64]:
        """The last estimate [N, N m], base frame, about the tool point, robot-on-environment
        sign (the observer's buffer)."""
        return self.observer.wrench

    def reset(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> None:
        """Restart at the simulator's state ``(q, dq)`` [rad, rad/s]: re-seed the noise, sample
        ``tau_J`` and prime the observer with its quasi-static estimate."""
        self.joint_sensor.reset()
        self.joint_sensor.measure()
        self.observer.reset(q, dq, self.joint_sensor.tau_J)

    def update(self, q: NDArray[np.float64], dq: NDArray[np.float64]) -> None:
        """The cycle that ended at ``(q, dq)`` [rad, rad/s]: sample ``tau_J``, run the
        observer."""
        self.joint_sensor.measure()
        self.observer.update(q, dq, self.joint_sensor.tau_J)


class ForceSensorModel:
    """Noise and filtering of the external wrench ``[f; m]`` [N, N m], one sample per cycle.

    Args:
        config: The noise levels, the cut-off frequency and the noise generator's seed.
        period_s: The sampling period [s] the filter is discretised at (one control cycle).

    Attributes:
        config: As given.
        exact: True when the configuration adds neither noise nor a filter: the measurement is
            the true wrench (callers may then copy it themselves).
    """

    def __init__(self, config: ForceSensorConfig, period_s: float) -> None:
        self.config = config
        self._noise = np.zeros(6)
        self._delta = np.zeros(6)
        self._noise_std = np.array(
            [config.force_noise_std_n] * 3 + [config.torque_noise_std_nm] * 3
        )
        self._noisy = bool(np.any(self._noise_std > 0.0))
        cutoff = config.cutoff_hz
        self._alpha = (
            None if cutoff is None else 1.0 - math.exp(-2.0 * math.pi * cutoff * period_s)
        )
        self.exact = not self._noisy and self._alpha is None
        self._filter_primed = False
        self._rng = np.random.default_rng(config.seed)

    def reset(self) -> None:
        """Re-seed the noise generator and restart the filter from the next sample."""
        self._rng = np.random.default_rng(self.config.seed)
        self._filter_primed = False

    def measure_into(self, wrench: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """Write the measurement of the true ``wrench`` (6,) into ``out`` (6,).

        ``out`` must hold the previous measurement: the low-pass filter,
        ``y += (1 - exp(-2 pi f_c T)) (x - y)``, updates it in place (its first sample after a
        :meth:`reset` is taken as is).
        """
        if self.exact:
            out[:] = wrench
            return
        measured = wrench
        if self._noisy:
            self._rng.standard_normal(out=self._noise)
            self._noise *= self._noise_std
            self._noise += wrench
            measured = self._noise
        if self._alpha is None or not self._filter_primed:
            out[:] = measured
            self._filter_primed = self._alpha is not None
        else:
            np.subtract(measured, out, out=self._delta)
            self._delta *= self._alpha
            out += self._delta
