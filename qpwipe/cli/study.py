"""``qpwipe study``: the command line of :mod:`qpwipe.apps.study` (argument parsing and
printing)."""

from __future__ import annotations

import argparse
import dataclasses
import datetime as _dt
import math
import sys
from pathlib import Path

from qpwipe.apps.progress import progress_enabled
from qpwipe.apps.study.folder import replot
from qpwipe.apps.study.robustness.grid import BUILTIN_GRIDS
from qpwipe.apps.study.run import run_study
from qpwipe.apps.study.specs import NOMINAL_FRICTION, STUDY_ROBOT, RunOutcome
from qpwipe.apps.study.sweeps import SEED_STIFFNESSES, stiffness_specs
from qpwipe.apps.study.tables import format_table
from qpwipe.errors import QpwipeError, QpwipeValueError
from qpwipe.robot.description import ROBOT_NAMES


def _positive(text: str) -> float:
    value = float(text)
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text!r}")
    return value


def _count(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}")
    return value


def _size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}") from exc
    if not all(16 <= v <= 2048 and v % 2 == 0 for v in (width, height)):
        raise argparse.ArgumentTypeError(f"size must be even numbers in [16, 2048], "
                                         f"got {text!r}")
    return width, height


def build_parser() -> argparse.ArgumentParser:
    """The ``qpwipe study`` argument parser (subcommands ``stiffness``, ``robustness``,
    ``replot``, and ``sweep``, which says where the sweeps went)."""
    parser = argparse.ArgumentParser(
        prog="qpwipe study",
        description="Compare the QP controller with the seed's impedance controller.")
    sub = parser.add_subparsers(dest="study", required=True)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--laps", type=_count, default=2, help="laps of the circle (default 2)")
        p.add_argument("--lap-duration", type=_positive, default=None, metavar="S",
                       help="time per lap [s] at normal speed (default: the scenario's, 5 s)")
        p.add_argument("--out", default=None, help="output folder (default runs/study-...)")
        p.add_argument("--jobs", type=_count, default=None,
                       help="worker processes (default: every core)")
        p.add_argument("--no-figures", action="store_true", help="write no PNG figures")
        p.add_argument("--quiet", action="store_true", help="no progress lines")
        p.add_argument("--robot", choices=list(ROBOT_NAMES), default=STUDY_ROBOT,
                       help=f"the arm (default {STUDY_ROBOT}: the seed's robot, which the "
                            "stiffness study reproduces)")

    st = sub.add_parser("stiffness", help="the seed's stiffness study (its section 2.2)")
    st.add_argument("--values", type=_positive, nargs="+", default=list(SEED_STIFFNESSES),
                    metavar="K", help="translational stiffnesses [N/m] (default 230 250 270)")
    st.add_argument("--friction", type=_positive, default=NOMINAL_FRICTION,
                    help="board friction coefficient, > 0 (default 0.5)")
    st.add_argument("--no-video", action="store_true",
                    help="no side_by_side.mp4 (the impedance run at the middle K and the QP "
                         "run, rendered from their traces after the runs)")
    st.add_argument("--video-speed", type=_positive, default=1.0, metavar="X",
                    help="simulated seconds per video second (default 1)")
    st.add_argument("--video-size", type=_size, default=(640, 480), metavar="WxH",
                    help="size of each of the two panels (default 640x480)")
    common(st)
    rb = sub.add_parser(
        "robustness", help="a grid of scenarios on Dask, held to the targets (docs/robustness.md)",
        description="Run a grid of scenarios (--grid) for each controller on Dask (a local "
                    "cluster, or --scheduler) and write the pass/fail table and the figure.")
    rb.add_argument("--grid", default="default", metavar="FILE.toml",
                    help="the grid: a TOML file or a built-in grid "
                         f"({', '.join(BUILTIN_GRIDS)}; default: default)")
    rb.add_argument("--robot", choices=list(ROBOT_NAMES), default=None,
                    help="the arm of every row (default: the grid's [base], else the "
                         "scenario's default)")
    rb.add_argument("--print-grid", action="store_true",
                    help="print the grid file (the default grid unless --grid) and exit")
    rb.add_argument("--out", default=None, help="output folder (default runs/robustness-...)")
    rb.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="an existing Dask cluster's scheduler (tcp://host:port); its workers "
                         "need qpwipe installed (default: a local cluster on this machine)")
    rb.add_argument("--workers", type=_count, default=None, metavar="N",
                    help="worker processes of the local cluster, one thread each (default: "
                         "one per core)")
    rb.add_argument("--in-process", action="store_true",
                    help="run the rows one after the other in this process, without Dask")
    rb.add_argument("--controller", choices=["qp", "impedance", "both"], default="both",
                    help="the controllers to run every row with (default both)")
    rb.add_argument("--row-files", action="store_true",
                    help="each worker writes its row's log and figures into DIR/rows/<row-id>/")
    rb.add_argument("--resume", action="store_true",
                    help="reuse the finished rows already in --out (same scenario)")
    rb.add_argument("--timeout", type=_positive, default=None, metavar="S",
                    help="give up after S seconds of wall time (finished rows are kept)")
    rb.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    rb.add_argument("--quiet", action="store_true", help="no progress lines")
    sub.add_parser("sweep", help="moved: qpwipe study robustness --grid sweep")
    rp = sub.add_parser("replot", help="redraw the figures of a study folder from its traces")
    rp.add_argument("folder")
    rp.add_argument("--video", action="store_true",
                    help="also render side_by_side.mp4 again (a stiffness study's folder)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``qpwipe study stiffness|robustness|replot ...``; returns 0 when every run produced a
    result (a faulted run, or a row that misses its targets, is a result), 1 when a run failed,
    2 for bad arguments or a bad grid, 3 when only the stiffness study's video failed, 130 on
    Ctrl-C. Progress bars (with an ETA) go to stderr when it is a terminal, or when
    ``QPWIPE_PROGRESS=1``."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["sweep"]:  # whatever its old options
        print("qpwipe study sweep: the friction, mass and speed sweeps are a grid of the "
              "robustness study: run `qpwipe study robustness --grid sweep` (see the grid with "
              "`qpwipe study robustness --grid sweep --print-grid`, and docs/robustness.md)",
              file=sys.stderr)
        return 2
    args = build_parser().parse_args(argv)
    if args.study == "replot":
        for path in replot(args.folder, progress=progress_enabled()):
            print(path)
        if args.video:
            from qpwipe.apps.study.folder import load_outcomes

            return _video(Path(args.folder), load_outcomes(args.folder), 1.0, (640, 480),
                          progress_enabled())
        return 0
    if args.study == "robustness":
        return _robustness(args, argv)
    specs = stiffness_specs(args.values, args.friction, args.laps, args.lap_duration,
                            robot=args.robot)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out is not None else Path("runs") / f"study-{args.study}-{stamp}"
    stream = None if args.quiet else sys.stderr
    if stream is not None:
        print(f"qpwipe study {args.study} -> {out}", file=stream)
    info = {"command": "qpwipe study " + " ".join(argv)}
    try:
        result = run_study(args.study, specs, out, args.jobs, stream, not args.no_figures, info)
    except KeyboardInterrupt:
        print(f"interrupted; the table of the finished runs is in {out}", file=sys.stderr)
        return 130
    print(format_table(result.rows))
    print(f"table: {(out / 'table.md').resolve()}  ({result.wall_time_s:.1f} s)")
    failed = any(o.status.startswith(("failed", "not run")) for o in result.outcomes)
    video_code = 0
    if args.study == "stiffness" and not args.no_video:
        video_code = _video(out, result.outcomes, args.video_speed, args.video_size,
                            stream is not None and progress_enabled())
    return 1 if failed else video_code


def _video(out: Path, outcomes: list[RunOutcome], speed: float, size: tuple[int, int],
           progress: bool) -> int:
    """Render the stiffness study's side-by-side video; 0 when written, 3 when not."""
    from qpwipe.apps.study.stiffness_video import write_stiffness_video

    report = write_stiffness_video(out, outcomes, speed=speed, panel_size=size,
                                   progress=progress)
    if "error" in report:
        print(f"qpwipe study: side-by-side video not written: {report['error']}",
              file=sys.stderr)
        return 3
    print(f"video: {report['path']} ({' | '.join(report['runs'])}, {report['frames']} frames "
          f"{report['width']}x{report['height']}, {report['sim_duration_s']:.1f} s simulated, "
          f"rendered in {report['render_s']:.1f} s, MUJOCO_GL={report['gl']})")
    return 0


def _robustness(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpwipe study robustness``: print the grid, or run it and print the tables."""
    from qpwipe.apps.study.robustness.grid import builtin_grid_text, grid_rows, load_grid
    from qpwipe.apps.study.robustness.run import CONTROLLERS, run_robustness
    from qpwipe.apps.study.robustness.table import format_table

    try:
        if args.print_grid:
            path = Path(args.grid)
            sys.stdout.write(path.read_text() if path.is_file() else builtin_grid_text(args.grid))
            return 0
        grid = load_grid(args.grid)
        if args.robot is not None:
            grid = dataclasses.replace(
                grid, base_settings={**grid.base_settings, "robot.model": args.robot})
        grid_rows(grid, refusals=False)  # every row's values, checked before anything starts
        if args.scheduler is not None and (args.workers is not None or args.in_process):
            raise QpwipeValueError("--scheduler runs on that cluster's workers: it takes "
                                   "neither --workers nor --in-process")
    except QpwipeError as exc:
        print(f"qpwipe study robustness: error: {exc}", file=sys.stderr)
        return 2
    controllers = CONTROLLERS if args.controller == "both" else (args.controller,)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out is not None else Path("runs") / f"robustness-{stamp}"
    stream = None if args.quiet else sys.stderr
    if stream is not None:
        print(f"qpwipe study robustness ({grid.source}) -> {out}", file=stream)
    try:
        result = run_robustness(
            grid, out, controllers, scheduler=args.scheduler, workers=args.workers,
            in_process=args.in_process, row_files=args.row_files,
            figures=not args.no_figures, resume=args.resume, progress=stream,
            info={"command": "qpwipe study " + " ".join(argv)}, timeout_s=args.timeout)
    except KeyboardInterrupt:
        print(f"interrupted; the finished rows are in {out} (--resume goes on)",
              file=sys.stderr)
        return 130
    except QpwipeError as exc:
        print(f"qpwipe study robustness: error: {exc}; the finished rows are in {out}",
              file=sys.stderr)
        return 1
    for c in controllers:
        n = result.counts[c]
        print(f"\n## {c}: {n['passed']} of {n['total']} rows pass\n")
        print(format_table(grid, result.rows, c))
    print(f"\ntable: {(out / 'table.md').resolve()}  ({result.wall_time_s:.1f} s, "
          f"{result.cluster})")
    if result.figure is not None:
        print(f"figure: {result.figure.resolve()}")
    lost = [r for r in result.rows if r["status"].startswith(("failed", "not run"))]
    return 1 if lost else 0


if __name__ == "__main__":
    raise SystemExit(main())
