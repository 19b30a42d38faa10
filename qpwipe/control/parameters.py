"""Where a part of the controller keeps its parameters and state: one float64 buffer, laid out
next to the part's compiled law.

Every task, limit and feedforward of the controller is a :class:`Parameters` subclass. Its
module declares the part's buffer as a :class:`~qpwipe._compiled.Layout` (``layout``): gains,
weights, references, integrators, the arrays its law writes. The compiled law reads and writes
that buffer by offset (:func:`offsets` turns the layout into named integer constants numba
compiles in); the class exposes the same slots as attributes through the descriptors below,
so a gain set from Python between two cycles is what the next cycle's law reads, with no copy.

A part made on its own allocates its buffer; the controller makes its built-in parts on views
of one buffer of its own (:data:`qpwipe.control.assembly.PARTS`), so that the compiled
assembly takes them all in one argument.
"""

from __future__ import annotations

import math
from collections import namedtuple
from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

from qpwipe._compiled import Layout
from qpwipe.errors import QpwipeValueError

_NUMBER = (int, float, np.integer, np.floating)


def offsets(layout: Layout) -> Any:
    """The offsets of ``layout``'s fields as a named tuple of ints (``offsets(L).kp_pos``):
    a global that numba compiles into the law as constants."""
    fields = namedtuple("Offsets", list(layout.offsets))  # type: ignore[misc]
    return fields(*layout.offsets.values())


class Field:
    """A slot of a :class:`Parameters` buffer, named like the attribute that holds it."""

    shape: tuple[int, ...] = ()

    def __init__(self, doc: str = "") -> None:
        self.__doc__ = doc
        self.name = ""
        self.offset = -1
        self.size = 0

    def __set_name__(self, owner: type[Any], name: str) -> None:
        layout: Layout | None = getattr(owner, "layout", None)
        if layout is None or name not in layout.shapes:
            raise TypeError(f"{owner.__name__}.{name} is not a field of {owner.__name__}.layout")
        if self.shape and tuple(layout.shapes[name]) != self.shape:
            raise TypeError(
                f"{owner.__name__}.{name} has shape {self.shape}, the layout says "
                f"{layout.shapes[name]}"
            )
        self.name = name
        self.shape = tuple(layout.shapes[name])
        self.offset = layout.offsets[name]
        self.size = math.prod(self.shape)


class Scalar(Field):
    """A float parameter in one slot. Assigning checks the value: a finite real number, and
    ``>= minimum`` when one is given."""

    def __init__(self, doc: str = "", minimum: float | None = None) -> None:
        super().__init__(doc)
        self.minimum = minimum

    @overload
    def __get__(self, obj: None, owner: type[Any] | None = None) -> Scalar: ...

    @overload
    def __get__(self, obj: Parameters, owner: type[Any] | None = None) -> float: ...

    def __get__(self, obj: Parameters | None, owner: type[Any] | None = None) -> Any:
        if obj is None:
            return self
        return float(obj.buffer[self.offset])

    def __set__(self, obj: Parameters, value: float) -> None:
        if not isinstance(value, _NUMBER) or isinstance(value, bool) or not math.isfinite(value):
            raise QpwipeValueError(f"{self.name} must be a finite number, got {value!r}")
        if self.minimum is not None and value < self.minimum:
            raise QpwipeValueError(f"{self.name} must be >= {self.minimum}, got {value!r}")
        obj.buffer[self.offset] = value


class Flag(Field):
    """A bool in one slot (1.0 or 0.0, as the compiled law reads it)."""

    @overload
    def __get__(self, obj: None, owner: type[Any] | None = None) -> Flag: ...

    @overload
    def __get__(self, obj: Parameters, owner: type[Any] | None = None) -> bool: ...

    def __get__(self, obj: Parameters | None, owner: type[Any] | None = None) -> Any:
        if obj is None:
            return self
        return bool(obj.buffer[self.offset] != 0.0)

    def __set__(self, obj: Parameters, value: bool) -> None:
        obj.buffer[self.offset] = 1.0 if value else 0.0


class Array(Field):
    """A float64 array in consecutive slots: reading gives the view of the buffer (write it in
    place), assigning copies into it (same shape)."""

    @overload
    def __get__(self, obj: None, owner: type[Any] | None = None) -> Array: ...

    @overload
    def __get__(self, obj: Parameters, owner: type[Any] | None = None) -> NDArray[np.float64]: ...

    def __get__(self, obj: Parameters | None, owner: type[Any] | None = None) -> Any:
        if obj is None:
            return self
        return obj._views[self.name]

    def __set__(self, obj: Parameters, value: ArrayLike) -> None:
        try:
            array = np.asarray(value, dtype=np.float64)
        except (TypeError, ValueError):
            raise QpwipeValueError(f"{self.name} must be an array of numbers") from None
        if array.shape != self.shape:
            raise QpwipeValueError(
                f"{self.name} must have shape {self.shape}, got {array.shape} (it is written "
                "in place: the compiled law reads its storage)"
            )
        if not np.all(np.isfinite(array)):
            raise QpwipeValueError(f"{self.name} must be finite")
        obj._views[self.name][...] = array


class Parameters:
    """Base of the parts whose storage is one float64 buffer laid out by ``layout``.

    A subclass's layout must start with its base class's fields, at the same offsets, so that
    a field declared in a base class means the same slot in every subclass.

    Args:
        buffer: The storage to use (float64, C-contiguous, at least ``layout.size + extra``
            elements, e.g. a view of the controller's buffer); a new zero buffer when None.
            Its content is overwritten by the subclass's ``__init__``.
        extra: Slots after the layout's fields that the subclass lays out itself (a task's
            rows).
    """

    layout: ClassVar[Layout] = Layout()
    buffer: NDArray[np.float64]
    _views: dict[str, NDArray[np.float64]]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        base = next(b for b in cls.__mro__[1:] if issubclass(b, Parameters))
        inherited = list(base.layout.shapes.items())
        own = list(cls.layout.shapes.items())
        if [(n, tuple(s)) for n, s in own[:len(inherited)]] != [
            (n, tuple(s)) for n, s in inherited
        ]:
            raise TypeError(
                f"{cls.__name__}.layout must start with {base.__name__}'s fields "
                f"{[n for n, _ in inherited]}"
            )

    def __init__(self, buffer: NDArray[np.float64] | None = None, extra: int = 0) -> None:
        size = type(self).layout.size + extra
        if buffer is None:
            buffer = np.zeros(size)
        elif (buffer.dtype != np.float64 or buffer.ndim != 1 or buffer.shape[0] != size
              or not buffer.flags.c_contiguous):
            raise ValueError(
                f"{type(self).__name__} needs a C-contiguous float64 buffer of {size} "
                f"elements, got {buffer.dtype} of shape {buffer.shape}"
            )
        self.buffer = buffer
        layout = type(self).layout
        self._views = layout.views(buffer[:layout.size])

    def field_slots(self, field: Field, root: NDArray[np.float64]) -> range:
        """The indices of ``field`` (a descriptor of this class) in ``root``, the buffer this
        part's buffer is a view of (a prepared write of several parts at once, see
        :class:`qpwipe.control.contact.ContactSwitch`)."""
        start = self.buffer.ctypes.data - root.ctypes.data
        if not np.shares_memory(self.buffer, root) or start % 8:
            raise ValueError(f"{type(self).__name__}'s buffer is not a view of that buffer")
        first = start // 8 + field.offset
        return range(first, first + field.size)
