"""Scalar attributes kept in a float64 array, so that the compiled path reads them in place.

A class lists the names of its packed scalars in ``scalar_names`` and declares each as a
:class:`PackedFloat` or :class:`PackedBool`; an instance keeps their values in ``_scalars``
(one float64 per name, in that order). :meth:`Packed.pack_scalars` moves that storage into a
view of a larger buffer (the controller's parameter buffer, see
:data:`qpwipe._kernels.PARAMS`); the attributes read and write the view from then on, and the
compiled assembly reads the same memory without a Python call per scalar.
"""

from __future__ import annotations

from typing import Any, ClassVar, overload

import numpy as np
from numpy.typing import NDArray

from qpwipe.errors import QpwipeValueError

_NUMBER = (int, float, np.integer, np.floating)


class Packed:
    """Base of classes with packed scalars (see the module docstring).

    A subclass's ``scalar_names`` must start with its base class's, so that a scalar declared
    in a base class keeps its index in every subclass.
    """

    scalar_names: ClassVar[tuple[str, ...]] = ()
    _scalars: NDArray[np.float64]

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        for base in cls.__mro__[1:]:
            names = getattr(base, "scalar_names", ())
            if cls.scalar_names[:len(names)] != names:
                raise TypeError(
                    f"{cls.__name__}.scalar_names {cls.scalar_names} must start with "
                    f"{base.__name__}.scalar_names {names}"
                )

    def _init_scalars(self) -> None:
        """Give the instance its own scalar storage (zeros); call before setting a scalar."""
        self._scalars = np.zeros(len(type(self).scalar_names))

    def pack_scalars(self, view: NDArray[np.float64]) -> None:
        """Move the scalars into ``view`` (float64, one element per name, C-contiguous), which
        is their storage from then on."""
        if view.dtype != np.float64 or view.shape != self._scalars.shape:
            raise ValueError(
                f"{type(self).__name__} packs {self._scalars.shape[0]} float64 scalars, got a "
                f"{view.dtype} view of shape {view.shape}"
            )
        view[:] = self._scalars
        self._scalars = view


class PackedFloat:
    """A float attribute stored at its name's index in the instance's ``_scalars``."""

    def __init__(self) -> None:
        self.name = ""
        self.index = -1

    def __set_name__(self, owner: type[Any], name: str) -> None:
        names: tuple[str, ...] = getattr(owner, "scalar_names", ())
        if name not in names:
            raise TypeError(f"{owner.__name__}.{name} is packed but not in its scalar_names")
        self.name = name
        self.index = names.index(name)

    @overload
    def __get__(self, obj: None, owner: type[Any] | None = None) -> PackedFloat: ...

    @overload
    def __get__(self, obj: object, owner: type[Any] | None = None) -> float: ...

    def __get__(self, obj: object | None, owner: type[Any] | None = None) -> Any:
        if obj is None:
            return self
        return float(obj._scalars[self.index])  # type: ignore[attr-defined]

    def __set__(self, obj: object, value: float) -> None:
        if not isinstance(value, _NUMBER) or isinstance(value, bool):
            raise QpwipeValueError(f"{self.name} must be a number, got {value!r}")
        obj._scalars[self.index] = value  # type: ignore[attr-defined]


class PackedBool(PackedFloat):
    """A bool attribute stored as 1.0 / 0.0 at its name's index in ``_scalars``."""

    @overload
    def __get__(self, obj: None, owner: type[Any] | None = None) -> PackedBool: ...

    @overload
    def __get__(self, obj: object, owner: type[Any] | None = None) -> bool: ...

    def __get__(self, obj: object | None, owner: type[Any] | None = None) -> Any:
        if obj is None:
            return self
        return bool(obj._scalars[self.index] != 0.0)  # type: ignore[attr-defined]

    def __set__(self, obj: object, value: bool) -> None:  # type: ignore[override]
        obj._scalars[self.index] = 1.0 if value else 0.0  # type: ignore[attr-defined]
