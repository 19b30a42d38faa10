"""Several finished runs in one mp4, side by side, on one clock of simulated time.

Each panel is one run drawn by :class:`~qpwipe.apps.render.video_scene.FrameRenderer` (the
arm at its logged ``q``, the ink, the reference path, the overlay), with a caption and, by
default, the tool's actual path so far as a green line: the stiffness study's video shows the
impedance controller's spiral against the QP controller's circle this way
(:mod:`qpwipe.apps.study.stiffness_video`). Frame ``k`` shows simulated time
``k * speed / fps`` [s] after each run's first cycle; a run that ended earlier stays on its
last cycle. The panels share one headless OpenGL context, each with its own offscreen buffer;
the frame goes to the same H.264 encoder as a single run's video
(:mod:`qpwipe.apps.render.video`).
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from qpwipe.apps.progress import progress_bar
from qpwipe.apps.render.gl import (
    GLUnavailable,
    RenderError,
    install_hint,
    library_found,
    missing_message,
    open_context,
    platforms,
    usable_here,
)
from qpwipe.apps.render.run_record import RunRecord
from qpwipe.apps.render.video import VideoReport, _encoder
from qpwipe.apps.render.video_scene import CameraView, FrameRenderer
from qpwipe.errors import QpwipeValueError


def panel_indices(records: Sequence[RunRecord], fps: int, speed: float
                  ) -> tuple[np.ndarray, list[np.ndarray]]:
    """The video's frame times [s after each run's start] and, per run, the logged cycle
    each frame shows (the last one at or before that time)."""
    duration = max(r.duration_s for r in records)
    n_frames = math.floor(duration * fps / speed + 1e-9) + 1
    times = np.arange(n_frames) * (speed / fps)
    indices = []
    for r in records:
        t = r.t - r.t[0]
        index = np.searchsorted(t, times + 1e-9, side="right") - 1
        indices.append(np.clip(index, 0, len(t) - 1).astype(np.int64))
    return times, indices


def render_side_by_side(
    records: Sequence[RunRecord],
    titles: Sequence[str],
    out_path: str | Path,
    fps: int = 30,
    speed: float = 1.0,
    panel_size: tuple[int, int] = (640, 480),
    *,
    gl: str | None = None,
    camera: CameraView | None = None,
    trail: bool = True,
    progress: bool = False,
) -> VideoReport:
    """Render ``records`` side by side (left to right) as one H.264 (yuv420p) mp4.

    Args:
        records: The runs (2 to 4).
        titles: One caption per run.
        out_path: The mp4 (written whole, then renamed into place).
        fps: Frames per second.
        speed: Simulated seconds per video second.
        panel_size: ``(width, height)`` of each panel [pixels], even numbers.
        gl: ``"egl"`` or ``"osmesa"`` (default: ``MUJOCO_GL``, else EGL, then OSMesa).
        camera: The view of every panel (default :class:`CameraView`).
        trail: Draw each tool's actual path so far.
        progress: Show a progress bar with ETA on stderr.

    Returns:
        A :class:`~qpwipe.apps.render.video.VideoReport` (``width`` is the whole frame's).

    Raises:
        QpwipeValueError: bad arguments.
        RenderError: no headless OpenGL usable in this process (the message names the
            missing library), no imageio-ffmpeg, or the rendering failed.
    """
    if not 2 <= len(records) <= 4 or len(titles) != len(records):
        raise QpwipeValueError(f"side by side takes 2 to 4 runs with one title each, got "
                               f"{len(records)} runs and {len(titles)} titles")
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 240:
        raise QpwipeValueError(f"fps must be an integer in [1, 240], got {fps!r}")
    if not (isinstance(speed, int | float) and math.isfinite(speed) and speed > 0.0):
        raise QpwipeValueError(f"speed must be a number > 0, got {speed!r}")
    if (len(panel_size) != 2 or not all(isinstance(v, int) and 16 <= v <= 2048 and v % 2 == 0
                                        for v in panel_size)):
        raise QpwipeValueError(f"panel_size must be even integers in [16, 2048], "
                               f"got {panel_size!r}")
    errors: list[str] = []
    for platform in platforms(gl):
        if not library_found(platform):
            errors.append(f"MUJOCO_GL={platform}: {install_hint(platform)} not found")
            continue
        if not usable_here(platform):
            errors.append(f"MUJOCO_GL={platform}: this process already loaded PyOpenGL for "
                          "another platform")
            continue
        try:
            return _render(records, titles, Path(out_path), platform, fps, float(speed),
                           panel_size, camera or CameraView(), trail, progress)
        except GLUnavailable as exc:
            errors.append(str(exc))
    raise RenderError(missing_message(errors))


def _render(records: Sequence[RunRecord], titles: Sequence[str], out_path: Path,
            platform: str, fps: int, speed: float, panel_size: tuple[int, int],
            camera: CameraView, trail: bool, progress: bool) -> VideoReport:
    start = time.perf_counter()
    width, height = panel_size
    context = open_context(platform, width, height)
    renderers: list[FrameRenderer] = []
    tmp: Path | None = None
    times, indices = panel_indices(records, fps, speed)
    frame = np.empty((height, width * len(records), 3), dtype=np.uint8)
    try:
        renderers = [FrameRenderer(r, panel_size, camera, title=title, trail=trail)
                     for r, title in zip(records, titles, strict=True)]
        out_path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".mp4",
                                    dir=out_path.parent)
        os.close(fd)
        tmp = Path(name)
        writer = _encoder(tmp, frame.shape[1], height, fps)
        bar = progress_bar(len(times), progress, "side by side")
        try:
            for k in range(len(times)):
                for p, renderer in enumerate(renderers):
                    i = int(indices[p][k])
                    t_s = float(min(times[k], records[p].duration_s) + records[p].t[0])
                    frame[:, p * width:(p + 1) * width] = renderer.render(i, t_s, speed)
                writer.send(frame)
                bar.update(1)
        finally:
            bar.close()
            writer.close()
        os.chmod(tmp, 0o644)
        os.replace(tmp, out_path)
        tmp = None
    except RenderError:
        raise
    except (OSError, RuntimeError, ValueError) as exc:
        raise RenderError(f"rendering {out_path} failed: {type(exc).__name__}: {exc}") from exc
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
        for renderer in renderers:
            renderer.close()
        context.free()
    return VideoReport(str(out_path), len(times), fps, speed, frame.shape[1], height, platform,
                       time.perf_counter() - start, float(times[-1]))
