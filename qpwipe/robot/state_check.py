"""The checks a controller makes of every state before acting on it: shapes, NaN/inf, the joint
limits (:class:`StateChecker`, on a compiled check cheap enough for every cycle), and the
compiled limit-breach test a behaviour runs each cycle (:func:`limit_breach`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from qpwipe._compiled import R1, F, I, compiled
from qpwipe._validation import nonnegative_float
from qpwipe.errors import InvalidStateError
from qpwipe.robot.limits import JointLimits
from qpwipe.robot.state import N_JOINTS, RobotState

# Codes of ``check_state``.
STATE_OK = 0
STATE_NOT_FINITE = 1
STATE_BEYOND_LIMIT = 2
STATE_BAD_SHAPE = 3


@compiled(I(R1, R1, R1, R1, R1, F))
def check_state(
    q: np.ndarray, dq: np.ndarray, f_ext: np.ndarray, q_lo: np.ndarray, q_hi: np.ndarray,
    t: float,
) -> int:  # pragma: no cover - compiled
    """``STATE_OK``, ``STATE_BAD_SHAPE`` (q, dq not of the limits' size, f_ext not 6),
    ``STATE_NOT_FINITE`` (a NaN/inf in q, dq, f_ext or the time ``t`` [s]) or
    ``STATE_BEYOND_LIMIT`` (q outside ``[q_lo, q_hi]`` [rad]). The caller names the
    culprit."""
    n = q_lo.shape[0]
    if q.shape[0] != n or dq.shape[0] != n or f_ext.shape[0] != 6 or q_hi.shape[0] != n:
        return STATE_BAD_SHAPE
    if not math.isfinite(t):
        return STATE_NOT_FINITE
    for i in range(n):
        if not (math.isfinite(q[i]) and math.isfinite(dq[i])):
            return STATE_NOT_FINITE
    for i in range(6):
        if not math.isfinite(f_ext[i]):
            return STATE_NOT_FINITE
    for i in range(n):
        if q[i] < q_lo[i] or q[i] > q_hi[i]:
            return STATE_BEYOND_LIMIT
    return STATE_OK



LIMITS_OK = 0
LIMIT_POSITION = 1
LIMIT_VELOCITY = 2
LIMITS_BAD_SHAPE = 3


@compiled(I(R1, R1, R1, R1, R1))
def limit_breach(
    q: np.ndarray, dq: np.ndarray, q_min: np.ndarray, q_max: np.ndarray, dq_max: np.ndarray
) -> int:  # pragma: no cover - compiled
    """``LIMIT_POSITION`` if a joint is outside ``[q_min, q_max]`` [rad], ``LIMIT_VELOCITY``
    if ``|dq| > dq_max`` [rad/s], ``LIMITS_BAD_SHAPE`` if q or dq is not of the limits' size
    (the caller's state check names it), else ``LIMITS_OK``."""
    if q.shape[0] != q_max.shape[0] or dq.shape[0] != q_max.shape[0]:
        return LIMITS_BAD_SHAPE
    for i in range(q.shape[0]):
        if q[i] > q_max[i] or q[i] < q_min[i]:
            return LIMIT_POSITION
    for i in range(q.shape[0]):
        if abs(dq[i]) > dq_max[i]:
            return LIMIT_VELOCITY
    return LIMITS_OK


class StateChecker:
    """Rejects states a controller must not act on: wrong shapes, NaN/inf, or a joint beyond
    its position limit by more than ``tolerance_rad`` [rad]. Cheap enough for every cycle."""

    def __init__(self, limits: JointLimits, tolerance_rad: float) -> None:
        self._limits = limits
        self.tolerance_rad = nonnegative_float("tolerance_rad", tolerance_rad)
        self._q_lo = limits.q_min - tolerance_rad
        self._q_hi = limits.q_max + tolerance_rad
        self._q_lo.setflags(write=False)
        self._q_hi.setflags(write=False)

    @property
    def q_low(self) -> NDArray[np.float64]:
        """The lowest joint positions accepted, ``q_min - tolerance_rad`` [rad] (read-only)."""
        return self._q_lo

    @property
    def q_high(self) -> NDArray[np.float64]:
        """The highest joint positions accepted, ``q_max + tolerance_rad`` [rad] (read-only)."""
        return self._q_hi

    def check(self, state: RobotState) -> None:
        """Raise :class:`InvalidStateError` naming the field if ``state`` is unusable."""
        try:
            # one compiled call; it takes only contiguous float64 arrays and a number for t
            # (a TypeError otherwise, named below)
            code = check_state(
                state.q, state.dq, state.f_ext, self._q_lo, self._q_hi, state.t
            )
        except TypeError:
            code = STATE_BAD_SHAPE
        if code != STATE_OK:
            self._reject(state)

    def _reject(self, state: RobotState) -> None:
        """Name what is wrong with a state the compiled check refused: the arrays' type,
        shape and layout, then the time, then NaN/inf, then the joint limits."""
        q, dq, f = state.q, state.dq, state.f_ext
        for name, value, size in (("q", q, N_JOINTS), ("dq", dq, N_JOINTS), ("f_ext", f, 6)):
            _check_array(name, value, size)
        if not _finite_number(state.t):
            raise InvalidStateError("t", f"must be a finite number, got {state.t!r}")
        for name, value in (("q", q), ("dq", dq), ("f_ext", f)):
            if not np.all(np.isfinite(value)):
                raise InvalidStateError(name, f"must be finite, got {value.tolist()}")
        if np.any(q < self._q_lo) or np.any(q > self._q_hi):
            bad = int(np.argmax(np.maximum(self._q_lo - q, q - self._q_hi)))
            raise InvalidStateError(
                "q",
                f"joint {bad + 1} at {q[bad]:.4f} rad is beyond its limits "
                f"[{self._limits.q_min[bad]:.4f}, {self._limits.q_max[bad]:.4f}] rad by more "
                f"than {self.tolerance_rad} rad",
            )
        raise InvalidStateError(  # pragma: no cover - e.g. unaligned memory
            "q, dq, f_ext", "must be aligned, native-endian float64 arrays"
        )


def _finite_number(t: object) -> bool:
    try:
        return math.isfinite(t)  # type: ignore[arg-type]
    except TypeError:
        return False


def _check_array(name: str, value: object, size: int) -> None:
    """Raise naming ``name`` unless ``value`` is a plain, contiguous float64 numpy array of
    shape ``(size,)`` (what the compiled check takes)."""
    if not isinstance(value, np.ndarray) or value.shape != (size,):
        raise InvalidStateError(name, f"must be an array of shape ({size},), got {_shape(value)}")
    if value.dtype != np.float64:
        raise InvalidStateError(
            name, f"must be a float64 array, got dtype {value.dtype} "
            "(RobotState.from_values converts)",
        )
    if not value.flags.c_contiguous:
        raise InvalidStateError(name, "must be a contiguous array (a copy of a slice)")
    if type(value) is not np.ndarray:
        raise InvalidStateError(name, f"must be a numpy.ndarray, got {type(value).__name__}")


def _shape(value: object) -> object:
    return getattr(value, "shape", type(value).__name__)
