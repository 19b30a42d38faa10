"""``qpwipe replay DIR``: render an existing run folder as a video and/or a Rerun recording."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from qpwipe.errors import QpwipeError


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}") from exc
    return width, height


def build_parser() -> argparse.ArgumentParser:
    """The ``qpwipe replay`` argument parser."""
    parser = argparse.ArgumentParser(
        prog="qpwipe replay",
        description="Render a run folder written by `qpwipe wipe` (a simulated or a robot "
                    "run: the logged joint states drive the model). Without --video or "
                    "--rerun, writes DIR/run.mp4.")
    parser.add_argument("run_dir", help="the run folder (log.npz, scenario.toml)")
    parser.add_argument("--video", nargs="?", const="", default=None, metavar="FILE",
                        help="write an mp4 (default FILE: DIR/run.mp4)")
    parser.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE",
                        help="write a Rerun recording (default FILE: DIR/run.rrd; needs "
                             "pip install 'qpwipe[viz]')")
    parser.add_argument("--fps", type=int, default=30, help="video frames per second")
    parser.add_argument("--speed", type=float, default=1.0,
                        help="simulated seconds per video second")
    parser.add_argument("--size", type=_size, default=(640, 480), metavar="WxH",
                        help="video size in pixels (default 640x480)")
    parser.add_argument("--gl", choices=["egl", "osmesa"], default=None,
                        help="headless OpenGL platform (default: EGL, then OSMesa)")
    return parser


def main(argv: list[str]) -> int:
    """Run ``qpwipe replay``; 0 on success, 2 on a bad folder or argument, 3 on a failed
    render."""
    args = build_parser().parse_args(argv)
    from qpwipe.apps.render.gl import RenderError
    from qpwipe.apps.render.replay import replay

    run_dir = Path(args.run_dir)
    video, rerun = args.video, args.rerun
    if video is None and rerun is None:
        video = ""
    video_path = None if video is None else Path(video) if video else run_dir / "run.mp4"
    rerun_path = None if rerun is None else Path(rerun) if rerun else run_dir / "run.rrd"
    try:
        result = replay(run_dir, video_path, rerun_path, fps=args.fps, speed=args.speed,
                        size=args.size, gl=args.gl)
    except RenderError as exc:
        print(f"qpwipe replay: error: {exc}", file=sys.stderr)
        return 3
    except QpwipeError as exc:
        print(f"qpwipe replay: error: {exc}", file=sys.stderr)
        return 2
    if result.video is not None:
        v = result.video
        print(f"video: {v.path}  {v.frames} frames {v.width}x{v.height} at {v.fps} fps, "
              f"{v.sim_duration_s:.2f} s simulated, rendered in {v.render_s:.2f} s "
              f"({v.frames_per_s:.1f} frames/s, MUJOCO_GL={v.gl})")
    if result.rerun is not None:
        r = result.rerun
        print(f"rerun: {r.path}  {len(r.entities)} entities, {r.cycles} cycles, "
              f"written in {r.write_s:.2f} s")
    return 0
