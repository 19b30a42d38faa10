"""The wiping scenario as a TOML file: every setting of a run, validated before anything moves.

Sections and the dataclass each one fills:

=================  ====================================================================
``[task]``         :class:`qpwipe.behaviours.wiping.WipingConfig` (path, speeds, thresholds, force)
``[board]``        :class:`BoardConfig` (where the robot is told the board is)
``[controller]``   :class:`qpwipe.control.controller.ControllerConfig` (gains, weights, margins)
``[solver]``       :class:`qpwipe.control.solver.SolverSettings` (proxsuite settings)
``[impedance]``    :class:`qpwipe.baselines.impedance.ImpedanceConfig` (the baseline's gains)
``[scene]``        :class:`qpwipe.backends.mujoco.config.SceneConfig` (where the board really is
                   in the simulation, contact, damping, substeps)
``[pad]``          :class:`qpwipe.robot.model.PadGeometry` (shared by the controller and the sim)
``[perturbation]`` :class:`qpwipe.backends.mujoco.config.Perturbation` (sim robot against the model)
``[sensor]``       :class:`qpwipe.backends.mujoco.config.ForceSensorConfig` (f_ext noise, filter)
``[run]``          :class:`RunConfig` (which controller and backend)
``[realtime]``     :class:`qpwipe.realtime.hygiene.RealtimeConfig` (the loop's real-time hygiene:
                   GC, CPU affinity, SCHED_FIFO, memory lock)
``[output]``       :class:`OutputConfig` (the video and Rerun recording made after a run)
=================  ====================================================================

``qpwipe wipe --print-config`` prints the default file. An unknown section or key, or a bad
value, raises :class:`~qpwipe.errors.ConfigError` naming ``section.key``.

The board appears twice. ``[board]`` (``center``, ``rotation``) is what the robot is told,
the only thing a user of a real arm can give, and roughly; ``[scene]`` ``board_center`` and
``board_rotation`` are where the simulated board really is. A file that leaves those two out of
``[scene]`` puts the simulated board where ``[board]`` says; setting them apart makes a board
that is not where the robot was told, which the wiping behaviour finds by touch
(``[task] probe_points``).
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from qpwipe._validation import finite_matrix, finite_vector
from qpwipe.backends.mujoco.config import ForceSensorConfig, Perturbation, SceneConfig
from qpwipe.baselines.impedance import ImpedanceConfig
from qpwipe.behaviours.board import Board
from qpwipe.behaviours.wiping import WipingConfig
from qpwipe.control.controller import ControllerConfig
from qpwipe.control.solver import SolverSettings
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.realtime.config import WAIT_MODES
from qpwipe.realtime.hygiene import RealtimeConfig
from qpwipe.robot.model import PadGeometry, RobotModel

CONTROLLERS = ("qp", "impedance")
BACKENDS = ("sim", "franka")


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
    """

    controller: str = "qp"
    backend: str = "sim"
    robot_ip: str = "127.0.0.1"
    realtime_config: str = "ignore"
    max_duration_s: float = 0.0
    wait: str = "adaptive"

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


@dataclass(frozen=True)
class Scenario:
    """A whole run's settings (see the module docstring for the sections)."""

    task: WipingConfig = field(default_factory=WipingConfig)
    board: BoardConfig = field(default_factory=BoardConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    impedance: ImpedanceConfig = field(default_factory=lambda: ImpedanceConfig(
        translational_stiffness=250.0))
    scene: SceneConfig = field(default_factory=SceneConfig)
    sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    run: RunConfig = field(default_factory=RunConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def replace(self, section: str, **values: Any) -> Scenario:
        """A copy with ``values`` changed in ``section`` (validated like a file)."""
        data = scenario_to_dict(self)
        if section not in data:
            raise ConfigError(f"unknown section {section!r}; sections are {sorted(data)}")
        data[section].update(values)
        return scenario_from_dict(data)


_SECTIONS: dict[str, type] = {
    "task": WipingConfig,
    "board": BoardConfig,
    "controller": ControllerConfig,
    "solver": SolverSettings,
    "impedance": ImpedanceConfig,
    "scene": SceneConfig,
    "pad": PadGeometry,
    "perturbation": Perturbation,
    "sensor": ForceSensorConfig,
    "run": RunConfig,
    "realtime": RealtimeConfig,
    "output": OutputConfig,
}
# Fields filled from other sections (nested dataclasses) or not settable from a file.
_NESTED = {
    ("controller", "solver"): "solver",
    ("scene", "pad"): "pad",
    ("scene", "perturbation"): "perturbation",
}
_SKIPPED = {("scene", "ink_area")}


def _fields(section: str) -> dict[str, dataclasses.Field[Any]]:
    cls = _SECTIONS[section]
    return {
        f.name: f
        for f in dataclasses.fields(cls)
        if (section, f.name) not in _NESTED and (section, f.name) not in _SKIPPED
    }


def _to_python(value: Any) -> Any:
    """TOML lists to tuples (nested), recursively, as the frozen dataclasses expect."""
    if isinstance(value, list):
        return tuple(_to_python(v) for v in value)
    return value


def _build(section: str, values: dict[str, Any], extra: dict[str, Any] | None = None) -> Any:
    known = _fields(section)
    for key in values:
        if key not in known:
            raise ConfigError(
                f"unknown key {section}.{key}; valid keys of [{section}]: {sorted(known)}"
            )
    kwargs = {k: _to_python(v) for k, v in values.items()}
    if extra:
        kwargs.update(extra)
    try:
        return _SECTIONS[section](**kwargs)
    except ConfigError:
        raise
    except (QpwipeValueError, TypeError, ValueError) as exc:
        keys = ", ".join(f"{section}.{k}" for k in values) or f"[{section}]"
        raise ConfigError(f"[{section}] invalid value ({keys}): {exc}") from exc


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed TOML document."""
    for section, values in data.items():
        if section not in _SECTIONS:
            raise ConfigError(f"unknown section [{section}]; sections are {sorted(_SECTIONS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[{section}] must be a table, got {type(values).__name__}")
    get = lambda name: dict(data.get(name, {}))  # noqa: E731
    solver = _build("solver", get("solver"))
    pad = _build("pad", get("pad"))
    perturbation = _build("perturbation", get("perturbation"))
    impedance_values = get("impedance")
    impedance_values.setdefault("translational_stiffness", 250.0)
    board = _build("board", get("board"))
    scene_values = get("scene")  # the simulated board is where told unless set apart
    scene_values.setdefault("board_center", board.center)
    scene_values.setdefault("board_rotation", board.rotation)
    scenario = Scenario(
        task=_build("task", get("task")),
        board=board,
        controller=_build("controller", get("controller"), {"solver": solver}),
        impedance=_build("impedance", impedance_values),
        scene=_build("scene", scene_values, {"pad": pad, "perturbation": perturbation}),
        sensor=_build("sensor", get("sensor")),
        run=_build("run", get("run")),
        realtime=_build("realtime", get("realtime")),
        output=_build("output", get("output")),
    )
    check_feasibility(scenario)
    return scenario


def load_scenario(path: str | Path | None) -> Scenario:
    """Read a scenario TOML file (the defaults when ``path`` is None)."""
    if path is None:
        return scenario_from_dict({})
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read scenario file {str(p)!r}: {exc}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from exc
    return scenario_from_dict(data)


def check_feasibility(scenario: Scenario) -> None:
    """Reject physically impossible settings before anything moves.

    * the wiping force must be below the controller's ``max_force_n``;
    * at the touch point, pressing with ``wipe_force_n`` along the board normal must fit in the
      torque limits with gravity (``|g + J^T f| <= 0.9 tau_max``);
    * the circle must lie on the board (the told one, of ``[scene] board_size``).

    Raises:
        ConfigError: naming the key (``task.wipe_force_n``, ``task.radius_m``...).
    """
    task, scene, told = scenario.task, scenario.scene, scenario.board
    if task.wipe_force_n > scenario.controller.max_force_n:
        raise ConfigError(
            f"task.wipe_force_n = {task.wipe_force_n} N exceeds controller.max_force_n = "
            f"{scenario.controller.max_force_n} N"
        )
    R = np.array(told.rotation, dtype=float)
    n = R[:, 2]
    board_c = np.array(told.center, dtype=float)
    centre = np.array(task.circle_center, dtype=float)
    centre = centre - float(n @ (centre - board_c)) * n
    local = R.T @ (centre - board_c)
    half = 0.5 * np.array(scene.board_size[:2])
    reach = task.radius_m + scene.pad.radius_m
    if abs(local[0]) + reach > half[0] or abs(local[1]) + reach > half[1]:
        raise ConfigError(
            f"task.radius_m = {task.radius_m} m: the circle around {centre.round(3).tolist()} "
            f"(with the pad) leaves the {scene.board_size[0]} x {scene.board_size[1]} m board"
        )
    robot = RobotModel(pad=scene.pad)
    from qpwipe.behaviours.phases import wipe_orientation  # the behaviour's own rule

    home = robot.tool_pose(robot.q_home)
    R_wipe = wipe_orientation(home.rotation, n)
    try:
        q = robot.inverse_kinematics(centre, R_wipe)
    except QpwipeValueError as exc:
        raise ConfigError(
            f"task.circle_center = {list(task.circle_center)}: the robot cannot reach the "
            f"circle's centre with the pad on the board ({exc})"
        ) from exc
    import pinocchio as pin

    J = pin.computeFrameJacobian(
        robot.model, robot.data, q, robot.tool_frame_id, pin.LOCAL_WORLD_ALIGNED
    )
    tau = robot.gravity(q) + J[:3].T @ (-n * task.wipe_force_n)
    ratio = np.abs(tau) / robot.limits.tau_max
    if np.any(ratio > 0.9):
        j = int(np.argmax(ratio))
        raise ConfigError(
            f"task.wipe_force_n = {task.wipe_force_n} N needs {tau[j]:.1f} N m at joint {j + 1} "
            f"(limit {robot.limits.tau_max[j]} N m, 90 % allowed): too much force"
        )


def scenario_to_dict(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """The scenario as plain TOML-able tables."""

    def table(obj: Any, section: str) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name in _fields(section):
            value = getattr(obj, name)
            if value is None:
                continue
            if isinstance(value, frozenset):
                value = sorted(value)
            if isinstance(value, tuple):
                value = [list(v) if isinstance(v, tuple) else v for v in value]
            out[name] = value
        return out

    return {
        "run": table(scenario.run, "run"),
        "realtime": table(scenario.realtime, "realtime"),
        "task": table(scenario.task, "task"),
        "board": table(scenario.board, "board"),
        "controller": table(scenario.controller, "controller"),
        "solver": table(scenario.controller.solver, "solver"),
        "impedance": table(scenario.impedance, "impedance"),
        "scene": table(scenario.scene, "scene"),
        "pad": table(scenario.scene.pad, "pad"),
        "perturbation": table(scenario.scene.perturbation, "perturbation"),
        "sensor": table(scenario.sensor, "sensor"),
        "output": table(scenario.output, "output"),
    }


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise ConfigError(f"cannot write {value!r} as TOML")


def scenario_to_toml(scenario: Scenario | None = None) -> str:
    """The scenario (the defaults when None) as a TOML document."""
    data = scenario_to_dict(scenario if scenario is not None else Scenario())
    lines = ["# qpwipe wiping scenario: units are m, s, N, rad (see qpwipe/apps/scenario.py)"]
    for section, values in data.items():
        lines.append("")
        lines.append(f"[{section}]")
        lines.extend(_SECTION_NOTES.get(section, ()))
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


_SECTION_NOTES = {
    "realtime": (
        "# also: cpus = [1] (pin the loop's thread), fifo_priority = 80 (SCHED_FIFO); a measure",
        "# the process may not take is reported and the run goes on (strict = true: an error)",
    ),
}
