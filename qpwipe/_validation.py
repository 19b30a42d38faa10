"""Small argument checks shared by the constructors (they raise :class:`QpwipeValueError`)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.errors import QpwipeValueError


def finite_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise if it is not a finite real number."""
    try:
        result = float(value)
    except (TypeError, ValueError):
        raise QpwipeValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(result):
        raise QpwipeValueError(f"{name} must be finite, got {value!r}")
    return result


def positive_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise if it is not finite and > 0."""
    result = finite_float(name, value)
    if result <= 0.0:
        raise QpwipeValueError(f"{name} must be > 0, got {value!r}")
    return result


def nonnegative_float(name: str, value: Any) -> float:
    """Return ``value`` as a float, or raise if it is not finite and >= 0."""
    result = finite_float(name, value)
    if result < 0.0:
        raise QpwipeValueError(f"{name} must be >= 0, got {value!r}")
    return result


def finite_vector(name: str, value: Any, size: int) -> NDArray[np.float64]:
    """Return ``value`` as a new float64 array of shape ``(size,)``, or raise naming the rule."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise QpwipeValueError(
            f"{name} must be a vector of {size} real numbers, got {value!r}"
        ) from None
    if array.shape != (size,):
        raise QpwipeValueError(f"{name} must have shape ({size},), got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise QpwipeValueError(f"{name} must be finite, got {array.tolist()}")
    return array


def finite_matrix(name: str, value: Any, shape: tuple[int, int]) -> NDArray[np.float64]:
    """Return ``value`` as a new float64 array of the given shape, or raise naming the rule."""
    try:
        array = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise QpwipeValueError(f"{name} must be a {shape} matrix, got {value!r}") from None
    if array.shape != shape:
        raise QpwipeValueError(f"{name} must have shape {shape}, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise QpwipeValueError(f"{name} must be finite")
    return array
