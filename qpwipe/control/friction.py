"""The friction feedforward: the sliding friction the pad meets, measured, filtered and fed
forward through ``J_lin^T`` while in contact.

The law (:func:`friction_feedforward`), base frame:

* the measured force ``f_ext[:3]`` through a first-order low-pass filter at
  ``wrench_filter_hz``: ``w += alpha (f_ext - w)``, ``alpha = 1 - exp(-2 pi f_c dt)`` (the
  first sample is taken as it is);
* ``u``, the unit in-plane direction of the reference velocity ``v_ref - (n^T v_ref) n``; below
  ``sliding_speed_m_s`` nothing is fed forward;
* the coefficient ``mu_hat = min((u^T w) / (-n^T w), friction_max_coefficient)``, the filtered
  friction over the filtered pressing force, and the scale ``f_meas = -n^T f_ext``, the *latest*
  pressing force: ``f_fric = friction_compensation * mu_hat * f_meas * u``, fed forward only
  when the filtered friction, the filtered and the latest pressing force are all positive.

Friction follows the normal force at every instant; a feedforward scaled by the filtered force
lags it, and that lag closes a loop through the arm's inertial coupling of tangential force into
normal force which goes unstable at period 2 (the control rate's Nyquist frequency) above a
friction of about 0.63 (docs/formulation.md, "Stability in contact at high friction"). Scaled by
the latest force, the feedforward cancels the friction's response to the normal force's
fluctuations; only the slow coefficient estimate is filtered.

Only the component along the reference's sliding direction is fed forward, only while the
reference slides. Compensating the whole measured tangential wrench would be positive feedback
wherever the board holds the pad (static friction, moments from the pressure distribution): the
compensation would grow the reaction it measures. The measured normal force is never fed
forward (docs/formulation.md, "Dynamics and the torque").
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import F1, R1, B, Layout, void
from qpwipe._validation import nonnegative_float, positive_float
from qpwipe.control._jit import compiled
from qpwipe.control.config import DEFAULTS
from qpwipe.control.parameters import Array, Flag, Parameters, Scalar, offsets
from qpwipe.errors import QpwipeValueError

FRICTION = Layout(
    ("friction_compensation", ()), ("friction_max_coefficient", ()),
    ("sliding_speed_m_s", ()), ("filter_alpha", ()), ("filtered", ()), ("wrench", (6,)),
    ("force", (3,)),
)
"""The feedforward's buffer: gains, the filter's coefficient, its state (the filtered wrench,
and whether it has a first sample), and the force the law writes [N]."""
_F = offsets(FRICTION)
_SIZE = FRICTION.size


@compiled(void(F1, R1, R1, R1, B))
def friction_feedforward(
    buffer: np.ndarray, f_ext: np.ndarray, normal: np.ndarray, velocity: np.ndarray,
    active: bool,
) -> None:  # pragma: no cover - compiled
    """Filter the measured wrench ``f_ext`` [N, N m] one period and write the friction force
    to feed forward [N] into ``buffer`` (zero unless ``active``, the force task regulating);
    ``normal`` is the board normal (unit, out of the board), ``velocity`` the reference's
    linear velocity [m/s], both base frame (module docstring)."""
    if (buffer.shape[0] != _SIZE or f_ext.shape[0] != 6 or normal.shape[0] != 3
            or velocity.shape[0] != 3):
        raise ValueError("friction_feedforward needs a FRICTION buffer, f_ext (6,), normal and "
                         "velocity (3,)")
    wrench = buffer[_F.wrench:_F.wrench + 6]
    force = buffer[_F.force:_F.force + 3]
    alpha = buffer[_F.filter_alpha]
    if buffer[_F.filtered] == 0.0 or alpha >= 1.0:
        for i in range(6):
            wrench[i] = f_ext[i]
    else:
        for i in range(6):
            wrench[i] += alpha * (f_ext[i] - wrench[i])
    buffer[_F.filtered] = 1.0
    force[0] = 0.0
    force[1] = 0.0
    force[2] = 0.0
    gain = buffer[_F.friction_compensation]
    if not active or gain <= 0.0:
        return
    n0, n1, n2 = normal[0], normal[1], normal[2]
    v0, v1, v2 = velocity[0], velocity[1], velocity[2]
    v_n = n0 * v0 + n1 * v1 + n2 * v2
    u0, u1, u2 = v0 - v_n * n0, v1 - v_n * n1, v2 - v_n * n2
    speed = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
    if speed < buffer[_F.sliding_speed_m_s]:
        return
    u0, u1, u2 = u0 / speed, u1 / speed, u2 / speed
    w0, w1, w2 = wrench[0], wrench[1], wrench[2]
    along = u0 * w0 + u1 * w1 + u2 * w2
    pressing = -(n0 * w0 + n1 * w1 + n2 * w2)
    pressing_now = -(n0 * f_ext[0] + n1 * f_ext[1] + n2 * f_ext[2])
    if along > 0.0 and pressing > 0.0 and pressing_now > 0.0:
        coefficient = min(along / pressing, buffer[_F.friction_max_coefficient])
        magnitude = gain * coefficient * pressing_now
        force[0] = magnitude * u0
        force[1] = magnitude * u1
        force[2] = magnitude * u2


class FrictionFeedforward(Parameters):
    """The measured sliding friction to feed forward while in contact (module docstring).

    Args:
        dt: Control period [s].
        friction_compensation: Fraction of the measured friction fed forward, in [0, 1].
        friction_max_coefficient: Cap on the friction coefficient fed forward [-].
        sliding_speed_m_s: In-plane reference speed below which nothing is fed forward [m/s].
        wrench_filter_hz: Cut-off of the wrench filter [Hz] (0 = no filter).
        buffer: Storage (:data:`FRICTION`), or None for a new one.

    Defaults: :data:`qpwipe.control.config.DEFAULTS`.
    """

    layout = FRICTION
    friction_compensation = Scalar("Fraction of the measured friction fed forward [-].",
                                   minimum=0.0)
    friction_max_coefficient = Scalar("Cap on the friction coefficient fed forward [-].",
                                      minimum=0.0)
    sliding_speed_m_s = Scalar("Sliding threshold of the reference speed [m/s].", minimum=0.0)
    filter_alpha = Scalar("The wrench filter's coefficient per period [-] (1 = no filter).")
    filtered = Flag("True once the filter has its first sample.")
    wrench = Array("The filtered wrench [N, N m] (6,), base frame.")
    force = Array("The friction force to feed forward at the last cycle [N] (3,), base frame.")

    def __init__(
        self,
        dt: float = DEFAULTS.dt,
        friction_compensation: float = DEFAULTS.friction_compensation,
        friction_max_coefficient: float = DEFAULTS.friction_max_coefficient,
        sliding_speed_m_s: float = DEFAULTS.sliding_speed_m_s,
        wrench_filter_hz: float = DEFAULTS.wrench_filter_hz,
        buffer: NDArray[np.float64] | None = None,
    ) -> None:
        super().__init__(buffer)
        positive_float("dt", dt)
        if not 0.0 <= friction_compensation <= 1.0:
            raise QpwipeValueError(
                f"friction_compensation must be in [0, 1], got {friction_compensation}"
            )
        self.friction_compensation = friction_compensation
        self.friction_max_coefficient = nonnegative_float("friction_max_coefficient",
                                                          friction_max_coefficient)
        self.sliding_speed_m_s = nonnegative_float("sliding_speed_m_s", sliding_speed_m_s)
        cutoff = nonnegative_float("wrench_filter_hz", wrench_filter_hz)
        self.filter_alpha = 1.0 if cutoff <= 0.0 else 1.0 - math.exp(-2.0 * math.pi * cutoff * dt)
        self.filtered = False

    def update(
        self, f_ext: NDArray[np.float64], normal: NDArray[np.float64],
        velocity: NDArray[np.float64], active: bool,
    ) -> NDArray[np.float64]:
        """One period of the law (the filter advances); returns :attr:`force` [N]."""
        friction_feedforward(self.buffer, f_ext, normal, velocity, bool(active))
        return self.force

    def reset(self) -> None:
        """Forget the filter's state (the next sample is taken as it is)."""
        self.filtered = False
