"""Geometric figures of a coverage plan on the ink's grid: swept area, coverage, overwipe.

The pad wipes a cell when the cell's centre comes within the pad's radius of the pad's centre
(the rule of the simulator's ``InkGrid``), so the *swept area* of a plan is the set of cells whose
centre lies within ``r`` of a path run in contact (the passes and the slides between them).
The paths are sampled every quarter cell; a cell centre between two samples is then at most
``(cell/8)² / (2 r)`` farther from the nearest sample than from the path (under 0.01 mm for
5 mm cells and a 25 mm pad).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from qpwipe._validation import positive_float
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.board_path import BoardPath
from qpwipe.motion.coverage import CoveragePlan
from qpwipe.motion.ink import BoardGrid, InkMask

__all__ = ["ideal_coverage", "overwipe", "path_length_m", "swept_mask", "swept_points_mask"]

_CHUNK = 2048  # samples stamped at once (bounds the memory of the stamp)


def _paths_of(plan_or_paths: CoveragePlan | Sequence[BoardPath]) -> list[BoardPath]:
    if isinstance(plan_or_paths, CoveragePlan):
        return plan_or_paths.contact_paths
    paths = list(plan_or_paths)
    if not all(isinstance(p, BoardPath) for p in paths):
        raise QpwipeValueError("expected a CoveragePlan or a sequence of BoardPath")
    return paths


def path_length_m(plan_or_paths: CoveragePlan | Sequence[BoardPath]) -> float:
    """Arc length [m] run in contact: a plan's passes and slides, or the paths given."""
    return float(sum(path.length for path in _paths_of(plan_or_paths)))


def swept_mask(plan_or_paths: CoveragePlan | Sequence[BoardPath], grid: BoardGrid,
               pad_radius_m: float | None = None) -> InkMask:
    """The cells of a grid aligned with ``grid``, extended to hold every swept cell, whose
    centre comes within the pad's radius [m] of a contact path (the plan's radius by default).
    """
    paths = _paths_of(plan_or_paths)
    if pad_radius_m is None:
        if not isinstance(plan_or_paths, CoveragePlan):
            raise QpwipeValueError("pad_radius_m is needed when paths are given")
        pad_radius_m = plan_or_paths.pad_radius_m
    cell = grid.cell_m
    samples = np.vstack([p.sample_points(0.25 * cell) for p in paths]) if paths else np.zeros(
        (0, 2))
    return swept_points_mask(samples, grid, pad_radius_m)


def swept_points_mask(points: Any, grid: BoardGrid, pad_radius_m: float) -> InkMask:
    """The cells of a grid aligned with ``grid``, extended to hold every swept cell, whose
    centre lies within ``pad_radius_m`` [m] of one of the board ``points`` ((N, 2) [m]: the
    pad's centre where it pressed, for example a run's logged positions)."""
    r = positive_float("pad_radius_m", pad_radius_m)
    samples = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    cell = grid.cell_m
    if samples.shape[0]:
        lo = samples.min(axis=0) - r
        hi = samples.max(axis=0) + r
        grid = grid.extended(float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]))
    ny, nx = grid.shape
    swept = np.zeros(ny * nx, dtype=bool)
    reach = math.ceil(r / cell) + 1
    window_i, window_j = np.meshgrid(np.arange(-reach, reach + 1), np.arange(-reach, reach + 1))
    di, dj = window_i.ravel(), window_j.ravel()
    x0, y0 = grid.origin_m
    for first in range(0, samples.shape[0], _CHUNK):
        chunk = samples[first:first + _CHUNK]
        ci = np.floor((chunk[:, 0] - x0) / cell).astype(np.int64)
        cj = np.floor((chunk[:, 1] - y0) / cell).astype(np.int64)
        i = ci[:, None] + di[None, :]
        j = cj[:, None] + dj[None, :]
        valid = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        dx = x0 + (i + 0.5) * cell - chunk[:, :1]
        dy = y0 + (j + 0.5) * cell - chunk[:, 1:]
        hit = valid & (dx * dx + dy * dy <= r * r)
        swept[(j * nx + i)[hit]] = True
    return InkMask(grid, swept.reshape(ny, nx))


def ideal_coverage(plan_or_paths: CoveragePlan | Sequence[BoardPath], mask: InkMask,
                   pad_radius_m: float | None = None) -> float:
    """Fraction of the inked cells of ``mask`` that the swept area holds, in [0, 1]."""
    if mask.n_cells == 0:
        raise QpwipeValueError("the ink mask has no inked cell")
    swept = swept_mask(plan_or_paths, mask.grid, pad_radius_m)
    ink = mask.on_grid(swept.grid)
    return float(np.count_nonzero(swept.mask & ink.mask)) / mask.n_cells


def overwipe(plan_or_paths: CoveragePlan | Sequence[BoardPath], mask: InkMask,
             pad_radius_m: float | None = None) -> float:
    """Fraction of the swept cells that had no ink, in [0, 1] (0 when nothing is swept)."""
    swept = swept_mask(plan_or_paths, mask.grid, pad_radius_m)
    if swept.n_cells == 0:
        return 0.0
    ink = mask.on_grid(swept.grid)
    return float(np.count_nonzero(swept.mask & ~ink.mask)) / swept.n_cells
