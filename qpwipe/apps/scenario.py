"""The wiping scenario as a TOML file: every setting of a run, validated before anything moves.

Sections and the dataclass each one fills:

=================  ====================================================================
``[task]``         :class:`qpwipe.behaviours.wiping.WipingConfig` (path, speeds, thresholds, force)
``[board]``        :class:`BoardConfig` (where the robot is told the board is)
``[controller]``   :class:`qpwipe.control.controller.ControllerConfig` (gains, weights, margins)
``[solver]``       :class:`qpwipe.control.solver.SolverSettings` (``name``: active_set or proxsuite)
``[impedance]``    :class:`qpwipe.baselines.impedance.ImpedanceConfig` (the baseline's gains)
``[scene]``        :class:`qpwipe.backends.mujoco.config.SceneConfig` (where the board really is
                   in the simulation, contact, damping, substeps)
``[pad]``          :class:`qpwipe.robot.model.PadGeometry` (shared by the controller and the sim)
``[ink]``          :class:`qpwipe.apps.ink_section.InkConfig` (what is written on the board: the
                   default annulus, a rectangle, polygons or an image; the grid's cell)
``[perturbation]`` :class:`qpwipe.backends.mujoco.config.Perturbation` (sim robot against the model)
``[sensor]``       :class:`qpwipe.backends.mujoco.config.ForceSensorConfig` (f_ext: ideal or
                   estimated, noise, filter)
``[robot]``        :class:`RobotConfig` (which arm: ``"fr3"`` or ``"panda"``, for every part)
``[run]``          :class:`RunConfig` (which controller and backend)
``[realtime]``     :class:`qpwipe.realtime.hygiene.RealtimeConfig` (the loop's real-time hygiene:
                   GC, CPU affinity, SCHED_FIFO, memory lock)
``[output]``       :class:`OutputConfig` (the video and Rerun recording made after a run)
=================  ====================================================================

``qpwipe wipe --print-config`` prints the default file.

Reading a file checks everything before anything moves, and reports every problem of the file
at once, one line per key, in one :class:`~qpwipe.errors.ConfigError` (its ``problems``):

* unknown sections and keys;
* TOML types, exactly, from the dataclasses' annotations (:mod:`qpwipe.apps.toml_types`): a
  string or a boolean where a number belongs is an error naming the key and the type;
* each dataclass's own rules (a value that breaks one is named alone when it does so alone);
* the rules across keys: ``contact_threshold_n <= wipe_force_n <= controller.max_force_n``,
  the release and contact-lost thresholds below the wipe force, the circle on the board;
* the planned motions within the robot's joint velocity and torque limits, checked along the
  planned trajectory (:mod:`qpwipe.apps.feasibility`).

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
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from qpwipe._validation import finite_matrix, finite_vector
from qpwipe.apps.ink_section import InkConfig, ink_mask, resolve_image, scene_with_ink
from qpwipe.apps.toml_types import check_fields
from qpwipe.backends.mujoco.config import ForceSensorConfig, Perturbation, SceneConfig
from qpwipe.baselines.impedance import ImpedanceConfig
from qpwipe.behaviours.board import Board
from qpwipe.behaviours.wiping import WipingConfig
from qpwipe.control.controller import ControllerConfig
from qpwipe.control.solver import SolverSettings
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.realtime.config import WAIT_MODES
from qpwipe.realtime.hygiene import RealtimeConfig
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


@dataclass(frozen=True)
class Scenario:
    """A whole run's settings (see the module docstring for the sections)."""

    task: WipingConfig = field(default_factory=WipingConfig)
    board: BoardConfig = field(default_factory=BoardConfig)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    impedance: ImpedanceConfig = field(default_factory=lambda: ImpedanceConfig(
        translational_stiffness=250.0))
    scene: SceneConfig = field(default_factory=SceneConfig)
    ink: InkConfig = field(default_factory=InkConfig)
    sensor: ForceSensorConfig = field(default_factory=ForceSensorConfig)
    run: RunConfig = field(default_factory=RunConfig)
    realtime: RealtimeConfig = field(default_factory=RealtimeConfig)
    output: OutputConfig = field(default_factory=OutputConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)

    def __post_init__(self) -> None:
        if self.scene.robot != self.robot.model:
            raise ConfigError(
                f"robot.model = {self.robot.model!r} but the scene's robot is "
                f"{self.scene.robot!r}: the scene is built from [robot] model"
            )

    def robot_model(self) -> RobotModel:
        """The controller's model: ``[robot] model`` with the scene's pad."""
        return self.robot.robot_model(self.scene.pad)

    def replace(self, section: str, **values: Any) -> Scenario:
        """A copy with ``values`` changed in ``section`` (validated like a file)."""
        return self.replace_values(section, values)

    def replace_values(self, section: str, values: dict[str, Any],
                       feasibility: bool = True) -> Scenario:
        """:meth:`replace` with the values as a dictionary; with ``feasibility=False`` the
        values are validated but :func:`check_feasibility` is not run."""
        data = scenario_to_dict(self)
        if section not in data:
            raise ConfigError(f"unknown section {section!r}; sections are {sorted(data)}")
        data[section].update(values)
        return scenario_from_dict(data, feasibility=feasibility)


_SECTIONS: dict[str, type] = {
    "task": WipingConfig,
    "board": BoardConfig,
    "controller": ControllerConfig,
    "solver": SolverSettings,
    "impedance": ImpedanceConfig,
    "scene": SceneConfig,
    "pad": PadGeometry,
    "ink": InkConfig,
    "perturbation": Perturbation,
    "sensor": ForceSensorConfig,
    "run": RunConfig,
    "realtime": RealtimeConfig,
    "robot": RobotConfig,
    "output": OutputConfig,
}
# Fields filled from other sections (nested dataclasses) or not settable from a file.
_NESTED = {
    ("controller", "solver"): "solver",
    ("scene", "pad"): "pad",
    ("scene", "perturbation"): "perturbation",
}
_SKIPPED = {("scene", "ink_area"), ("scene", "ink_mask"), ("scene", "ink_cell_m"),
            ("scene", "robot")}
"""Scene fields a file does not set: the ink comes from ``[ink]`` (its cell side too),
``scene.robot`` is ``[robot] model``."""


def _fields(section: str) -> dict[str, dataclasses.Field[Any]]:
    cls = _SECTIONS[section]
    return {
        f.name: f
        for f in dataclasses.fields(cls)
        if (section, f.name) not in _NESTED and (section, f.name) not in _SKIPPED
    }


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


def _build(section: str, values: dict[str, Any], problems: Problems,
           extra: dict[str, Any] | None = None,
           accepted: dict[str, SimpleNamespace] | None = None) -> Any | None:
    """The section's dataclass from its values, or None with the problems recorded: unknown
    keys, types, then the dataclass's own checks (a key that fails them alone is named
    alone; what fails only together is named with every key given). ``accepted[section]``
    gets the section's values of the right type over its defaults, for the rules across
    sections."""
    cls = _SECTIONS[section]
    known = _fields(section)
    for key in values:
        if key not in known:
            problems.add(f"{section}.{key}",
                         f"unknown key; valid keys of [{section}]: {sorted(known)}")
    converted, type_problems = check_fields(
        section, cls, {k: v for k, v in values.items() if k in known}
    )
    for key, message in type_problems:
        problems.add(key, message)
    if accepted is not None:
        defaults = {f.name: f.default for f in dataclasses.fields(cls)
                    if f.default is not dataclasses.MISSING}
        accepted[section] = SimpleNamespace(**{**defaults, **converted})
    if problems.about(f"{section}."):
        return None
    extra = extra or {}

    def attempt(kwargs: dict[str, Any]) -> tuple[Any, Exception | None]:
        try:
            return cls(**kwargs, **extra), None
        except (QpwipeValueError, TypeError, ValueError) as exc:
            return None, exc

    built, error = attempt(converted)
    if error is None:
        return built

    def keys_of(values: dict[str, Any]) -> str:
        return ", ".join(f"{section}.{k}" for k in values) or f"[{section}]"

    alone: dict[str, str] = {}
    for key, value in converted.items():
        _, failure = attempt({key: value})
        if failure is not None:
            alone[key] = str(failure)
    if str(error) not in alone.values():
        # the values fail together (a key that fails alone only for want of the others, as
        # a shape without its size, is not to blame on its own)
        problems.add(keys_of(converted), str(error))
        return None
    rest = dict(converted)
    for key, message in alone.items():
        problems.add(f"{section}.{key}", message)
        del rest[key]
    _, together = attempt(rest)
    if together is not None:
        problems.add(keys_of(rest), str(together))
    return None


def scenario_from_dict(data: dict[str, Any], source: str = "the scenario",
                       feasibility: bool = True) -> Scenario:
    """Build and validate a :class:`Scenario` from a parsed TOML document; with
    ``feasibility=False`` the values are validated, but not checked against the force rules
    and the planned motions (:func:`check_feasibility`).

    Raises:
        ConfigError: every problem found (see the module docstring), one line per key.
    """
    problems = Problems()
    tables: dict[str, dict[str, Any]] = {}
    for section, values in data.items():
        if section not in _SECTIONS:
            problems.add(f"[{section}]",
                         f"unknown section; sections are {sorted(_SECTIONS)}")
        elif not isinstance(values, dict):
            problems.add(f"[{section}]", f"must be a table, got {type(values).__name__}")
        else:
            tables[section] = dict(values)
    get = lambda name: dict(tables.get(name, {}))  # noqa: E731
    accepted: dict[str, SimpleNamespace] = {}
    solver = _build("solver", get("solver"), problems)
    pad = _build("pad", get("pad"), problems)
    perturbation = _build("perturbation", get("perturbation"), problems)
    impedance_values = get("impedance")
    impedance_values.setdefault("translational_stiffness", 250.0)
    robot = _build("robot", get("robot"), problems)
    robot_name = (robot or RobotConfig()).model
    ink = _build("ink", get("ink"), problems)
    # a nested section that failed is replaced by its defaults, so that its parent's own
    # keys are still checked
    board = _build("board", get("board"), problems)
    scene_values = get("scene")  # the simulated board is where told unless set apart
    told = board or BoardConfig()
    scene_values.setdefault("board_center", list(told.center))
    scene_values.setdefault("board_rotation", [list(row) for row in told.rotation])
    built: dict[str, Any] = {
        "task": _build("task", get("task"), problems, accepted=accepted),
        "board": board,
        "controller": _build("controller", get("controller"), problems,
                             {"solver": solver or SolverSettings()}, accepted),
        "impedance": _build("impedance", impedance_values, problems),
        "scene": _build("scene", scene_values, problems,
                        {"pad": pad or PadGeometry(),
                         "perturbation": perturbation or Perturbation(), "robot": robot_name,
                         "ink_cell_m": (ink or InkConfig()).cell_m}),
        "ink": ink,
        "sensor": _build("sensor", get("sensor"), problems),
        "run": _build("run", get("run"), problems),
        "realtime": _build("realtime", get("realtime"), problems),
        "robot": robot,
        "output": _build("output", get("output"), problems),
    }
    if feasibility:
        _check_forces(accepted["task"], accepted["controller"], problems)
    task = built["task"]
    if task is None:
        # a task with values of the wrong type: its other values with the defaults in their
        # place still plan the motions (a value it breaks on its own is named already)
        try:
            task = WipingConfig(**vars(accepted["task"]))
        except (QpwipeValueError, TypeError, ValueError):
            task = None
    if (feasibility and task is not None and built["scene"] is not None and pad is not None
            and robot is not None and ink is not None and board is not None):
        # the motion's checks need the task, the board, the pad and the robot, not the other
        # sections
        defaults = Scenario(scene=SceneConfig(robot=robot_name), robot=robot)
        partial = Scenario(**{name: value if value is not None else getattr(defaults, name)
                              for name, value in {**built, "task": task}.items()})
        _check_motion(partial, problems)
    problems.raise_if_any(source)
    return Scenario(**built)


def load_scenario(path: str | Path | None) -> Scenario:
    """Read a scenario TOML file (the defaults when ``path`` is None).

    Raises:
        ConfigError: the file cannot be read, is not TOML, or has problems (all of them, one
            line per key, see the module docstring).
    """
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
    if isinstance(data.get("ink"), dict):  # an image path is relative to the file
        data["ink"] = resolve_image(data["ink"], p.resolve().parent)
    return scenario_from_dict(data, source=str(p))


def scenario_ink_scene(scenario: Scenario) -> SceneConfig:
    """The scenario's scene with the ``[ink]`` mask as its ink
    (:func:`qpwipe.apps.ink_section.scene_with_ink`): what the simulator is built from.

    Raises:
        ConfigError: naming ``[ink]``: a shape that cannot be made, or ink off the board.
    """
    try:
        return scene_with_ink(scenario.scene, ink_mask(scenario.ink, scenario.scene.pad.radius_m))
    except QpwipeValueError as exc:
        raise ConfigError(f"[ink] invalid value: {exc}") from exc


def _check_forces(task: Any, controller: Any, problems: Problems) -> None:
    """``contact_threshold_n <= wipe_force_n <= max_force_n``; the release and contact-lost
    thresholds below the wipe force (``task`` and ``controller`` give the values as
    attributes: the sections' dataclasses, or the values of the right type over the
    defaults)."""
    contact, wipe, top = task.contact_threshold_n, task.wipe_force_n, controller.max_force_n

    def clean(*keys: str) -> bool:  # a rule on a value already found wrong would mislead
        return not any(problems.about(key) for key in keys)

    rule = "(the rule: contact_threshold_n <= wipe_force_n <= controller.max_force_n)"
    if contact > wipe and clean("task.contact_threshold_n", "task.wipe_force_n"):
        also = f" and above controller.max_force_n = {top} N" if contact > top else ""
        problems.add("task.contact_threshold_n",
                     f"{contact} N is above task.wipe_force_n = {wipe} N{also}: the descent "
                     f"would press harder than the wipe before it declares contact {rule}")
    elif contact > top and clean("task.contact_threshold_n", "controller.max_force_n"):
        problems.add("task.contact_threshold_n",
                     f"{contact} N is above controller.max_force_n = {top} N: the descent "
                     f"would press harder than the controller allows {rule}")
    if wipe > top and clean("task.wipe_force_n", "controller.max_force_n"):
        problems.add("task.wipe_force_n",
                     f"{wipe} N exceeds controller.max_force_n = {top} N (the rule: "
                     "contact_threshold_n <= wipe_force_n <= controller.max_force_n)")
    for name in ("release_threshold_n", "contact_lost_threshold_n"):
        value = getattr(task, name)
        if value >= wipe and clean(f"task.{name}", "task.wipe_force_n"):
            problems.add(f"task.{name}",
                         f"{value} N must be below task.wipe_force_n = {wipe} N")


def robot_for(scenario: Scenario) -> RobotModel:
    """The robot model a scenario runs on (``[robot] model`` with the scene's pad, that arm's
    limits), built once per arm and pad."""
    return _robot(scenario.scene.pad, scenario.robot.model)


@lru_cache(maxsize=8)
def _robot(pad: PadGeometry, model: str) -> RobotModel:
    return RobotConfig(model).robot_model(pad)


def check_feasibility(scenario: Scenario, problems: Problems | None = None) -> None:
    """Reject physically impossible settings before anything moves.

    * the force rules (:func:`_check_forces`);
    * the ``[ink]`` shape must be readable and lie on the board (the simulated one);
    * with the circle pattern: the circle must lie on the board (the told one, of
      ``[scene] board_size``, with the pad), and every planned motion within the robot's
      joint position, velocity and torque limits, with the
      pressing force, along the planned trajectory
      (:func:`qpwipe.apps.feasibility.check_planned_motion`); a coverage pattern's plan is
      checked when the job makes it (it needs the ink's planner, 0.2-4 s).

    Args:
        problems: Add the problems here (nothing raised); None: raise them.

    Raises:
        ConfigError: (without ``problems``) every problem, naming the keys
            (``task.wipe_force_n``, ``task.lap_duration_s``...).
    """
    collect = problems if problems is not None else Problems()
    _check_forces(scenario.task, scenario.controller, collect)
    _check_motion(scenario, collect)
    if problems is None:
        collect.raise_if_any()


def _check_motion(scenario: Scenario, problems: Problems) -> None:
    """The ink on the board; with the circle pattern, the circle on the (told) board, then
    the planned motions within the robot's limits."""
    try:
        scenario_ink_scene(scenario)
    except ConfigError as exc:
        problems.add("[ink]", str(exc).removeprefix("[ink] "))
    task, scene, told = scenario.task, scenario.scene, scenario.board
    if task.pattern != "circle":
        return
    R = np.array(told.rotation, dtype=float)
    n = R[:, 2]
    board_c = np.array(told.center, dtype=float)
    centre = np.array(task.circle_center, dtype=float)
    centre = centre - float(n @ (centre - board_c)) * n
    local = R.T @ (centre - board_c)
    half = 0.5 * np.array(scene.board_size[:2])
    reach = task.radius_m + scene.pad.radius_m
    if abs(local[0]) + reach > half[0] or abs(local[1]) + reach > half[1]:
        problems.add("task.radius_m",
                     f"{task.radius_m} m: the circle around {centre.round(3).tolist()} (with "
                     f"the pad) leaves the {scene.board_size[0]} x {scene.board_size[1]} m "
                     "board")
        return
    for key, message in _planned_motion_problems(scenario):
        problems.add(key, message)


_PLAN_CACHE: dict[tuple[Any, ...], tuple[tuple[str, str], ...]] = {}
_PLAN_CACHE_SIZE = 32


def _planned_motion_problems(scenario: Scenario) -> tuple[tuple[str, str], ...]:
    """:func:`qpwipe.apps.feasibility.check_planned_motion` on the scenario's robot, cached on
    what the plan depends on (the task, the robot, the pad, the told board): loading a file and
    changing its ``[run]`` section (as the command line does) checks the plan once."""
    from qpwipe.apps.feasibility import check_planned_motion

    scene = scenario.scene
    key = (scenario.task, scenario.robot.model, scene.pad, scenario.board,
           scene.board_friction)
    try:
        cached = _PLAN_CACHE.get(key)
    except TypeError:  # an unhashable setting: no cache
        return tuple(check_planned_motion(scenario, robot_for(scenario)))
    if cached is None:
        cached = tuple(check_planned_motion(scenario, robot_for(scenario)))
        if len(_PLAN_CACHE) >= _PLAN_CACHE_SIZE:
            _PLAN_CACHE.pop(next(iter(_PLAN_CACHE)))
        _PLAN_CACHE[key] = cached
    return cached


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
        "robot": table(scenario.robot, "robot"),
        "run": table(scenario.run, "run"),
        "realtime": table(scenario.realtime, "realtime"),
        "task": table(scenario.task, "task"),
        "board": table(scenario.board, "board"),
        "controller": table(scenario.controller, "controller"),
        "solver": table(scenario.controller.solver, "solver"),
        "impedance": table(scenario.impedance, "impedance"),
        "scene": table(scenario.scene, "scene"),
        "pad": table(scenario.scene.pad, "pad"),
        "ink": table(scenario.ink, "ink"),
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
    "ink": (
        "# the default annulus; or shape = \"rectangle\" (center_m, size_m, angle_rad),",
        "# \"polygons\" (polygons = [[[x, y], ...], ...]), \"image\" (image = \"board.png\",",
        "# relative to this file; size_m, origin_m, threshold); board frame, m",
    ),
    "realtime": (
        "# also: cpus = [1] (pin the loop's thread), fifo_priority = 80 (SCHED_FIFO); a measure",
        "# the process may not take is reported and the run goes on (strict = true: an error)",
    ),
}
