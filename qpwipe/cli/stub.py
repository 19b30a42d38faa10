"""``qpwipe stub``: the robot stub's command line (``python -m qpwipe.cli.stub``).

The stub itself is :mod:`qpwipe.backends.franka.stub`; this module parses the arguments,
installs the signal handlers and prints the ``READY`` / ``STATS`` lines that
:class:`~qpwipe.apps.stub_process.StubProcess` reads.
"""

from __future__ import annotations

import argparse
import dataclasses
import errno
import ipaddress
import json
import logging
import os
import signal
import sys
import threading
from pathlib import Path
from types import FrameType
from typing import Any

from qpwipe.backends.franka.protocol import COMMAND_PORT
from qpwipe.backends.franka.stub import (
    EXIT_ADDRESS_IN_USE,
    LOGGER,
    RobotStub,
    StubConfig,
    serve,
)
from qpwipe.errors import ConfigError
from qpwipe.robot.description import ROBOT_NAMES


def _stats_line(stub: RobotStub) -> str:
    return "STATS " + json.dumps(stub.stats.as_dict(), sort_keys=True)


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="qpwipe stub",
        description="A Franka robot stub speaking libfranka's protocol (version 10) on loopback.",
    )
    parser.add_argument(
        "--host", default="127.0.0.1",
        help="address to bind (default 127.0.0.1); a loopback address unless --allow-remote",
    )
    parser.add_argument(
        "--allow-remote", action="store_true",
        help="bind an address that is not loopback (0.0.0.0, a network card's): anyone who "
             "reaches it can drive the simulated robot; there is no authentication",
    )
    parser.add_argument(
        "--no-force", action="store_true",
        help="report no external force (O_F_ext_hat_K always 0) whatever the plant touches, "
             "as a broken force estimate would: StubConfig.force_reading = false",
    )
    parser.add_argument(
        "--port", type=int, default=COMMAND_PORT, help="TCP port (default 1337, libfranka's)"
    )
    parser.add_argument("--config", type=Path, default=None, help="stub settings, TOML")
    parser.add_argument(
        "--robot", choices=ROBOT_NAMES, default=None,
        help="the robot the stub is: its plant, served URDF and limits (default: config.robot, "
             "fr3)",
    )
    parser.add_argument(
        "--plant", choices=("mujoco", "pinocchio"), default=None, help="override config.plant"
    )
    parser.add_argument("--log-level", default=None, help="override config.log_level")
    parser.add_argument(
        "--ignore-sigint", action="store_true",
        help="keep serving on SIGINT, stop on SIGTERM only: for a stub run as a child process "
             "(StubProcess), so that a Ctrl-C in the terminal reaches the client, which stops "
             "its motion with the stub still there, and the parent then stops the stub",
    )
    return parser


def is_loopback_host(host: str) -> bool:
    """True for ``localhost`` and the loopback addresses (127.0.0.0/8, ::1); a host name is
    not resolved (what it names is not known to be loopback)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def main(argv: list[str] | None = None) -> int:
    """Command line entry: serve until SIGINT/SIGTERM (SIGTERM only with ``--ignore-sigint``).

    Prints ``READY {json}`` (the TCP and UDP addresses) on stdout once serving, one
    ``STATS {json}`` line on each SIGUSR1 and a last one on exit. Logs go to stderr.

    Returns:
        0 after a clean stop, 2 for a bad configuration or a non-loopback ``--host`` without
        ``--allow-remote``, 3 (:data:`EXIT_ADDRESS_IN_USE`) when the address is taken, 1 for
        any other start-up failure.
    """
    args = _build_parser().parse_args(argv)
    if not args.allow_remote and not is_loopback_host(args.host):
        print(
            f"qpwipe stub: refusing to bind {args.host!r}: not a loopback address. The stub is "
            "a robot simulator without authentication: anyone who reaches that address could "
            "connect and drive it, and its 1 kHz traffic would go onto the network. Bind "
            "127.0.0.1 (or another 127.x.y.z, or ::1), or pass --allow-remote to bind it "
            "anyway.",
            file=sys.stderr,
        )
        return 2
    try:
        config = StubConfig.from_toml(args.config) if args.config else StubConfig()
        overrides: dict[str, Any] = {}
        if args.robot:
            overrides["robot"] = args.robot
        if args.plant:
            overrides["plant"] = args.plant
        if args.log_level:
            overrides["log_level"] = args.log_level
        if args.no_force:
            overrides["force_reading"] = False
        if overrides:
            config = dataclasses.replace(config, **overrides)
    except ConfigError as exc:
        print(f"qpwipe stub: {exc}", file=sys.stderr)
        return 2
    if not logging.getLogger().handlers:
        logging.basicConfig(
            stream=sys.stderr, format="%(asctime)s %(name)s %(levelname)s %(message)s"
        )
    LOGGER.setLevel(str(config.log_level).upper())

    stop = threading.Event()
    stub_box: list[RobotStub] = []

    def on_ready(stub: RobotStub) -> None:
        stub_box.append(stub)
        info = {"tcp": list(stub.tcp_address), "udp": list(stub.udp_address), "pid": os.getpid()}
        print("READY " + json.dumps(info), flush=True)

    def on_stop(signum: int, frame: FrameType | None) -> None:
        stop.set()

    def on_stats(signum: int, frame: FrameType | None) -> None:
        if stub_box:
            print(_stats_line(stub_box[0]), flush=True)

    previous: dict[int, Any] = {}
    wanted: list[tuple[int, Any]] = [
        (signal.SIGINT, signal.SIG_IGN if args.ignore_sigint else on_stop),
        (signal.SIGTERM, on_stop),
    ]
    if hasattr(signal, "SIGUSR1"):
        wanted.append((signal.SIGUSR1, on_stats))
    for signum, handler in wanted:
        try:
            previous[signum] = signal.signal(signum, handler)
        except ValueError:  # not the main thread: the caller handles signals
            break
    try:
        serve(args.host, args.port, config, stop_event=stop, on_ready=on_ready)
    except OSError as exc:
        print(f"qpwipe stub: cannot serve on {args.host}:{args.port}: {exc}", file=sys.stderr)
        return EXIT_ADDRESS_IN_USE if exc.errno == errno.EADDRINUSE else 1
    except Exception as exc:
        print(f"qpwipe stub: {exc}", file=sys.stderr)
        return 1
    finally:
        for number, old_handler in previous.items():
            signal.signal(number, old_handler)
    if stub_box:
        print(_stats_line(stub_box[0]), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
