"""A finished run as a Rerun recording (``.rrd``), logged as columns after the run.

Everything is sent with ``send_columns`` (one call per entity for the whole run; never one
``rr.log`` per cycle) on the timeline ``sim_time`` (simulated seconds). Needs ``rerun-sdk`` (the
``viz`` extra: ``pip install 'qpwipe[viz]'``).

Entities (3-D ones under ``world``, the base frame, metres):

* ``world/robot/<link>``: each link's pose, from Pinocchio's forward kinematics of the logged
  ``q`` (``pose_rate_hz``), and under it, once and static, the link's meshes: example-robot-data's
  Panda collision meshes (STL, as the MuJoCo scene draws them) and the fingers' boxes, placed by
  their URDF origins; ``world/robot/wiping_pad`` carries the pad (a cylinder);
* ``world/board`` (the board's pose and box) and ``world/board/ink`` (the cells still inked,
  board frame, at ``ink_rate_hz``), when the run has ink;
* ``world/tool/desired`` and ``world/tool/actual`` (the tool point, ``pose_rate_hz``) and their
  whole paths ``world/tool/desired_path`` and ``world/tool/actual_path`` (static line strips);
* time series at every logged cycle: ``joints/q`` [rad], ``joints/dq`` [rad/s], ``joints/tau``
  [N m] (7 series each), ``force/measured`` and ``force/desired`` [N], ``force/f_ext`` [N, N m]
  (6 series, base frame), ``tracking/error_mm`` (in plane), ``phase`` (the phase value), and
  ``coverage`` when the run has ink; ``events/phase`` holds one text entry per phase change.
"""

from __future__ import annotations

import os
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.render.gl import RenderError
from qpwipe.apps.render.run_record import RunRecord, load_run
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import TOOL_FRAME, find_panda_description

TIMELINE = "sim_time"
"""The recording's timeline: simulated time [s]."""

LINKS = (*(f"panda_link{i}" for i in range(9)), "panda_hand", "panda_leftfinger",
         "panda_rightfinger")
"""The robot links whose poses are logged (the URDF's links with geometry, and the flange)."""


@dataclass(frozen=True)
class RerunReport:
    """What :func:`write_rerun` wrote.

    Attributes:
        path: The ``.rrd`` file.
        entities: The entity paths logged.
        cycles: Logged cycles in the time series.
        poses: Samples of the link poses.
        write_s: Wall time [s].
    """

    path: str
    entities: tuple[str, ...]
    cycles: int
    poses: int
    write_s: float


@dataclass(frozen=True)
class _LinkGeometry:
    """One URDF collision element: its pose in the link frame and a mesh file or box size."""

    origin: NDArray[np.float64]  # (4, 4)
    mesh_path: Path | None
    box_size: tuple[float, float, float] | None


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> NDArray[np.float64]:
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def link_geometry(urdf_path: Path, description_dir: Path) -> dict[str, list[_LinkGeometry]]:
    """The collision geometry of each URDF link (meshes resolved under ``description_dir``)."""
    root = ET.parse(urdf_path).getroot()
    out: dict[str, list[_LinkGeometry]] = {}
    for link in root.findall("link"):
        items: list[_LinkGeometry] = []
        for collision in link.findall("collision"):
            origin = np.eye(4)
            element = collision.find("origin")
            if element is not None:
                xyz = [float(v) for v in element.get("xyz", "0 0 0").split()]
                rpy = [float(v) for v in element.get("rpy", "0 0 0").split()]
                origin[:3, :3] = _rpy_matrix(*rpy)
                origin[:3, 3] = xyz
            geometry = collision.find("geometry")
            if geometry is None:
                continue
            mesh, box = geometry.find("mesh"), geometry.find("box")
            if mesh is not None:
                name = mesh.get("filename", "")
                tail = name.split("panda_description/", 1)[-1] if "panda_description/" in name \
                    else name.rsplit("/", 1)[-1]
                path = description_dir / tail
                if path.is_file():
                    items.append(_LinkGeometry(origin, path, None))
            elif box is not None:
                sx, sy, sz = (float(v) for v in box.get("size", "0 0 0").split())
                items.append(_LinkGeometry(origin, None, (sx, sy, sz)))
        out[link.get("name", "")] = items
    return out


def _sample(n: int, t: NDArray[np.float64], rate_hz: float) -> NDArray[np.int64]:
    """Indices of the cycles nearest to a ``rate_hz`` grid over ``t`` (first and last kept)."""
    if rate_hz <= 0.0:
        raise QpwipeValueError(f"rates must be > 0 Hz, got {rate_hz}")
    grid = np.arange(t[0], t[-1], 1.0 / rate_hz)
    index = np.unique(np.append(np.searchsorted(t, grid), n - 1))
    return np.asarray(np.clip(index, 0, n - 1), dtype=np.int64)


def write_rerun(
    source: RunRecord | str | Path,
    out_path: str | Path,
    *,
    pose_rate_hz: float = 100.0,
    ink_rate_hz: float = 5.0,
) -> RerunReport:
    """Write a run as a Rerun recording (see the module docstring for the entities).

    Args:
        source: A run folder or a :class:`RunRecord`.
        out_path: The ``.rrd`` file (written whole, then renamed into place).
        pose_rate_hz: Rate of the link poses and tool points [Hz] (the scalar series keep
            every cycle).
        ink_rate_hz: Rate of the ink snapshots [Hz].

    Raises:
        RenderError: rerun-sdk is not installed (``pip install 'qpwipe[viz]'``).
        QpwipeValueError: an unreadable run folder or bad rates.
    """
    try:
        import rerun as rr
    except ImportError as exc:
        raise RenderError(
            "a Rerun recording needs rerun-sdk: pip install 'qpwipe[viz]'"
        ) from exc
    start = time.perf_counter()
    record = source if isinstance(source, RunRecord) else load_run(source)
    a = record.arrays
    t = np.asarray(a["t"], dtype=float)
    n = len(t)
    poses = _sample(n, t, pose_rate_hz)
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".rrd", dir=out.parent)
    os.close(fd)
    tmp = Path(name)
    entities: list[str] = []
    rec = rr.RecordingStream("qpwipe")
    try:
        rec.save(str(tmp))

        def columns(path: str, index: NDArray[np.int64] | None, cols: Any) -> None:
            times = t if index is None else t[index]
            rec.send_columns(path, indexes=[rr.TimeColumn(TIMELINE, duration=times)],
                             columns=cols)
            if path not in entities:
                entities.append(path)

        def static(path: str, *archetypes: Any) -> None:
            for archetype in archetypes:
                rec.log(path, archetype, static=True)
            if path not in entities:
                entities.append(path)

        _log_robot(rr, record, poses, columns, static)
        _log_board(rr, record, t, ink_rate_hz, columns, static)
        for label, key, colour in (("desired", "p_des", (240, 120, 20)),
                                   ("actual", "p_act", (40, 110, 220))):
            p = np.asarray(a[key], dtype=float)
            static(f"world/tool/{label}_path",
                   rr.LineStrips3D([p[poses]], radii=0.001, colors=[colour]))
            columns(f"world/tool/{label}", poses,
                    rr.Points3D.columns(positions=p[poses], radii=np.full(len(poses), 0.004),
                                        colors=np.tile(colour, (len(poses), 1))))
        joint_names = [f"joint {j + 1}" for j in range(7)]
        for key, entity in (("q", "joints/q"), ("dq", "joints/dq"), ("tau", "joints/tau")):
            if key in a:
                static(entity, rr.SeriesLines(names=joint_names))
                columns(entity, None, rr.Scalars.columns(scalars=np.asarray(a[key], float)))
        columns("force/measured", None, rr.Scalars.columns(scalars=a["f_meas"]))
        columns("force/desired", None, rr.Scalars.columns(scalars=a["f_des"]))
        if "f_ext" in a:
            static("force/f_ext", rr.SeriesLines(names=["fx", "fy", "fz", "mx", "my", "mz"]))
            columns("force/f_ext", None, rr.Scalars.columns(scalars=np.asarray(a["f_ext"], float)))
        columns("tracking/error_mm", None,
                rr.Scalars.columns(scalars=record.tracking_error_m() * 1e3))
        phase = np.asarray(a["phase"], dtype=np.int64)
        columns("phase", None, rr.Scalars.columns(scalars=phase.astype(float)))
        changes = np.flatnonzero(np.diff(phase, prepend=-1))
        columns("events/phase", changes,
                rr.TextLog.columns(text=[record.phase_name(int(phase[i])) for i in changes]))
        if record.ink is not None and "coverage" in a:
            columns("coverage", None, rr.Scalars.columns(scalars=a["coverage"]))
        rec.flush()
        disconnect = getattr(rec, "disconnect", None)
        if disconnect is not None:
            disconnect()
        os.chmod(tmp, 0o644)
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return RerunReport(str(out), tuple(entities), n, len(poses), time.perf_counter() - start)


def _log_robot(rr: Any, record: RunRecord, poses: NDArray[np.int64], columns: Any,
               static: Any) -> None:
    """Link meshes (static) and link poses (columns) from Pinocchio FK of the logged q."""
    import pinocchio as pin

    robot = record.scenario.robot_model()  # the run's robot ([robot] model) and pad
    description = find_panda_description()  # the Panda's meshes serve both robots
    geometry = link_geometry(robot.urdf_path, description)
    model, data = robot.model, robot.data
    frames = [(name, model.getFrameId(name)) for name in LINKS if model.existFrame(name)]
    frames.append(("wiping_pad", robot.tool_frame_id))
    q = np.asarray(record.arrays["q"], dtype=float)[poses]
    translations = np.zeros((len(frames), len(poses), 3))
    rotations = np.zeros((len(frames), len(poses), 3, 3))
    for k, qk in enumerate(q):
        pin.framesForwardKinematics(model, data, qk)
        for f, (_, fid) in enumerate(frames):
            placement = data.oMf[fid]
            translations[f, k] = placement.translation
            rotations[f, k] = placement.rotation
    grey = (225, 225, 232)
    for f, (name, _) in enumerate(frames):
        entity = f"world/robot/{name}"
        columns(entity, poses, rr.Transform3D.columns(translation=translations[f],
                                                      mat3x3=rotations[f]))
        for g, item in enumerate(geometry.get(name, [])):
            child = f"{entity}/geom_{g}"
            placed = rr.Transform3D(translation=item.origin[:3, 3], mat3x3=item.origin[:3, :3])
            if item.mesh_path is not None:
                static(child, placed, rr.Asset3D(path=item.mesh_path, albedo_factor=grey))
            elif item.box_size is not None:
                half = 0.5 * np.array(item.box_size)
                static(child, placed, rr.Boxes3D(half_sizes=[half], colors=[grey]))
    pad = record.scenario.scene.pad
    static(f"world/robot/{TOOL_FRAME}/pad",
           rr.Cylinders3D(lengths=[pad.thickness_m], radii=[pad.radius_m],
                          centers=[[0.0, 0.0, -0.5 * pad.thickness_m]],
                          colors=[(76, 158, 92)]))


def _log_board(rr: Any, record: RunRecord, t: NDArray[np.float64], ink_rate_hz: float,
               columns: Any, static: Any) -> None:
    """The board (static pose and box) and the ink left on it (point snapshots)."""
    size = record.scenario.scene.board_size
    static("world/board",
           rr.Transform3D(translation=record.board_center, mat3x3=record.board_rotation),
           rr.Boxes3D(half_sizes=[[0.5 * size[0], 0.5 * size[1], 0.5 * size[2]]],
                      centers=[[0.0, 0.0, -0.5 * size[2]]], colors=[(245, 245, 245)],
                      fill_mode="solid"))
    ink = record.ink
    if ink is None:
        return
    snapshots = _sample(len(t), t, ink_rate_hz)
    positions, lengths = [], []
    cells = np.column_stack([ink.cells_xy, np.full(len(ink.cells_xy), 0.001)])
    for i in snapshots.tolist():
        alive = ink.remaining(float(t[i]))
        positions.append(cells[alive])
        lengths.append(int(np.count_nonzero(alive)))
    flat = np.concatenate(positions) if positions else np.zeros((0, 3))
    colour = np.tile((30, 46, 140), (len(flat), 1))
    columns("world/board/ink", snapshots,
            rr.Points3D.columns(positions=flat, radii=np.full(len(flat), 0.5 * ink.cell_m),
                                colors=colour).partition(lengths))
