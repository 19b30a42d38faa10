"""The ``qpwipe`` command: ``wipe``, ``replay``, ``stub``, ``bench``, ``study``.

Exit status of ``qpwipe wipe``: 0 when the task completed; 1 when it did not (a fault, a robot
lost during the run, an output that could not be written); 2 when it was refused before
anything moved: bad input (the scenario, the arguments, an ``--out`` that cannot be written),
a ``--view`` that cannot open here, or a robot that is not there or not the one named (no
answer to libfranka's handshake, another robot's model); 3 when the task completed and only
the rendering after it failed; 130 after SIGINT (Ctrl-C) and 143 after SIGTERM (128 + the
signal's number, as a shell reports a process the signal ended), whenever it came: the loop
stops the robot with the hold first.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import signal
import sys
from pathlib import Path
from types import FrameType
from typing import Any

from qpwipe.errors import BackendError, ConfigError, OutputError, QpwipeError, QpwipeValueError

EXIT_COMPLETED = 0
EXIT_NOT_COMPLETED = 1
EXIT_BAD_INPUT = 2
EXIT_RENDER_FAILED = 3
EXIT_SIGINT = 128 + signal.SIGINT
EXIT_SIGTERM = 128 + signal.SIGTERM


class Terminated(BaseException):
    """SIGTERM outside the control loop (which stops on it by itself): raised by the handler
    :func:`terminate_as_exception` installs, so that ``finally`` blocks still run."""


def terminate_as_exception() -> Any:
    """Make SIGTERM raise :class:`Terminated` (main thread only); returns the old handler."""

    def on_term(signum: int, frame: FrameType | None) -> None:
        raise Terminated(f"signal {signum} (SIGTERM)")

    try:
        return signal.signal(signal.SIGTERM, on_term)
    except ValueError:  # not the main thread
        return None


def _default_out() -> Path:
    return Path("runs") / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")


def _error(text: str) -> None:
    print(f"qpwipe wipe: error: {text}", file=sys.stderr)


def _view_possible(mode: str) -> bool:
    """True when the ``--view`` mode can open here; else prints what is missing."""
    from qpwipe.apps.render.live import ViewUnavailable, choose_mode

    try:
        choose_mode(mode)
    except ViewUnavailable as exc:
        _error(f"{exc}; nothing has moved")
        return False
    return True


def _open_view(args: argparse.Namespace, scenario: Any) -> Any:
    """The live view ``--view`` asks for, opened before the run; None (after printing why)
    when it cannot open here."""
    from qpwipe.apps.render.live import LiveView, ViewUnavailable

    view = LiveView(args.view, port=args.view_port)
    try:
        view.open(scenario)
    except ViewUnavailable as exc:
        _error(f"{exc}; nothing has moved")
        return None
    if view.mode == "web":
        print(f"live view: {view.url} (127.0.0.1 only; MUJOCO_GL={view.gl_used})")
    else:
        print("live view: MuJoCo's passive viewer")
    return view


def _wipe(args: argparse.Namespace) -> int:
    from qpwipe.apps.scenario import Scenario, load_scenario, scenario_to_toml

    if args.print_config:
        sys.stdout.write(scenario_to_toml(Scenario()))
        return EXIT_COMPLETED
    scenario = load_scenario(args.config)
    run_values: dict[str, object] = {}
    if args.backend is not None:
        run_values["backend"] = args.backend
    if args.robot_ip is not None:
        run_values["robot_ip"] = args.robot_ip
    if args.controller is not None:
        run_values["controller"] = args.controller
    if args.wait is not None:
        run_values["wait"] = args.wait
    if run_values:
        scenario = scenario.replace("run", **run_values)
    if args.robot is not None:
        scenario = scenario.replace("robot", model=args.robot)
    if args.stiffness is not None:
        scenario = scenario.replace("impedance", translational_stiffness=args.stiffness)
    if args.laps is not None:
        scenario = scenario.replace("task", laps=args.laps)
    if args.pattern is not None:
        scenario = scenario.replace("task", pattern=args.pattern)
    output_values: dict[str, object] = {}
    if args.video is not None:
        output_values["video"] = True
        if args.video:  # a path given here is the shell's, not the run folder's
            output_values["video_file"] = str(Path(args.video).resolve())
    if args.no_video:
        output_values["video"] = False
    if args.video_speed is not None:
        output_values["video_speed"] = args.video_speed
    if args.rerun is not None:
        output_values["rerun"] = True
        if args.rerun:
            output_values["rerun_file"] = str(Path(args.rerun).resolve())
    if output_values:
        scenario = scenario.replace("output", **output_values)
    from qpwipe.apps.files import prepare_output_folder
    from qpwipe.apps.wipe.job import run_wipe
    from qpwipe.apps.wipe.metrics import format_summary
    from qpwipe.realtime.report import report_from

    if args.view is not None and not _view_possible(args.view):
        return EXIT_BAD_INPUT
    out = Path(args.out) if args.out is not None else _default_out()
    prepare_output_folder(out)  # an OutputError here is bad input: nothing has moved
    view = _open_view(args, scenario) if args.view is not None else None
    if args.view is not None and view is None:
        return EXIT_BAD_INPUT
    print(f"qpwipe wipe: robot={scenario.robot.model} controller={scenario.run.controller} "
          f"backend={scenario.run.backend} realtime={args.realtime} -> {out}")
    try:
        result = run_wipe(scenario, out_dir=out, realtime=args.realtime, progress=print,
                          figures=not args.no_figures, view=view)
    except KeyboardInterrupt:
        print(f"interrupted (SIGINT); what ran is in {out}", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print(f"terminated (SIGTERM); what ran is in {out}", file=sys.stderr)
        return EXIT_SIGTERM
    except OutputError as exc:
        _error(str(exc))
        return EXIT_BAD_INPUT
    except BackendError as exc:
        stopped = report_from(exc)
        if stopped is None:  # the loop never ran: refused before anything moved
            _error(str(exc))
            return EXIT_BAD_INPUT
        _error(f"the run stopped: {exc}")
        if stopped.stop_signal is not None:
            return 128 + int(stopped.stop_signal)  # a signal came first; the robot then failed
        return EXIT_NOT_COMPLETED
    finally:
        if view is not None:
            view.close()
    print(format_summary(result.metrics))
    for failure in result.output_errors:
        _error(f"not written: {failure}")
    render_failed = False
    for name, outcome in result.metrics.get("render", {}).items():
        if "error" in outcome:
            render_failed = True
            print(f"qpwipe wipe: {name} failed (the run's other files are written): "
                  f"{outcome['error']}", file=sys.stderr)
        elif name == "video":
            print(f"video: {outcome['path']} ({outcome['frames']} frames, rendered in "
                  f"{outcome['render_s']:.1f} s, {outcome['frames_per_s']:.1f} frames/s, "
                  f"MUJOCO_GL={outcome['gl']})")
        else:
            print(f"{name}: {outcome['path']}")
    print(f"output: {out.resolve()}")
    report = result.loop_report
    if report is not None and report.stop_signal is not None:
        return 128 + int(report.stop_signal)
    if result.output_errors or not result.metrics.get("completed"):
        return EXIT_NOT_COMPLETED
    return EXIT_RENDER_FAILED if render_failed else EXIT_COMPLETED


def _stub(argv: list[str]) -> int:
    from qpwipe.cli.stub import main as stub_main

    return stub_main(argv)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpwipe`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "bench":
        from qpwipe.cli.bench import main as bench_main

        return bench_main(argv[1:])
    if argv and argv[0] == "study":
        from qpwipe.cli.study import main as study_main

        return study_main(argv[1:])
    if argv and argv[0] == "replay":
        from qpwipe.cli.replay import main as replay_main

        return replay_main(argv[1:])
    if argv and argv[0] == "stub":
        try:
            return _stub(argv[1:])
        except QpwipeError as exc:
            print(f"qpwipe stub: error: {exc}", file=sys.stderr)
            return 2
    from qpwipe.realtime.config import WAIT_MODES
    from qpwipe.robot.description import ROBOT_NAMES

    parser = argparse.ArgumentParser(prog="qpwipe", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    wipe = sub.add_parser("wipe", help="run the whiteboard-wiping task")
    wipe.add_argument("--backend", choices=["sim", "franka"], default=None)
    wipe.add_argument("--robot", choices=list(ROBOT_NAMES), default=None,
                      help="the arm, for the controller, the simulation and the robot check "
                           "(default: the scenario's [robot] model, fr3)")
    wipe.add_argument("--robot-ip", default=None, help="robot (or qpwipe stub) address")
    wipe.add_argument("--config", default=None, help="scenario TOML file")
    wipe.add_argument("--out", default=None, help="output folder (default runs/<timestamp>)")
    wipe.add_argument("--realtime", action="store_true", help="pace the simulation at 1 kHz")
    wipe.add_argument("--wait", choices=list(WAIT_MODES), default=None,
                      help="how the loop waits for each tick: short sleeps, spun whole "
                           "for a while (2 s, doubling) after a sleep woke late (adaptive, "
                           "the default); short sleeps (pieces); one sleep; or spin (lowest "
                           "latency, costs a core)")
    wipe.add_argument("--print-config", action="store_true", help="print the default scenario")
    wipe.add_argument("--controller", choices=["qp", "impedance"], default=None)
    wipe.add_argument("--stiffness", type=float, default=None,
                      help="impedance controller's translational stiffness [N/m]")
    wipe.add_argument("--laps", type=int, default=None)
    wipe.add_argument("--pattern", choices=["circle", "raster", "spiral"], default=None,
                      help="the seed's circle, or a raster or spiral coverage plan over the "
                           "[ink] (default: the scenario's [task] pattern, circle)")
    wipe.add_argument("--no-figures", action="store_true")
    wipe.add_argument("--video", nargs="?", const="", default=None, metavar="FILE",
                      help="render an mp4 of the run after it (default FILE: run.mp4 in the "
                           "output folder); exit status 3 if only the rendering failed")
    wipe.add_argument("--video-speed", type=float, default=None,
                      help="simulated seconds per video second (default 1)")
    wipe.add_argument("--no-video", action="store_true",
                      help="no video, even if the scenario's [output] video = true")
    wipe.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE",
                      help="write a Rerun recording (default FILE: run.rrd in the output "
                           "folder; needs pip install 'qpwipe[viz]')")
    wipe.add_argument("--view", nargs="?", const="auto", default=None,
                      choices=["auto", "window", "web"],
                      help="watch the run live: MuJoCo's passive viewer where a display "
                           "exists (window), else frames served on http://127.0.0.1:PORT/ "
                           "(web; needs headless OpenGL and Pillow, the view extra); fed "
                           "from its own thread, never inside the 1 kHz cycle")
    wipe.add_argument("--view-port", type=int, default=8765, metavar="PORT",
                      help="the web view's port on 127.0.0.1 (default 8765; 0: any free)")
    sub.add_parser("replay", help="render a run folder as a video or a Rerun recording "
                                  "(see qpwipe replay -h)")
    sub.add_parser("stub", help="serve the libfranka protocol on loopback (see qpwipe stub -h)")
    sub.add_parser("bench", help="measure the 1 kHz loop (see qpwipe bench -h)")
    sub.add_parser("study", help="the seed's stiffness study and the robustness grid "
                                 "(see qpwipe study -h)")
    args = parser.parse_args(argv)
    if args.command != "wipe":
        parser.error(f"unknown command {args.command}")
    previous = terminate_as_exception()
    try:
        return _wipe(args)
    except (ConfigError, OutputError) as exc:
        _error(str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt:
        print("interrupted (SIGINT)", file=sys.stderr)
        return EXIT_SIGINT
    except Terminated:
        print("terminated (SIGTERM)", file=sys.stderr)
        return EXIT_SIGTERM
    except BackendError as exc:
        _error(str(exc))
        return EXIT_NOT_COMPLETED
    except QpwipeValueError as exc:
        _error(str(exc))
        return EXIT_BAD_INPUT
    except QpwipeError as exc:
        _error(str(exc))
        return EXIT_NOT_COMPLETED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    raise SystemExit(main())
