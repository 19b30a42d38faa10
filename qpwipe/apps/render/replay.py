"""Render a finished run folder: its mp4 video and its Rerun recording.

:func:`replay` serves ``qpwipe replay DIR``; :func:`render_outputs` serves ``qpwipe wipe`` after
a run (``[output] video`` / ``rerun``), catching each output's failure so that a run whose log,
metrics and figures are written is never lost to a renderer: the error is returned instead.
Both work from the run folder alone, so a robot run (no simulator, no ink) renders too: its
logged joint states drive the model.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from qpwipe.errors import QpwipeError

if TYPE_CHECKING:
    from qpwipe.apps.render.rerun_export import RerunReport
    from qpwipe.apps.render.video import VideoReport
    from qpwipe.apps.scenario import OutputConfig


@dataclass(frozen=True)
class ReplayResult:
    """What :func:`replay` wrote (None: not asked for)."""

    video: VideoReport | None
    rerun: RerunReport | None


def replay(
    run_dir: str | Path,
    video: str | Path | None = None,
    rerun: str | Path | None = None,
    *,
    fps: int = 30,
    speed: float = 1.0,
    size: tuple[int, int] = (640, 480),
    gl: str | None = None,
    progress: bool | None = None,
) -> ReplayResult:
    """Render the run in ``run_dir`` as an mp4 (``video``) and/or a Rerun file (``rerun``).

    Args:
        run_dir: A folder written by ``qpwipe wipe`` (``log.npz``, ``scenario.toml``).
        video: The mp4 to write (None: none).
        rerun: The ``.rrd`` to write (None: none).
        fps, speed, size, gl, progress: See :func:`qpwipe.apps.render.video.render_video`.

    Raises:
        QpwipeValueError: the folder is not a readable run.
        RenderError: a renderer failed (the message names the missing piece).
    """
    from qpwipe.apps.render.run_record import load_run

    record = load_run(run_dir)
    video_report = rerun_report = None
    if video is not None:
        from qpwipe.apps.render.video import render_video

        video_report = render_video(record, video, fps, speed, size, gl=gl, progress=progress)
    if rerun is not None:
        from qpwipe.apps.render.rerun_export import write_rerun

        rerun_report = write_rerun(record, rerun)
    return ReplayResult(video_report, rerun_report)


def output_path(run_dir: Path, name: str) -> Path:
    """``name`` as a path: absolute as given, else inside ``run_dir``."""
    path = Path(name)
    return path if path.is_absolute() else run_dir / path


def render_outputs(run_dir: str | Path, output: OutputConfig) -> dict[str, Any]:
    """Write the outputs ``output`` asks for into ``run_dir``; never raises for a render error.

    Returns:
        ``{"video": ..., "rerun": ...}`` for the outputs asked for: each the report as a dict
        (the path, the frames, the wall time, the OpenGL platform...) or ``{"error": text}``.
    """
    from qpwipe.apps.render.run_record import load_run

    folder = Path(run_dir)
    results: dict[str, Any] = {}
    try:
        record = load_run(folder)
    except QpwipeError as exc:
        error = {"error": str(exc)}
        return {k: error for k in ("video", "rerun") if getattr(output, k)}
    if output.video:
        from qpwipe.apps.render.video import render_video

        try:
            report = render_video(record, output_path(folder, output.video_file),
                                  output.video_fps, output.video_speed, output.video_size)
            results["video"] = report.as_dict()
        except (QpwipeError, OSError) as exc:
            results["video"] = {"error": f"{type(exc).__name__}: {exc}"}
    if output.rerun:
        from qpwipe.apps.render.rerun_export import write_rerun

        try:
            rr_report = write_rerun(record, output_path(folder, output.rerun_file))
            results["rerun"] = {"path": rr_report.path, "write_s": round(rr_report.write_s, 3),
                                "entities": len(rr_report.entities)}
        except (QpwipeError, OSError) as exc:
            results["rerun"] = {"error": f"{type(exc).__name__}: {exc}"}
    return results
