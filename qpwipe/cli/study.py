"""``qpwipe study``: the command line of :mod:`qpwipe.apps.study` (argument parsing and
printing)."""

from __future__ import annotations

import argparse
import datetime as _dt
import math
import sys
from pathlib import Path

from qpwipe.apps.study.folder import replot
from qpwipe.apps.study.run import run_study
from qpwipe.apps.study.specs import NOMINAL_FRICTION, STUDY_ROBOT
from qpwipe.apps.study.sweeps import SEED_STIFFNESSES, SWEEPS, stiffness_specs, sweep_specs
from qpwipe.apps.study.tables import format_table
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


def build_parser() -> argparse.ArgumentParser:
    """The ``qpwipe study`` argument parser (subcommands ``stiffness`` and ``sweep``)."""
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
    common(st)
    sw = sub.add_parser("sweep", help="friction, mass and speed sweeps, QP and impedance")
    sw.add_argument("--what", choices=[*SWEEPS, "all"], default="all")
    common(sw)
    rp = sub.add_parser("replot", help="redraw the figures of a study folder from its traces")
    rp.add_argument("folder")
    return parser


def main(argv: list[str] | None = None) -> int:
    """``qpwipe study stiffness|sweep|replot ...``; returns 0 when every run produced a result (a
    faulted run is a result), 1 when a run failed, 130 on Ctrl-C."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    if args.study == "replot":
        for path in replot(args.folder):
            print(path)
        return 0
    if args.study == "stiffness":
        specs = stiffness_specs(args.values, args.friction, args.laps, args.lap_duration,
                                robot=args.robot)
    else:
        specs = sweep_specs(args.what, args.laps, args.lap_duration, robot=args.robot)
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = Path(args.out) if args.out is not None else Path("runs") / f"study-{args.study}-{stamp}"
    stream = None if args.quiet else sys.stderr
    if stream is not None:
        print(f"qpwipe study {args.study} -> {out}", file=stream)
    info = {"command": "qpwipe study " + " ".join(
        list(sys.argv[1:] if argv is None else argv))}
    try:
        result = run_study(args.study, specs, out, args.jobs, stream, not args.no_figures, info)
    except KeyboardInterrupt:
        print(f"interrupted; the table of the finished runs is in {out}", file=sys.stderr)
        return 130
    print(format_table(result.rows))
    print(f"table: {(out / 'table.md').resolve()}  ({result.wall_time_s:.1f} s)")
    return 1 if any(o.status.startswith(("failed", "not run")) for o in result.outcomes) else 0



if __name__ == "__main__":
    raise SystemExit(main())
