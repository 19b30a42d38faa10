"""How fast a run's video renders: wall time, CPU time and frames per second.

Runs the default scenario in MuJoCo (or takes an existing run folder), then renders its video
with :func:`qpwipe.apps.render.video.render_video` ``--trials`` times and reports, per trial, the
wall time, the CPU time of this process (MuJoCo's offscreen rendering, Mesa's llvmpipe threads
included) and of the ffmpeg encoder, the frames per second, and the load average before the trial
(the machine is shared: the wall time follows the CPU the renderer gets, the CPU time does not). The
target is a wall time no longer than the run's simulated duration.

Usage::

    python benchmarks/video_render.py [--run DIR] [--trials 2] [--size 640x480] [--json PATH]

Prints the figures and writes them as JSON. It never asserts a timing.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path
from typing import Any


def trial(run_dir: Path, out: Path, size: tuple[int, int], fps: int) -> dict[str, Any]:
    """One rendering of ``run_dir``'s video into ``out``."""
    from qpwipe.apps.render.video import render_video

    load = os.getloadavg()[0]
    before = os.times()
    report = render_video(run_dir, out, fps=fps, size=size, progress=False)
    after = os.times()
    own = (after.user - before.user) + (after.system - before.system)
    encoder = ((after.children_user - before.children_user)
               + (after.children_system - before.children_system))
    return {
        "frames": report.frames, "sim_duration_s": round(report.sim_duration_s, 3),
        "wall_s": round(report.render_s, 3), "frames_per_s": round(report.frames_per_s, 1),
        "cpu_render_s": round(own, 3), "cpu_ffmpeg_s": round(encoder, 3),
        "cpu_ms_per_frame": round(1e3 * (own + encoder) / report.frames, 2),
        "gl": report.gl, "load_average_1min": round(load, 2),
        "faster_than_real_time": report.render_s <= report.sim_duration_s,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--run", default=None, help="an existing run folder (default: run the "
                                                    "default scenario first)")
    parser.add_argument("--trials", type=int, default=2)
    parser.add_argument("--size", default="640x480")
    parser.add_argument("--fps", type=int, default=30)
    parser.add_argument("--json", default=None, help="write the figures here")
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split("x"))
    with tempfile.TemporaryDirectory(prefix="qpwipe-video-bench-") as work:
        run_dir = Path(args.run) if args.run else Path(work) / "run"
        if args.run is None:
            from qpwipe.apps.wipe import run_wipe

            run_wipe(out_dir=run_dir, figures=False)
        results = [trial(run_dir, Path(work) / f"video{k}.mp4", (width, height), args.fps)
                   for k in range(max(1, args.trials))]
    for k, r in enumerate(results):
        print(f"trial {k}: {r['frames']} frames ({r['sim_duration_s']} s simulated) in "
              f"{r['wall_s']} s wall = {r['frames_per_s']} frames/s; CPU {r['cpu_render_s']} s "
              f"render + {r['cpu_ffmpeg_s']} s ffmpeg ({r['cpu_ms_per_frame']} ms/frame); "
              f"MUJOCO_GL={r['gl']}; load average {r['load_average_1min']}")
    if args.json:
        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({"size": [width, height], "fps": args.fps,
                                    "trials": results}, indent=2) + "\n")


if __name__ == "__main__":
    main()
