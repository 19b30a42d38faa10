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

``qpwipe wipe --print-config`` prints the default file. The scenario's own sections are in
:mod:`qpwipe.apps.scenario_sections`, the table of sections and the TOML writer in
:mod:`qpwipe.apps.scenario_toml`; this module reads, checks and builds a :class:`Scenario`.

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
import tomllib
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np

from qpwipe.apps.ink_section import InkConfig, ink_mask, resolve_image, scene_with_ink
from qpwipe.apps.scenario_sections import (
    BoardConfig,
    OutputConfig,
    Problems,
    RobotConfig,
    RunConfig,
)
from qpwipe.apps.scenario_toml import (
    SECTIONS,
    section_fields,
    write_toml,
)
from qpwipe.apps.toml_types import check_fields
from qpwipe.backends.mujoco.config import ForceSensorConfig, Perturbation, SceneConfig
from qpwipe.baselines.impedance import ImpedanceConfig
from qpwipe.behaviours.wiping import WipingConfig
from qpwipe.control.controller import ControllerConfig
from qpwipe.control.solver import SolverSettings
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.realtime.hygiene import RealtimeConfig
from qpwipe.robot.model import PadGeometry, RobotModel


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


def _build(section: str, values: dict[str, Any], problems: Problems,
           extra: dict[str, Any] | None = None,
           accepted: dict[str, SimpleNamespace] | None = None) -> Any | None:
    """The section's dataclass from its values, or None with the problems recorded: unknown
    keys, types, then the dataclass's own checks (a key that fails them alone is named
    alone; what fails only together is named with every key given). ``accepted[section]``
    gets the section's values of the right type over its defaults, for the rules across
    sections."""
    cls = SECTIONS[section]
    known = section_fields(section)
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
        if section not in SECTIONS:
            problems.add(f"[{section}]",
                         f"unknown section; sections are {sorted(SECTIONS)}")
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
        for name in section_fields(section):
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


def scenario_to_toml(scenario: Scenario | None = None) -> str:
    """The scenario (the defaults when None) as a TOML document."""
    return write_toml(scenario_to_dict(scenario if scenario is not None else Scenario()))
