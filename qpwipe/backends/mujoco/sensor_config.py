"""The settings of the simulated force sensor: :class:`ForceSensorConfig` (ideal or estimated
``f_ext``, its noise and filter), with the defaults it uses and why.

Like :mod:`qpwipe.backends.mujoco.config`, this module does not import MuJoCo; the sensor
itself is :mod:`qpwipe.backends.mujoco.sensor`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, get_args

from qpwipe._validation import finite_float, nonnegative_float, positive_float
from qpwipe.errors import QpwipeValueError

SensorMode = Literal["ideal", "estimated"]
_SENSOR_MODES = frozenset(get_args(SensorMode))

DEFAULT_OBSERVER_GAIN_PER_S = 200.0
"""Bandwidth ``K_O`` [1/s] of the estimated mode's momentum observer (time constant 5 ms,
-3 dB at 32 Hz).

The observer's estimate follows the true external torque as a first-order low-pass filter of this
bandwidth (:class:`~qpwipe.backends.mujoco.sensor.MomentumObserver`). Franka does not publish
the bandwidth of its ``tau_ext_hat_filtered``; momentum observers on torque-sensing arms are
commonly run at tens to a few hundred 1/s. 200 1/s keeps the lag (5 ms) well below the period of
the pad's contact mode on the board (about 11 Hz: 3e4 N/m against ~6 kg) while filtering the
1 kHz content of the joint-torque noise to a third of its standard deviation.
"""


@dataclass(frozen=True, slots=True)
class ForceSensorConfig:
    """Where ``f_ext`` comes from and how it departs from the true contact wrench.

    Two modes (:attr:`mode`):

    * ``"ideal"`` (default): an ideal force-torque sensor between pad and board, the exact
      pad-board contact wrench (normal force and friction) at the tool point;
    * ``"estimated"``: Franka's way, ``O_F_ext_hat_K`` estimated from the joint torques and the
      *controller's* model (:class:`~qpwipe.backends.mujoco.sensor.EstimatedWrench`): a
      momentum observer of bandwidth :attr:`observer_gain_per_s` gives the external joint torque
      ``tau_ext_hat``, mapped to the tool through ``pinv(J^T)``. It sees every external force on
      the arm (a push on a link as well as the board), lags the true wrench by ``1 /
      observer_gain_per_s``, and carries a configuration-dependent bias wherever the model the
      backend is given differs from the simulated robot
      (:class:`Perturbation`, a wrong pad mass).

    In both modes the noise and the low-pass filter below are then applied to the wrench.

    Attributes:
        mode: ``"ideal"`` or ``"estimated"``.
        force_noise_std_n: Standard deviation [N] of white gaussian noise added to each force
            component every cycle (0 = none).
        torque_noise_std_nm: Standard deviation [N m] of the noise on each moment component.
        cutoff_hz: Cut-off frequency [Hz] of a first-order low-pass filter applied after the
            noise (``None`` = no filter). Discretised exactly at 1 kHz:
            ``y += (1 - exp(-2 pi f_c T)) (x - y)``.
        seed: Seed of the noise generators (re-seeded on every ``reset``).
        observer_gain_per_s: Estimated mode: the observer's gain ``K_O`` [1/s], the bandwidth of
            its first-order response (see :data:`DEFAULT_OBSERVER_GAIN_PER_S`).
        joint_torque_noise_std_nm: Estimated mode: standard deviation [N m] of white gaussian
            noise on each joint torque sample ``tau_J`` the observer integrates; through the
            observer and ``pinv(J^T)`` it becomes a filtered, configuration-dependent wrench noise.
        link_side_loss_fraction: Estimated mode: the share, in [0, 1], of the simulated joints'
            losses (viscous damping, dry friction and the armature's inertial torque) that acts
            between the torque sensor and the link, where the sensor cannot see it, so that it
            shows in the estimate as friction the model misses. 0 (default): Franka's layout,
            the sensor sits between the gearbox and the link and the motor-side losses are
            before it; 1: the sensor reads the actuator's torque (a robot estimating from its
            motor currents).
    """

    mode: SensorMode = "ideal"
    force_noise_std_n: float = 0.0
    torque_noise_std_nm: float = 0.0
    cutoff_hz: float | None = None
    seed: int = 0
    observer_gain_per_s: float = DEFAULT_OBSERVER_GAIN_PER_S
    joint_torque_noise_std_nm: float = 0.0
    link_side_loss_fraction: float = 0.0

    def __post_init__(self) -> None:
        if self.mode not in _SENSOR_MODES:
            raise QpwipeValueError(
                f"ForceSensorConfig.mode must be one of {sorted(_SENSOR_MODES)}, "
                f"got {self.mode!r}"
            )
        nonnegative_float("ForceSensorConfig.force_noise_std_n", self.force_noise_std_n)
        nonnegative_float("ForceSensorConfig.torque_noise_std_nm", self.torque_noise_std_nm)
        if self.cutoff_hz is not None:
            positive_float("ForceSensorConfig.cutoff_hz", self.cutoff_hz)
        if not isinstance(self.seed, int) or isinstance(self.seed, bool):
            raise QpwipeValueError(f"ForceSensorConfig.seed must be an int, got {self.seed!r}")
        positive_float("ForceSensorConfig.observer_gain_per_s", self.observer_gain_per_s)
        nonnegative_float(
            "ForceSensorConfig.joint_torque_noise_std_nm", self.joint_torque_noise_std_nm
        )
        fraction = finite_float(
            "ForceSensorConfig.link_side_loss_fraction", self.link_side_loss_fraction
        )
        if not 0.0 <= fraction <= 1.0:
            raise QpwipeValueError(
                f"ForceSensorConfig.link_side_loss_fraction must be in [0, 1], got {fraction}"
            )


__all__ = ["DEFAULT_OBSERVER_GAIN_PER_S", "ForceSensorConfig", "SensorMode"]
