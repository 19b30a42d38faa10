"""What a run's video shows, drawn with MuJoCo's renderer: the scene of one frame.

:class:`FrameRenderer` rebuilds the run's MuJoCo scene
(:func:`qpwipe.backends.mujoco.scene.build_spec`, plus a light and a floor), sets the arm's
joint positions from the logged ``q``, runs ``mj_forward`` and renders offscreen with, added to
MuJoCo's scene as user geoms:

* the ink cells still on the board at that time (thin boxes on the board's surface, one per run
  of adjacent cells along a row, gone once the log says the cell was wiped);
* the reference path (the logged desired tool position, as line segments a millimetre or two
  above the board) and the current reference point (a red dot);
* a text overlay (MuJoCo's own font): time, phase, measured and desired pressing force,
  in-plane tracking error, coverage.

Every user geom is a draw call of a software renderer (Mesa's llvmpipe), so the ink goes as
runs of cells and the path as a thinned, de-duplicated polyline.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.render.run_record import InkRecord, RunRecord
from qpwipe.backends.mujoco.scene import PAD_GEOM, build_spec
from qpwipe.robot.model import ARM_JOINT_NAMES

_INK_RGBA = np.array([0.12, 0.18, 0.55, 1.0], dtype=np.float32)
_PATH_RGBA = np.array([0.95, 0.45, 0.05, 1.0], dtype=np.float32)
_MARKER_RGBA = np.array([0.9, 0.05, 0.05, 1.0], dtype=np.float32)
_BACKGROUND_RGB = (0.78, 0.82, 0.88)
_INK_HALF_THICKNESS_M = 0.0004
_PATH_LIFT_M = 0.0015
_PATH_STEP_M = 0.012
_IDENTITY = np.eye(3).reshape(9)


@dataclass(frozen=True)
class CameraView:
    """A free camera looking at ``lookat`` [m, base frame] from ``distance_m`` [m], turned by
    ``azimuth_deg`` about base z and tilted by ``elevation_deg`` (negative: from above)."""

    lookat: tuple[float, float, float] = (0.4, 0.05, 0.25)
    distance_m: float = 1.4
    azimuth_deg: float = 210.0
    elevation_deg: float = -30.0


class InkDrawer:
    """The ink cells as boxes on the board: one box per run of adjacent inked cells in a row."""

    def __init__(self, ink: InkRecord, center: NDArray[np.float64],
                 rotation: NDArray[np.float64]) -> None:
        cell = ink.cell_m
        xy = ink.cells_xy
        row = np.round((xy[:, 1] - xy[:, 1].min()) / cell).astype(np.int64)  # row number
        order = np.lexsort((xy[:, 0], row))  # by row, then along x
        self._xy = xy[order]
        self._wiped_t = ink.wiped_t[order]
        row = row[order]
        # cell i continues the run of cell i-1: same row, next cell along x
        follows = np.zeros(len(order), dtype=bool)
        follows[1:] = (row[1:] == row[:-1]) & (np.diff(self._xy[:, 0]) < 1.5 * cell)
        self._follows = follows
        self._cell = cell
        self._center = center
        self._rotation = rotation
        self._mat = np.ascontiguousarray(rotation).reshape(9)
        self.n_cells = len(order)

    def remaining_fraction(self, t_s: float) -> float:
        """Fraction of the cells still inked at ``t_s`` [s]."""
        return float(np.count_nonzero(~(self._wiped_t <= t_s))) / max(1, self.n_cells)

    def draw(self, scene: mujoco.MjvScene, t_s: float) -> None:
        alive = ~(self._wiped_t <= t_s)
        prev = np.zeros_like(alive)
        prev[1:] = alive[:-1]
        nxt = np.zeros_like(alive)
        nxt[:-1] = alive[1:] & self._follows[1:]
        starts = np.flatnonzero(alive & ~(prev & self._follows))
        ends = np.flatnonzero(alive & ~nxt)
        half = 0.5 * self._cell
        x0 = self._xy[starts, 0] - half
        x1 = self._xy[ends, 0] + half
        y = self._xy[starts, 1]
        local = np.column_stack([0.5 * (x0 + x1), y, np.full(len(y), _INK_HALF_THICKNESS_M)])
        centres = self._center + local @ self._rotation.T
        size = np.zeros(3)
        for k in range(len(starts)):
            if scene.ngeom >= scene.maxgeom:
                return
            size[0] = 0.5 * (x1[k] - x0[k])
            size[1] = half
            size[2] = _INK_HALF_THICKNESS_M
            mujoco.mjv_initGeom(scene.geoms[scene.ngeom], int(mujoco.mjtGeom.mjGEOM_BOX), size,
                                centres[k], self._mat, _INK_RGBA)
            scene.ngeom += 1


def _path_segments(p_des: NDArray[np.float64], center: NDArray[np.float64],
                   normal: NDArray[np.float64]) -> NDArray[np.float64]:
    """The desired tool path [m], base frame, as ``(m, 2, 3)`` segments: thinned to points
    ``_PATH_STEP_M`` apart, without the segments a later lap retraces, and lifted to at least
    ``_PATH_LIFT_M`` above the board (the reference presses into it). Each segment is one draw
    call of a software renderer: few of them keep the frames fast."""
    keep = [0]
    last = p_des[0]
    for i in range(1, len(p_des)):
        if float(np.linalg.norm(p_des[i] - last)) >= _PATH_STEP_M:
            keep.append(i)
            last = p_des[i]
    if keep[-1] != len(p_des) - 1:
        keep.append(len(p_des) - 1)
    points = p_des[keep]
    height = (points - center) @ normal
    points = points + np.outer(np.maximum(height, _PATH_LIFT_M) - height, normal)
    segments = np.stack([points[:-1], points[1:]], axis=1)
    mids = segments.mean(axis=1)
    kept: list[int] = []
    for k in range(len(segments)):
        if kept and float(np.min(np.linalg.norm(mids[kept] - mids[k], axis=1))) < 0.25 * \
                _PATH_STEP_M:
            continue
        kept.append(k)
    return np.asarray(segments[kept])


def _draw_path(scene: mujoco.MjvScene, segments: NDArray[np.float64], width_px: float) -> None:
    line = int(mujoco.mjtGeom.mjGEOM_LINE)
    for a, b in segments:
        if scene.ngeom >= scene.maxgeom:
            return
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(geom, line, np.zeros(3), np.zeros(3), _IDENTITY, _PATH_RGBA)
        mujoco.mjv_connector(geom, line, width_px, a, b)
        scene.ngeom += 1


def _draw_marker(scene: mujoco.MjvScene, p: NDArray[np.float64]) -> None:
    if scene.ngeom < scene.maxgeom:
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], int(mujoco.mjtGeom.mjGEOM_SPHERE),
                            np.array([0.004, 0.0, 0.0]), p, _IDENTITY, _MARKER_RGBA)
        scene.ngeom += 1


def scene_model(record: RunRecord, width: int, height: int) -> mujoco.MjModel:
    """The run's scene with a light, a floor and an offscreen buffer of the frame size (no
    skybox: a textured sky costs a software renderer about a fifth of a frame)."""
    spec = build_spec(record.scenario.scene)
    spec.visual.global_.offwidth = max(width, 64)
    spec.visual.global_.offheight = max(height, 64)
    # No multisampling: on a software renderer (Mesa's llvmpipe) 4x MSAA costs more than the
    # whole rest of a frame.
    spec.visual.quality.offsamples = 0
    light = spec.worldbody.add_light()
    light.pos = np.array([0.6, -0.8, 2.2])
    light.dir = np.array([-0.2, 0.35, -1.0])
    light.diffuse = np.array([0.55, 0.55, 0.55])
    light.castshadow = False
    pad = spec.geom(PAD_GEOM)
    if pad is not None:  # felt green, against the blue ink
        pad.rgba = np.array([0.3, 0.62, 0.36, 1.0])
    # A box, not a plane: MuJoCo draws a plane as a fine grid (for its lighting), which costs
    # a software renderer a third of a frame at this size.
    floor = spec.worldbody.add_geom()
    floor.name = "qpwipe_floor"
    floor.type = mujoco.mjtGeom.mjGEOM_BOX
    floor.size = np.array([12.0, 12.0, 0.005])  # to the top of the default view
    floor.pos = np.array([0.3, 0.0, -0.006])
    floor.contype = 0
    floor.conaffinity = 0
    floor.rgba = np.array([0.72, 0.7, 0.66, 1.0])
    return spec.compile()


def _tenths(value: float) -> float:
    """``value`` rounded to 0.1, without a minus sign on zero."""
    return round(float(value), 1) + 0.0


def _overlay(record: RunRecord, i: int, t_s: float, error_mm: float, coverage: float | None,
             speed: float) -> tuple[str, str]:
    a = record.arrays
    labels = ["time", "phase", "force", "error", "coverage"]
    values = [
        f"{t_s:6.2f} s" + ("" if speed == 1.0 else f"  (x{speed:g})"),
        record.phase_name(int(a["phase"][i])),
        f"{_tenths(a['f_meas'][i]):5.1f} N  (desired {_tenths(a['f_des'][i]):4.1f} N)",
        f"{error_mm:5.2f} mm in plane",
        "n/a" if coverage is None else f"{100.0 * coverage:5.1f} %",
    ]
    return "\n".join(labels), "\n".join(values)


class FrameRenderer:
    """The scene of one run in an offscreen buffer: :meth:`render` draws one frame into
    :attr:`pixels` (bottom row first, as OpenGL reads them). Needs a current GL context."""

    def __init__(self, record: RunRecord, size: tuple[int, int], camera: CameraView) -> None:
        width, height = size
        self.record = record
        self.model = scene_model(record, width, height)
        self.data = mujoco.MjData(self.model)
        self._qpos_adr = [
            int(self.model.jnt_qposadr[mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT,
                                                         name)])
            for name in ARM_JOINT_NAMES]
        self._ink = (InkDrawer(record.ink, record.board_center, record.board_rotation)
                     if record.ink is not None else None)
        self._path = _path_segments(record.arrays["p_des"], record.board_center,
                                    record.board_rotation[:, 2])
        extra = len(self._path) + (self._ink.n_cells if self._ink is not None else 0) + 8
        self._scene = mujoco.MjvScene(self.model, maxgeom=self.model.ngeom + extra)
        self._option = mujoco.MjvOption()
        cam = mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = camera.lookat
        cam.distance = camera.distance_m
        cam.azimuth = camera.azimuth_deg
        cam.elevation = camera.elevation_deg
        self._camera = cam
        font = (mujoco.mjtFontScale.mjFONTSCALE_50 if height < 360
                else mujoco.mjtFontScale.mjFONTSCALE_100 if height < 720
                else mujoco.mjtFontScale.mjFONTSCALE_150)
        self._con = mujoco.MjrContext(self.model, int(font))
        mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), self._con)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._line_px = max(1.0, height / 240.0)
        self._error_mm = record.tracking_error_m() * 1e3
        self.pixels = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, i: int, t_s: float, speed: float) -> NDArray[np.uint8]:
        """Frame of logged cycle ``i`` at video time ``t_s`` [s] (the ink as it was then)."""
        a = self.record.arrays
        scene, con = self._scene, self._con
        self.data.qpos[self._qpos_adr] = a["q"][i]
        mujoco.mj_forward(self.model, self.data)
        mujoco.mjv_updateScene(self.model, self.data, self._option, None, self._camera,
                               int(mujoco.mjtCatBit.mjCAT_ALL), scene)
        coverage = None
        if self._ink is not None:
            self._ink.draw(scene, t_s)
            coverage = 1.0 - self._ink.remaining_fraction(t_s)
        _draw_path(scene, self._path, self._line_px)
        _draw_marker(scene, a["p_des"][i])
        mujoco.mjr_render(self._rect, scene, con)
        left, right = _overlay(self.record, i, t_s, float(self._error_mm[i]), coverage, speed)
        mujoco.mjr_overlay(int(mujoco.mjtFont.mjFONT_NORMAL),
                           int(mujoco.mjtGridPos.mjGRID_TOPLEFT), self._rect, left, right, con)
        mujoco.mjr_readPixels(self.pixels, None, self._rect, con)
        return self.pixels

    def close(self) -> None:
        """Free the GL resources (with the context current)."""
        self._con.free()
