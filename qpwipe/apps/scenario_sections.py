"""The scenario's own sections (``[robot]``, ``[run]``, ``[board]``, ``[output]``) and
:class:`Problems`, the collector of every problem of a scenario file: the parts of
:mod:`qpwipe.apps.scenario` it builds on.

The other sections are the settings objects of the parts they configure (the controller's, the
task's, the scene's...); :mod:`qpwipe.apps.scenario` says which is which.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from qpwipe._validation import finite_matrix, finite_vector
from qpwipe.behaviours.board import Board
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.realtime.config import WAIT_MODES
from qpwipe.robot.description import DEFAULT_ROBOT, ROBOT_NAMES
from qpwipe.robot.model import PadGeometry, RobotModel

CONTROLLERS = ("qp", "impedance")
BACKENDS = ("sim", "franka")


@dataclass(frozen=True, slots=True)
class RobotConfig:
    """Which arm the run is for; every part uses it: the controller's model and limits, the
    MuJoCo scene (``scene.robot``), the stub's model, the trajectories' limits, the figures.

    Attributes:
        model: ``"fr3"`` (Franka Research 3, the default: what pylibfranka drives) or
            ``"panda"`` (Franka Emika Robot, the seed's).
    """

    model: str = DEFAULT_ROBOT

    def __post_init__(self) -> None:
        if self.model not in ROBOT_NAMES:
            raise QpwipeValueError(f"model must be one of {list(ROBOT_NAMES)}, got {self.model!r}")

    def robot_model(self, pad: PadGeometry | None = None) -> RobotModel:
        """The controller's :class:`~qpwipe.robot.model.RobotModel` of this arm with ``pad``."""
        return RobotModel(pad=pad, robot=self.model)


@dataclass(frozen=True, slots=True)
class RunConfig:
    """Which controller drives which backend.

    Attributes:
        controller: ``"qp"`` (qpwipe's controller) or ``"impedance"`` (the seed's baseline).
        backend: ``"sim"`` (MuJoCo, embedded) or ``"franka"`` (libfranka via pylibfranka).
        robot_ip: Address of the robot (or of ``qpwipe stub``) for the franka backend.
        realtime_config: libfranka's RealtimeConfig: ``"ignore"`` or ``"enforce"``.
        max_duration_s: Hard stop of a run [s] of robot time (0 = the task's own bound).
        wait: How the loop waits for the next tick or state, one of
            :data:`qpwipe.realtime.loop.WAIT_MODES` (:func:`qpwipe.realtime.loop.wait_settings`):
            ``"adaptive"``
            (short sleeps, spinning for a while after a sleep woke late; the default),
            ``"pieces"`` (short sleeps), ``"one-sleep"`` or ``"spin"`` (a whole core).
        connect_timeout_s: How long [s] the franka backend waits for the robot to accept the
            TCP connection and to answer libfranka's Connect, and for its first state
            (:class:`qpwipe.backends.franka.backend.FrankaBackend`).
    """

    controller: str = "qp"
    backend: str = "sim"
    robot_ip: str = "127.0.0.1"
    realtime_config: str = "ignore"
    max_duration_s: float = 0.0
    wait: str = "adaptive"
    connect_timeout_s: float = 3.0

    def __post_init__(self) -> None:
        if self.controller not in CONTROLLERS:
            raise QpwipeValueError(
                f"controller must be one of {CONTROLLERS}, got {self.controller!r}"
            )
        if self.backend not in BACKENDS:
            raise QpwipeValueError(f"backend must be one of {BACKENDS}, got {self.backend!r}")
        if self.realtime_config not in ("ignore", "enforce"):
            raise QpwipeValueError(
                f"realtime_config must be 'ignore' or 'enforce', got {self.realtime_config!r}"
            )
        if not math.isfinite(self.max_duration_s) or self.max_duration_s < 0.0:
            raise QpwipeValueError(f"max_duration_s must be >= 0, got {self.max_duration_s!r}")
        if self.wait not in WAIT_MODES:
            raise QpwipeValueError(f"wait must be one of {WAIT_MODES}, got {self.wait!r}")
        if not (math.isfinite(self.connect_timeout_s) and self.connect_timeout_s > 0.0):
            raise QpwipeValueError(
                f"connect_timeout_s must be > 0 [s], got {self.connect_timeout_s!r}"
            )


_IDENTITY3 = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))


@dataclass(frozen=True, slots=True)
class BoardConfig:
    """The board as the robot is told it (``[board]``): all a user of a real arm can give,
    measured roughly. The wiping behaviour plans its approach and its probes on it, and finds
    the real board by touch (``[task] probe_points``).

    Attributes:
        center: The centre of the board's writing surface [m], base frame.
        rotation: The board's axes in the base frame (columns: in-plane x, in-plane y, the
            outward normal), a proper rotation matrix given by its rows (re-orthonormalised).
    """

    center: tuple[float, float, float] = (0.5, 0.0, 0.02)
    rotation: tuple[tuple[float, ...], ...] = _IDENTITY3

    def __post_init__(self) -> None:
        center = finite_vector("center", self.center, 3)
        R = finite_matrix("rotation", self.rotation, (3, 3))
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0.0:
            raise QpwipeValueError(
                "rotation must be a proper rotation matrix (orthonormal, det +1), given by its "
                f"rows, got {R.tolist()}"
            )
        if not np.allclose(R.T @ R, np.eye(3), rtol=0.0, atol=1e-14):
            U, _, Vt = np.linalg.svd(R)  # re-orthonormalised once: a round trip keeps it
            R = U @ Vt
        object.__setattr__(self, "center", tuple(float(v) for v in center))
        object.__setattr__(self, "rotation", tuple(tuple(float(v) for v in row) for row in R))

    def board(self) -> Board:
        """The :class:`~qpwipe.behaviours.board.Board` the behaviour is given."""
        c = self.center
        return Board((c[0], c[1], c[2]), self.rotation)


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """What is rendered from a run's log after the run (never inside the 1 kHz loop).

    Attributes:
        video: Write an mp4 of the run (:func:`qpwipe.apps.render.video.render_video`).
        video_file: Its path, relative to the run folder unless absolute.
        video_speed: Simulated seconds per video second (1 = real time, 2 = twice as fast).
        video_fps: Frames per second of the video.
        video_size: Width and height of the video [pixels] (even numbers, for yuv420p).
        rerun: Write a Rerun recording (:func:`qpwipe.apps.render.rerun_export.write_rerun`;
            needs the ``viz`` extra).
        rerun_file: Its path, relative to the run folder unless absolute.
    """

    video: bool = False
    video_file: str = "run.mp4"
    video_speed: float = 1.0
    video_fps: int = 30
    video_size: tuple[int, int] = (640, 480)
    rerun: bool = False
    rerun_file: str = "run.rrd"

    def __post_init__(self) -> None:
        for name in ("video", "rerun"):
            if not isinstance(getattr(self, name), bool):
                raise QpwipeValueError(f"{name} must be true or false")
        for name in ("video_file", "rerun_file"):
            value = getattr(self, name)
            if not isinstance(value, str) or not value:
                raise QpwipeValueError(f"{name} must be a non-empty path, got {value!r}")
        speed = self.video_speed
        if isinstance(speed, bool) or not isinstance(speed, int | float) or not (
                math.isfinite(speed) and speed > 0.0):
            raise QpwipeValueError(f"video_speed must be a number > 0, got {speed!r}")
        object.__setattr__(self, "video_speed", float(speed))
        fps = self.video_fps
        if isinstance(fps, bool) or not isinstance(fps, int) or not 1 <= fps <= 240:
            raise QpwipeValueError(f"video_fps must be an integer in [1, 240], got {fps!r}")
        size = self.video_size
        if (not isinstance(size, tuple) or len(size) != 2
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in size)
                or not all(16 <= v <= 4096 and v % 2 == 0 for v in size)):
            raise QpwipeValueError(
                f"video_size must be [width, height], even integers in [16, 4096], got {size!r}"
            )



class Problems:
    """The problems found in one scenario, by key (``"task.radius_m"``), in the order found."""

    def __init__(self) -> None:
        self._by_key: dict[str, list[str]] = {}

    def add(self, key: str, message: str) -> None:
        """Record ``message`` about ``key``."""
        self._by_key.setdefault(key, []).append(message)

    def __bool__(self) -> bool:
        return bool(self._by_key)

    def about(self, prefix: str) -> bool:
        """True when a problem concerns ``prefix`` (a section ``"task."`` or a key)."""
        return any(key == prefix or key.startswith(prefix) for key in self._by_key)

    def lines(self) -> list[str]:
        """One line per key: ``"key: first problem; second problem"``."""
        return [f"{key}: {'; '.join(texts)}" for key, texts in self._by_key.items()]

    def raise_if_any(self, source: str = "the scenario") -> None:
        """Raise one :class:`~qpwipe.errors.ConfigError` carrying every line (none: return)."""
        lines = self.lines()
        if not lines:
            return
        if len(lines) == 1:
            raise ConfigError(f"{source}: {lines[0]}", lines)
        body = "\n".join(f"  {line}" for line in lines)
        raise ConfigError(f"{source}: {len(lines)} problems:\n{body}", lines)


__all__ = [
    "BACKENDS", "CONTROLLERS", "BoardConfig", "OutputConfig", "Problems", "RobotConfig",
    "RunConfig",
]
