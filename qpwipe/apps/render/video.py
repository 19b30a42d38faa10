"""An mp4 of a finished run, rendered from its log (never inside the 1 kHz loop).

:func:`render_video` rebuilds the MuJoCo scene from the run's scenario and, for each video
frame, draws the arm at the logged ``q`` of that frame's simulated time, the ink left on the
board, the reference path and a text overlay
(:class:`qpwipe.apps.render.video_scene.FrameRenderer`).

Frame ``k`` shows simulated time ``t0 + k * speed / fps`` [s]. Frames go straight into an ffmpeg
process (the binary bundled with ``imageio-ffmpeg``, the ``video`` extra), H.264 in yuv420p
with the index at the front of the file (``+faststart``), which browsers play.

Headless OpenGL: EGL, then OSMesa (:mod:`qpwipe.apps.render.gl`). When this process cannot open the
platform any more (PyOpenGL already bound to another one) the video is rendered by a child
process, ``python -m qpwipe.apps.render.video``, with ``MUJOCO_GL`` set before ``mujoco`` is
imported.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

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
from qpwipe.apps.render.run_record import RunRecord, frame_indices, load_run
from qpwipe.apps.render.video_scene import CameraView, FrameRenderer

__all__ = ["CameraView", "VideoReport", "render_video"]
from qpwipe.errors import QpwipeValueError


@dataclass(frozen=True)
class VideoReport:
    """What :func:`render_video` made.

    Attributes:
        path: The mp4 file.
        frames: Number of frames.
        fps: Frames per second.
        speed: Simulated seconds per video second.
        width, height: Frame size [pixels].
        gl: The OpenGL platform used (``"egl"`` or ``"osmesa"``).
        render_s: Wall time of scene set-up, rendering and encoding [s].
        sim_duration_s: Simulated time the video covers [s].
        child_process: True when a child process rendered it.
    """

    path: str
    frames: int
    fps: int
    speed: float
    width: int
    height: int
    gl: str
    render_s: float
    sim_duration_s: float
    child_process: bool = False

    @property
    def frames_per_s(self) -> float:
        """Frames rendered and encoded per second of wall time."""
        return self.frames / self.render_s if self.render_s > 0.0 else math.inf

    def as_dict(self) -> dict[str, Any]:
        """The report as JSON-able data, with ``frames_per_s``."""
        data = asdict(self)
        data["frames_per_s"] = round(self.frames_per_s, 2)
        return data


def _progress_bar(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="video", disable=not enabled, leave=False)


def _encoder(path: Path, width: int, height: int, fps: int) -> Any:
    try:
        import imageio_ffmpeg
    except ImportError as exc:
        raise RenderError(
            "writing an mp4 needs imageio-ffmpeg: pip install 'qpwipe[video]'"
        ) from exc
    writer = imageio_ffmpeg.write_frames(
        str(path), (width, height), fps=fps, codec="libx264", pix_fmt_in="rgb24",
        pix_fmt_out="yuv420p", quality=None, macro_block_size=2, ffmpeg_log_level="error",
        # OpenGL rows run bottom-up: ffmpeg flips them, which saves a copy per frame here.
        output_params=["-vf", "vflip", "-preset", "veryfast", "-crf", "23",
                       "-movflags", "+faststart"],
    )
    writer.send(None)
    return writer


def _render_here(record: RunRecord, out_path: Path, platform: str, fps: int, speed: float,
                 size: tuple[int, int], camera: CameraView, progress: bool) -> VideoReport:
    """Render and encode in this process (raises GLUnavailable when the platform fails)."""
    start = time.perf_counter()
    context = open_context(platform, *size)
    renderer: FrameRenderer | None = None
    tmp: Path | None = None
    t = record.t
    indices = frame_indices(t, fps, speed)
    times = t[0] + np.arange(len(indices)) * (speed / fps)
    try:
        renderer = FrameRenderer(record, size, camera)
        out_path.parent.mkdir(parents=True, exist_ok=True)
        fd, name = tempfile.mkstemp(prefix=f".{out_path.name}.", suffix=".mp4",
                                    dir=out_path.parent)
        os.close(fd)
        tmp = Path(name)
        writer = _encoder(tmp, size[0], size[1], fps)
        bar = _progress_bar(len(indices), progress)
        try:
            for k, i in enumerate(indices.tolist()):
                writer.send(renderer.render(i, float(times[k]), speed))
                bar.update(1)
        finally:
            bar.close()
            writer.close()
        os.chmod(tmp, 0o644)
        os.replace(tmp, out_path)
        tmp = None
    except RenderError:  # GLUnavailable included: the caller tries the next platform
        raise
    except (OSError, RuntimeError, ValueError) as exc:
        raise RenderError(f"rendering {out_path} failed: {type(exc).__name__}: {exc}") from exc
    finally:
        if tmp is not None and tmp.exists():
            tmp.unlink()
        if renderer is not None:
            renderer.close()
        context.free()
    return VideoReport(str(out_path), len(indices), fps, speed, size[0], size[1], platform,
                       time.perf_counter() - start, float(times[-1] - times[0]))


def _render_in_child(record: RunRecord, out_path: Path, platform: str, fps: int, speed: float,
                     size: tuple[int, int], camera: CameraView, progress: bool) -> VideoReport:
    """Render in ``python -m qpwipe.apps.render.video`` with ``MUJOCO_GL=platform`` set first."""
    from qpwipe.apps.render.gl import child_environment

    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="qpwipe-video-") as work:
        work_dir = Path(work)
        run_dir = work_dir / "run"  # the record as it is, whatever folder it came from
        _write_record(record, run_dir)
        job: dict[str, Any] = {
            "run_dir": str(run_dir), "out_path": str(out_path), "platform": platform,
            "fps": fps, "speed": speed, "size": list(size), "camera": asdict(camera),
            "progress": progress, "result": str(work_dir / "result.json"),
        }
        job_path = work_dir / "job.json"
        job_path.write_text(json.dumps(job))
        proc = subprocess.run([sys.executable, "-m", "qpwipe.apps.render.video", str(job_path)],
                              env=child_environment(platform), stdin=subprocess.DEVNULL,
                              check=False)
        result_path = Path(job["result"])
        result = json.loads(result_path.read_text()) if result_path.is_file() else {}
    if "report" in result:
        data = result["report"]
        data.pop("frames_per_s", None)
        data["child_process"] = True
        data["render_s"] = time.perf_counter() - start
        return VideoReport(**data)
    if "gl_unavailable" in result:
        raise GLUnavailable(result["gl_unavailable"])
    raise RenderError(result.get("error") or
                      f"the rendering process (MUJOCO_GL={platform}) exited with {proc.returncode}")


def _write_record(record: RunRecord, folder: Path) -> None:
    from qpwipe.apps.scenario import scenario_to_toml

    folder.mkdir(parents=True)
    arrays = dict(record.arrays)
    arrays["board_center"] = record.board_center
    arrays["board_rotation"] = record.board_rotation
    if record.ink is not None:
        arrays["ink_cells_xy"] = record.ink.cells_xy
        arrays["ink_cell_m"] = np.array(record.ink.cell_m)
        arrays["ink_wiped_t"] = record.ink.wiped_t
    with open(folder / "log.npz", "wb") as fh:
        np.savez(fh, **arrays)  # type: ignore[arg-type]
    (folder / "scenario.toml").write_text(scenario_to_toml(record.scenario))


def render_video(
    source: RunRecord | str | Path,
    out_path: str | Path,
    fps: int = 30,
    speed: float = 1.0,
    size: tuple[int, int] = (640, 480),
    *,
    gl: str | None = None,
    camera: CameraView | None = None,
    progress: bool | None = None,
) -> VideoReport:
    """Render a run as an H.264 (yuv420p) mp4.

    Args:
        source: A run folder (``log.npz`` and ``scenario.toml``) or a :class:`RunRecord`
            (:func:`qpwipe.apps.render.run_record.record_from_arrays` builds one from arrays).
        out_path: The mp4 to write (written whole, then renamed into place).
        fps: Frames per second of the video.
        speed: Simulated seconds per video second (2: twice as fast as real time).
        size: ``(width, height)`` [pixels], even numbers.
        gl: ``"egl"`` or ``"osmesa"``; default: ``MUJOCO_GL`` if it names one, else EGL, then
            OSMesa.
        camera: Where the camera looks from (default :class:`CameraView`).
        progress: Show a progress bar with ETA on stderr (default: when stderr is a terminal).

    Returns:
        A :class:`VideoReport` (frames, wall time, the OpenGL platform used).

    Raises:
        QpwipeValueError: bad arguments or an unreadable run folder.
        RenderError: no headless OpenGL (the message names the missing library), no
            imageio-ffmpeg, or the rendering failed.
    """
    if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 240:
        raise QpwipeValueError(f"fps must be an integer in [1, 240], got {fps!r}")
    if not (isinstance(speed, int | float) and math.isfinite(speed) and speed > 0.0):
        raise QpwipeValueError(f"speed must be a number > 0, got {speed!r}")
    if (len(size) != 2 or not all(isinstance(v, int) and 16 <= v <= 4096 and v % 2 == 0
                                  for v in size)):
        raise QpwipeValueError(f"size must be (width, height), even integers in [16, 4096], "
                               f"got {size!r}")
    record = source if isinstance(source, RunRecord) else load_run(source)
    out = Path(out_path)
    view = camera if camera is not None else CameraView()
    show = sys.stderr.isatty() if progress is None else progress
    size = (int(size[0]), int(size[1]))
    errors: list[str] = []
    for platform in platforms(gl):
        if not library_found(platform):
            errors.append(f"MUJOCO_GL={platform}: {install_hint(platform)} not found")
            continue
        render = _render_here if usable_here(platform) else _render_in_child
        try:
            return render(record, out, platform, fps, float(speed), size, view, show)
        except GLUnavailable as exc:
            errors.append(str(exc))
    raise RenderError(missing_message(errors))


def _camera_from(data: dict[str, Any]) -> CameraView:
    lookat = data["lookat"]
    return CameraView((float(lookat[0]), float(lookat[1]), float(lookat[2])),
                      float(data["distance_m"]), float(data["azimuth_deg"]),
                      float(data["elevation_deg"]))


def _child_main(job_path: str) -> int:
    """Entry of the child process (``python -m qpwipe.apps.render.video JOB.json``)."""
    job = json.loads(Path(job_path).read_text())
    result: dict[str, Any]
    try:
        record = load_run(job["run_dir"])
        report = _render_here(record, Path(job["out_path"]), job["platform"], int(job["fps"]),
                              float(job["speed"]), (int(job["size"][0]), int(job["size"][1])),
                              _camera_from(job["camera"]),
                              bool(job["progress"]))
        result = {"report": report.as_dict()}
        code = 0
    except GLUnavailable as exc:
        result, code = {"gl_unavailable": str(exc)}, 3
    except Exception as exc:  # reported to the parent, which raises RenderError
        result, code = {"error": f"{type(exc).__name__}: {exc}"}, 1
    Path(job["result"]).write_text(json.dumps(result))
    return code


if __name__ == "__main__":
    raise SystemExit(_child_main(sys.argv[1]))
