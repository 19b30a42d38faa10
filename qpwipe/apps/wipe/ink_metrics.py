"""The cleaning figures of a run: how much ink, how fast it went, how much bare board was wiped.

:func:`ink_metrics` computes them from arrays of the run's log (the pad's positions and
pressing force, when contact began) and the ink grid's record (each inked cell's centre and
first-wiped time), so a test can hand it a log built by hand:

* ``ink_cells``: the inked cells;
* ``time_to_clean_s``: from the first contact to the time the last cell that was wiped was
  wiped (with ``coverage`` 1, the time the board was clean); None when no cell was wiped;
* ``overwipe``: the fraction of the swept cells that had no ink. The swept cells are those,
  on the ink's grid extended over the board, whose centre came within the pad's radius of the
  pad's centre on a cycle it pressed with at least the wiping threshold: the simulator's rule
  (:class:`~qpwipe.backends.mujoco.ink.InkGrid`) applied to every cell, inked or not.

Board frame (origin at the board's surface point, axes the board's), m, s, N.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.errors import QpwipeValueError
from qpwipe.motion.board_grid import BoardGrid
from qpwipe.motion.coverage_metrics import swept_points_mask

__all__ = ["board_positions", "ink_metrics"]

FloatArray = NDArray[np.float64]


def board_positions(p_base: Any, board_center: Any, board_rotation: Any) -> FloatArray:
    """Base-frame points (N, 3) [m] in the board frame, in-plane ``(x, y)`` (N, 2) [m]."""
    R = np.asarray(board_rotation, dtype=np.float64)
    local = (np.asarray(p_base, dtype=np.float64) - np.asarray(board_center, dtype=np.float64)
             ) @ R
    return np.asarray(local[:, :2])


def ink_metrics(board_xy: Any, force_n: Any, contact_t: float | None, cells_xy: Any,
                wiped_t: Any, cell_m: float, pad_radius_m: float, force_threshold_n: float
                ) -> dict[str, Any]:
    """``ink_cells``, ``time_to_clean_s`` and ``overwipe`` (see the module docstring).

    Args:
        board_xy: The pad centre's board position on each logged cycle, (N, 2) [m].
        force_n: The pressing force on each cycle, (N,) [N] (the true force where known).
        contact_t: When the first contact was declared [s] (None: never).
        cells_xy: The inked cells' centres, (M, 2) [m], on a grid of ``cell_m`` cells.
        wiped_t: When each was first wiped, (M,) [s], NaN for never.
        cell_m: The cells' side [m].
        pad_radius_m: The pad's radius [m].
        force_threshold_n: The force [N] from which the pad wipes.

    Raises:
        QpwipeValueError: arrays of mismatched shapes.
    """
    xy = np.asarray(board_xy, dtype=np.float64).reshape(-1, 2)
    force = np.asarray(force_n, dtype=np.float64).reshape(-1)
    cells = np.asarray(cells_xy, dtype=np.float64).reshape(-1, 2)
    times = np.asarray(wiped_t, dtype=np.float64).reshape(-1)
    if force.shape[0] != xy.shape[0]:
        raise QpwipeValueError(
            f"force_n has {force.shape[0]} rows, board_xy {xy.shape[0]}: one per cycle"
        )
    if times.shape[0] != cells.shape[0]:
        raise QpwipeValueError(
            f"wiped_t has {times.shape[0]} entries, cells_xy {cells.shape[0]}: one per cell"
        )
    out: dict[str, Any] = {"ink_cells": int(cells.shape[0]), "time_to_clean_s": None,
                           "overwipe": None}
    if cells.shape[0] == 0:
        return out
    wiped = np.isfinite(times)
    if contact_t is not None and math.isfinite(contact_t) and np.any(wiped):
        out["time_to_clean_s"] = float(np.max(times[wiped]) - contact_t)
    pressing = force >= force_threshold_n
    if not np.any(pressing):
        out["overwipe"] = 0.0
        return out
    half = 0.5 * cell_m
    ink_grid = BoardGrid.covering(float(cells[:, 0].min()) - half,
                                  float(cells[:, 0].max()) + half,
                                  float(cells[:, 1].min()) - half,
                                  float(cells[:, 1].max()) + half, cell_m)
    swept = swept_points_mask(xy[pressing], ink_grid, pad_radius_m)
    x0, y0 = swept.grid.origin_m
    cols = np.floor((cells[:, 0] - x0) / cell_m).astype(np.int64)
    rows = np.floor((cells[:, 1] - y0) / cell_m).astype(np.int64)
    inked = np.zeros(swept.grid.shape, dtype=bool)
    inked[rows, cols] = True
    n_swept = swept.n_cells
    out["overwipe"] = (float(np.count_nonzero(swept.mask & ~inked)) / n_swept
                       if n_swept else 0.0)
    return out


def contact_length_m(behaviour: Any) -> float:
    """Arc length [m] the behaviour's strokes run in contact: every pass's and every slide's
    time-law range (the circle's laps included), as planned."""
    strokes = [p.stroke for p in behaviour.passes]
    strokes += [link.slide for link in getattr(behaviour, "links", ()) if link.slide is not None]
    return float(sum(abs(float(s.time_law.q_f) - float(s.time_law.q_i)) for s in strokes))


def cleaning_metrics(arrays: dict[str, NDArray[Any]], behaviour: Any, ink: Any,
                     pad_radius_m: float) -> dict[str, Any]:
    """The cleaning figures of a run for ``metrics.json``: ``pattern``, ``path_length_m``
    (:func:`contact_length_m`), ``plan_time_lower_bound_s`` and ``planned_time_s`` (a
    coverage plan's, None for the circle), and :func:`ink_metrics`' ``ink_cells``,
    ``time_to_clean_s`` and ``overwipe`` (None without an ink grid: a robot).

    Args:
        arrays: The log's arrays (``t``, ``p_act``, ``f_meas``, ``f_true`` when known).
        behaviour: The run's :class:`~qpwipe.behaviours.wiping.WipingBehaviour`.
        ink: The simulator's :class:`~qpwipe.backends.mujoco.ink.InkGrid`, or None.
        pad_radius_m: The pad's radius [m].
    """
    plan = behaviour.plan
    out: dict[str, Any] = {
        "pattern": plan.pattern if plan is not None else behaviour.config.pattern,
        "path_length_m": contact_length_m(behaviour),
        "plan_time_lower_bound_s": plan.time_lower_bound_s() if plan is not None else None,
        "planned_time_s": plan.planned_time_s() if plan is not None else None,
        "ink_cells": None, "time_to_clean_s": None, "overwipe": None,
    }
    if ink is None:
        return out
    board = behaviour.board
    force = arrays["f_true"] if "f_true" in arrays else arrays["f_meas"]
    xy = board_positions(arrays["p_act"], board.point, board.R)
    out.update(ink_metrics(xy, force, behaviour.phase_starts.get("WIPE"), ink.cell_centers(),
                           ink.first_wiped_t(), ink.cell_m, pad_radius_m,
                           ink.force_threshold_n))
    return out
