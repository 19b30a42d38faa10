"""Ink on the whiteboard: the inked area (:class:`InkArea`) and the grid of cells the pad wipes
(:class:`InkGrid`), all in the board frame (origin at the centre of the writing face, x and y
along the board's edges, z along its outward normal; see :mod:`qpwipe.backends.mujoco.scene`).

Plain numpy and Python: reading a scenario's ink settings does not load MuJoCo.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from qpwipe._validation import finite_float, finite_vector, positive_float
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.board_grid import InkMask
from qpwipe.robot.model import PadGeometry

DEFAULT_WIPE_RADIUS_M = 0.1
"""Default radius [m] of the circle the pad's centre follows (the seed's ``rho``)."""


@dataclass(frozen=True, slots=True)
class InkArea:
    """The inked part of the board surface, in the board frame [m].

    A cell counts when its centre lies inside the rectangle ``[x_min, x_max] x [y_min, y_max]`` and
    its distance to ``center`` is within ``[r_inner, r_outer]`` (``r_outer = inf`` for a plain
    rectangle). Build one with :meth:`rectangle`, :meth:`annulus` or :func:`wiping_annulus`.

    Attributes:
        x_min, x_max, y_min, y_max: Bounding rectangle, board frame [m].
        center: Centre of the annulus, board frame ``(x, y)`` [m].
        r_inner, r_outer: Annulus radii [m].
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    center: tuple[float, float] = (0.0, 0.0)
    r_inner: float = 0.0
    r_outer: float = math.inf

    def __post_init__(self) -> None:
        for name in ("x_min", "x_max", "y_min", "y_max", "r_inner"):
            finite_float(f"InkArea.{name}", getattr(self, name))
        if self.x_min >= self.x_max:
            raise QpwipeValueError(
                f"InkArea.x_min ({self.x_min}) must be below x_max ({self.x_max})"
            )
        if self.y_min >= self.y_max:
            raise QpwipeValueError(
                f"InkArea.y_min ({self.y_min}) must be below y_max ({self.y_max})"
            )
        center = finite_vector("InkArea.center", self.center, 2)
        object.__setattr__(self, "center", (float(center[0]), float(center[1])))
        if self.r_inner < 0.0:
            raise QpwipeValueError(f"InkArea.r_inner must be >= 0, got {self.r_inner}")
        if not (self.r_outer > self.r_inner):  # also rejects NaN; inf is allowed
            raise QpwipeValueError(
                f"InkArea.r_outer ({self.r_outer}) must exceed r_inner ({self.r_inner})"
            )

    @classmethod
    def rectangle(cls, x_min: float, x_max: float, y_min: float, y_max: float) -> InkArea:
        """A rectangle of the board surface, board frame [m]."""
        return cls(x_min=x_min, x_max=x_max, y_min=y_min, y_max=y_max)

    @classmethod
    def annulus(cls, center: tuple[float, float], r_inner: float, r_outer: float) -> InkArea:
        """The annulus ``r_inner <= |p - center| <= r_outer`` of the board surface [m]."""
        positive_float("InkArea.r_outer", r_outer)
        cx, cy = (float(v) for v in finite_vector("InkArea.center", center, 2))
        return cls(
            x_min=cx - r_outer,
            x_max=cx + r_outer,
            y_min=cy - r_outer,
            y_max=cy + r_outer,
            center=(cx, cy),
            r_inner=r_inner,
            r_outer=r_outer,
        )

    def contains(self, x: NDArray[np.float64], y: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Mask of the points ``(x, y)`` [m], board frame, that lie in the area."""
        inside = (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)
        if math.isfinite(self.r_outer) or self.r_inner > 0.0:
            r2 = (x - self.center[0]) ** 2 + (y - self.center[1]) ** 2
            inside &= (r2 >= self.r_inner**2) & (r2 <= self.r_outer**2)
        return np.asarray(inside, dtype=bool)


def wiping_annulus(
    center: tuple[float, float] = (0.0, 0.0),
    rho: float = DEFAULT_WIPE_RADIUS_M,
    pad_radius: float = PadGeometry().radius_m,
) -> InkArea:
    """The annulus a pad of radius ``pad_radius`` sweeps following a circle of radius ``rho``.

    Args:
        center: Centre of the circle on the board, board frame ``(x, y)`` [m].
        rho: Radius of the circle the pad's centre follows [m].
        pad_radius: Radius of the pad's contact face [m].
    """
    rho = positive_float("wiping_annulus.rho", rho)
    pad_radius = positive_float("wiping_annulus.pad_radius", pad_radius)
    return InkArea.annulus(center, max(0.0, rho - pad_radius), rho + pad_radius)


class InkGrid:
    """Ink on the board: square cells that the pad wipes when it presses on them.

    A cell is wiped when its centre is within ``pad_radius_m`` of the pad's contact point
    (projected on the board plane) while the pad presses with at least ``force_threshold_n``.
    Each row of the grid is kept as a Python integer bit set of the cells still inked, so an
    :meth:`update` touches only the rows under the pad, with one mask operation per row (a
    couple of microseconds; it runs every 1 ms cycle).

    Build one from an :class:`InkArea` (the constructor) or from an
    :class:`~qpwipe.motion.board_grid.InkMask` (:meth:`from_mask`: the cells of a drawing,
    an image or any shape of :mod:`qpwipe.motion.ink`).

    Args:
        area: The inked area, board frame.
        cell_m: Side of a cell [m].
        pad_radius_m: Radius of the pad's contact face [m].
        force_threshold_n: Pressing force [N] from which the pad wipes.

    Attributes:
        area: The ``area`` given (None for a grid made :meth:`from_mask`).
        x_centers, y_centers: Cell-centre coordinates along board x and y [m].
        inked: Read-only mask (ny, nx) of the cells that carry ink (inside ``area``).
        n_cells: Number of inked cells.
        n_wiped: Number of cells wiped so far.
        wiped_t: (ny, nx) time [s] at which each cell was first wiped (the ``t_s`` given to
            :meth:`update`), NaN for cells not wiped (or without ink); see
            :meth:`first_wiped_t`.
    """

    def __init__(
        self,
        area: InkArea,
        cell_m: float,
        pad_radius_m: float,
        force_threshold_n: float = 1.0,
    ) -> None:
        self.area: InkArea | None = area
        cell = positive_float("InkGrid.cell_m", cell_m)
        nx = max(1, math.ceil((area.x_max - area.x_min) / cell - 1e-9))
        ny = max(1, math.ceil((area.y_max - area.y_min) / cell - 1e-9))
        x_centers = area.x_min + (np.arange(nx) + 0.5) * cell
        y_centers = area.y_min + (np.arange(ny) + 0.5) * cell
        X, Y = np.meshgrid(x_centers, y_centers)
        self._set_cells(area.x_min, area.y_min, cell, area.contains(X, Y), pad_radius_m,
                        force_threshold_n)

    @classmethod
    def from_mask(cls, mask: InkMask, pad_radius_m: float, force_threshold_n: float = 1.0
                  ) -> InkGrid:
        """The grid of an :class:`~qpwipe.motion.board_grid.InkMask`: the same cells (corner,
        size, count) and the same inked ones, so a coverage planner working on ``mask`` and
        this grid count the same cells. :attr:`area` is None.

        Raises:
            QpwipeValueError: ``mask`` is not an ``InkMask``, or it holds no inked cell.
        """
        if not isinstance(mask, InkMask):
            raise QpwipeValueError(f"InkGrid.from_mask: mask must be an InkMask, got {mask!r}")
        grid = cls.__new__(cls)
        grid.area = None
        x0, y0 = mask.grid.origin_m
        grid._set_cells(x0, y0, mask.grid.cell_m, mask.mask, pad_radius_m, force_threshold_n)
        return grid

    def _set_cells(self, x0: float, y0: float, cell_m: float, inked: NDArray[np.bool_],
                   pad_radius_m: float, force_threshold_n: float) -> None:
        """The cells from ``(x0, y0)`` [m] (lower-left corner of cell (0, 0)), of side
        ``cell_m`` [m], inked where ``inked`` (ny, nx) is True."""
        self.cell_m = positive_float("InkGrid.cell_m", cell_m)
        self.pad_radius_m = positive_float("InkGrid.pad_radius_m", pad_radius_m)
        self.force_threshold_n = finite_float("InkGrid.force_threshold_n", force_threshold_n)
        ny, nx = inked.shape
        self._x0 = float(x0)
        self._y0 = float(y0)
        self._nx, self._ny = nx, ny
        self.x_centers = self._x0 + (np.arange(nx) + 0.5) * self.cell_m
        self.y_centers = self._y0 + (np.arange(ny) + 0.5) * self.cell_m
        self.inked = np.array(inked, dtype=bool)
        self.inked.setflags(write=False)
        self.n_cells = int(np.count_nonzero(self.inked))
        if self.n_cells == 0:
            raise QpwipeValueError(
                "InkGrid: no cell is inked (an ink area that holds no cell centre needs a "
                "smaller cell_m)"
            )
        weights = [1 << i for i in range(nx)]
        self._inked_rows = [
            sum(w for w, on in zip(weights, row, strict=True) if on) for row in self.inked.tolist()
        ]
        self._rows = list(self._inked_rows)  # bit i of row j: cell (j, i) still inked
        self.n_wiped = 0
        self._r2 = self.pad_radius_m**2
        self.wiped_t = np.full((ny, nx), np.nan)

    @property
    def coverage(self) -> float:
        """Fraction of the inked cells wiped so far, in [0, 1]."""
        return self.n_wiped / self.n_cells

    @property
    def wiped(self) -> NDArray[np.bool_]:
        """Mask (ny, nx) of the cells wiped so far (a new array)."""
        remaining = np.array(
            [[(row >> i) & 1 for i in range(self._nx)] for row in self._rows], dtype=bool
        ).reshape(self._ny, self._nx)
        return np.asarray(self.inked & ~remaining)

    def reset(self) -> None:
        """Put the ink back on every cell."""
        self._rows = list(self._inked_rows)
        self.n_wiped = 0
        self.wiped_t.fill(np.nan)

    def update(self, x: float, y: float, normal_force_n: float, t_s: float = math.nan) -> int:
        """Wipe under a pad centred at ``(x, y)`` [m], board frame, pressing ``normal_force_n`` [N].

        ``t_s`` [s] is recorded in :attr:`wiped_t` for each cell this call wipes.

        Returns:
            The number of cells newly wiped (0 when the force is below the threshold).
        """
        if not normal_force_n >= self.force_threshold_n:
            return 0
        r = self.pad_radius_m
        cell = self.cell_m
        ceil, floor, sqrt = math.ceil, math.floor, math.sqrt
        # Cell i's centre is x0 + (i + 1/2) cell: rows whose centre is within r of y.
        fy = (y - self._y0) / cell - 0.5
        j0 = max(0, ceil(fy - r / cell))
        j1 = min(self._ny - 1, floor(fy + r / cell))
        fx = (x - self._x0) / cell - 0.5
        last = self._nx - 1
        rows = self._rows
        r2 = self._r2 / (cell * cell)  # radius^2 in cell units
        count = 0
        for j in range(j0, j1 + 1):
            dy = j - fy
            h2 = r2 - dy * dy
            if h2 < 0.0:
                continue
            h = sqrt(h2)
            a = ceil(fx - h)
            b = floor(fx + h)
            if a < 0:
                a = 0
            if b > last:
                b = last
            if a > b:
                continue
            row = rows[j]
            new = row & (((1 << (b - a + 1)) - 1) << a)
            if new:
                rows[j] = row ^ new
                count += new.bit_count()
                self._stamp(j, new, t_s)
        self.n_wiped += count
        return count

    def _stamp(self, j: int, new: int, t_s: float) -> None:
        """Record ``t_s`` for the cells of row ``j`` whose bits are set in ``new`` (each cell
        is wiped once, so this runs at most :attr:`n_cells` times per run in all)."""
        times = self.wiped_t[j]
        while new:
            low = new & -new
            times[low.bit_length() - 1] = t_s
            new ^= low

    def first_wiped_t(self) -> NDArray[np.float64]:
        """Time [s] each inked cell was first wiped, NaN for cells still inked: shape
        ``(n_cells,)``, in the order of :meth:`cell_centers` (a new array)."""
        return np.array(self.wiped_t[self.inked])

    def cell_centers(self) -> NDArray[np.float64]:
        """Centres ``(n_cells, 2)`` [m], board frame, of the inked cells."""
        X, Y = np.meshgrid(self.x_centers, self.y_centers)
        return np.column_stack([X[self.inked], Y[self.inked]])

