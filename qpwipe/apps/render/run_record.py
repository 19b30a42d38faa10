"""A finished run read back from its folder: the per-cycle log, the scenario, the board and ink.

The renderers (:mod:`qpwipe.apps.render.video`, :mod:`qpwipe.apps.render.rerun_export`) work from a
:class:`RunRecord` only, never from a simulator: a robot run, which had none, replays the same
way (its logged joint states drive the model).

The ink comes from the log (``ink_cells_xy`` [m, board frame], ``ink_cell_m`` [m],
``ink_wiped_t`` [s], written by :func:`qpwipe.apps.wipe.write_outputs` for a simulated run). A
simulated run's log without them is replayed on the scenario's ink grid from the logged tool
position and measured pressing force (:func:`ink_from_tool_path`), an estimate of the backend's
own wiping (which uses the contact force before any sensor noise). A robot run has no ink.
"""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.scenario import Scenario, load_scenario
from qpwipe.backends.mujoco.ink import InkGrid
from qpwipe.errors import ConfigError, QpwipeValueError

REQUIRED_ARRAYS = ("t", "phase", "q", "p_des", "p_act", "f_des", "f_meas")
"""Log arrays a replay cannot do without."""


@dataclass(frozen=True)
class InkRecord:
    """The board's ink over a run.

    Attributes:
        cells_xy: ``(n, 2)`` centres of the inked cells [m], board frame.
        cell_m: Side of a cell [m].
        wiped_t: ``(n,)`` time [s] each cell was first wiped, NaN for never.
        estimated: True when the times were replayed from the log
            (:func:`ink_from_tool_path`) rather than recorded by the simulator.
    """

    cells_xy: NDArray[np.float64]
    cell_m: float
    wiped_t: NDArray[np.float64]
    estimated: bool = False

    def remaining(self, t_s: float) -> NDArray[np.bool_]:
        """Mask of the cells still inked at time ``t_s`` [s]."""
        return np.asarray(~(self.wiped_t <= t_s))


@dataclass(frozen=True)
class RunRecord:
    """A run's log arrays, its scenario, its board pose and its ink.

    Attributes:
        arrays: The ``log.npz`` arrays by name (``t`` [s], ``q`` [rad], ``p_des`` [m, base
            frame], ... see :class:`qpwipe.apps.wipe.WipeLog`).
        scenario: The run's settings (its ``scenario.toml``).
        board_center: Centre of the board's surface [m], base frame.
        board_rotation: Board axes in the base frame (columns x, y, outward normal).
        ink: The ink, or None (a robot run).
        phase_names: Name of each phase value in ``arrays["phase"]``.
        run_dir: The folder it was read from (None when built from arrays).
    """

    arrays: dict[str, NDArray[Any]]
    scenario: Scenario
    board_center: NDArray[np.float64]
    board_rotation: NDArray[np.float64]
    ink: InkRecord | None
    phase_names: tuple[str, ...]
    run_dir: Path | None = None

    @property
    def t(self) -> NDArray[np.float64]:
        """Time of each logged cycle [s]."""
        return self.arrays["t"]

    @property
    def duration_s(self) -> float:
        """Time from the first to the last logged cycle [s]."""
        t = self.t
        return float(t[-1] - t[0])

    def phase_name(self, value: int) -> str:
        """The name of a logged phase value."""
        if 0 <= value < len(self.phase_names):
            return self.phase_names[value]
        return str(value)

    def tracking_error_m(self) -> NDArray[np.float64]:
        """In-plane (board plane) distance [m] between the desired and the actual tool
        position, per cycle (the error :func:`qpwipe.apps.wipe.compute_metrics` rates)."""
        err = self.arrays["p_des"] - self.arrays["p_act"]
        n = self.board_rotation[:, 2]
        in_plane = err - np.outer(err @ n, n)
        return np.asarray(np.linalg.norm(in_plane, axis=1))


def ink_from_tool_path(
    grid: InkGrid,
    t: NDArray[np.float64],
    p_tool_base: NDArray[np.float64],
    force_n: NDArray[np.float64],
    board_center: NDArray[np.float64],
    board_rotation: NDArray[np.float64],
) -> InkRecord:
    """Wipe ``grid`` (reset first) along a logged tool path and return the first-wiped times.

    Args:
        grid: The scenario's ink grid.
        t: Time of each cycle [s].
        p_tool_base: ``(n, 3)`` tool positions [m], base frame.
        force_n: ``(n,)`` pressing force [N].
        board_center, board_rotation: The board's pose, base frame.
    """
    grid.reset()
    local = (np.asarray(p_tool_base) - board_center) @ board_rotation
    for ti, (x, y), f in zip(t.tolist(), local[:, :2].tolist(), force_n.tolist(), strict=True):
        grid.update(x, y, f, ti)
    return InkRecord(grid.cell_centers(), grid.cell_m, grid.first_wiped_t(), estimated=True)


def _check_arrays(arrays: dict[str, NDArray[Any]], where: str) -> None:
    missing = [name for name in REQUIRED_ARRAYS if name not in arrays]
    if missing:
        raise QpwipeValueError(f"{where}: the log lacks the arrays {missing}")
    n = len(arrays["t"])
    if n < 2:
        raise QpwipeValueError(f"{where}: the log holds {n} cycle(s); a replay needs 2 or more")
    for name in REQUIRED_ARRAYS:
        if len(arrays[name]) != n:
            raise QpwipeValueError(
                f"{where}: log array {name!r} has {len(arrays[name])} rows, 't' has {n}"
            )
    if arrays["q"].ndim != 2 or arrays["q"].shape[1] != 7:
        raise QpwipeValueError(f"{where}: log array 'q' must be (n, 7), got {arrays['q'].shape}")
    if not np.all(np.isfinite(arrays["q"])) or not np.all(np.diff(arrays["t"]) >= 0.0):
        raise QpwipeValueError(f"{where}: 'q' must be finite and 't' non-decreasing")


def record_from_arrays(
    arrays: dict[str, NDArray[Any]], scenario: Scenario, run_dir: Path | None = None
) -> RunRecord:
    """A :class:`RunRecord` from log arrays (as in ``log.npz``) and the run's scenario.

    Raises:
        QpwipeValueError: an array a replay needs is missing or malformed.
    """
    where = str(run_dir / "log.npz") if run_dir is not None else "log arrays"
    _check_arrays(arrays, where)
    scene = scenario.scene
    if "board_center" in arrays and "board_rotation" in arrays:
        center = np.asarray(arrays["board_center"], dtype=float).reshape(3)
        rotation = np.asarray(arrays["board_rotation"], dtype=float).reshape(3, 3)
    else:
        center = np.array(scene.board_center, dtype=float)
        rotation = scene.board_rotation_matrix
    ink: InkRecord | None = None
    if "ink_wiped_t" in arrays and "ink_cells_xy" in arrays:
        cell_m = float(arrays["ink_cell_m"]) if "ink_cell_m" in arrays else scene.ink_cell_m
        ink = InkRecord(np.asarray(arrays["ink_cells_xy"], dtype=float), cell_m,
                        np.asarray(arrays["ink_wiped_t"], dtype=float))
    elif scenario.run.backend == "sim":
        ink = ink_from_tool_path(scene.make_ink_grid(), arrays["t"], arrays["p_act"],
                                 arrays["f_meas"], center, rotation)
    if "phase_names" in arrays:
        names = tuple(str(v) for v in arrays["phase_names"].tolist())
    else:
        from qpwipe.behaviours.wiping import Phase

        names = tuple(p.name for p in Phase)
    return RunRecord(arrays, scenario, center, rotation, ink, names, run_dir)


def load_run(run_dir: str | Path) -> RunRecord:
    """Read a run folder written by ``qpwipe wipe`` (``log.npz`` and ``scenario.toml``).

    Raises:
        QpwipeValueError: the folder, its log or its scenario is missing or unreadable (the
            message names the file).
    """
    folder = Path(run_dir)
    log_path = folder / "log.npz"
    if not log_path.is_file():
        raise QpwipeValueError(f"{folder}: no log.npz (not a qpwipe run folder?)")
    try:
        with np.load(log_path, allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise QpwipeValueError(f"{log_path}: cannot read the log: {exc}") from exc
    scenario_path = folder / "scenario.toml"
    try:
        scenario = load_scenario(scenario_path if scenario_path.is_file() else None)
    except ConfigError as exc:
        raise QpwipeValueError(f"{scenario_path}: {exc}") from exc
    return record_from_arrays(arrays, scenario, folder)


def frame_indices(t: NDArray[np.float64], fps: float, speed: float) -> NDArray[np.int64]:
    """Index of the logged cycle shown in each video frame.

    Frame ``k`` shows simulated time ``t[0] + k * speed / fps`` [s] (the last cycle at or
    before it), up to the last logged cycle.
    """
    if not (math.isfinite(fps) and fps > 0.0 and math.isfinite(speed) and speed > 0.0):
        raise QpwipeValueError(f"fps and speed must be > 0, got fps={fps}, speed={speed}")
    duration = float(t[-1] - t[0])
    n_frames = math.floor(duration * fps / speed + 1e-9) + 1
    times = t[0] + np.arange(n_frames) * (speed / fps)
    index = np.searchsorted(t, times + 1e-9, side="right") - 1
    return np.asarray(np.clip(index, 0, len(t) - 1), dtype=np.int64)
