"""The scenario's tables: which settings object each section builds (:data:`SECTIONS`), the
keys a file may set (:func:`section_fields`), and the tables written as TOML
(:func:`write_toml`, from :func:`qpwipe.apps.scenario.scenario_to_dict`): the format
``qpwipe wipe --print-config`` prints and a run folder's ``scenario.toml`` holds.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from qpwipe.apps.ink_section import InkConfig
from qpwipe.apps.scenario_sections import BoardConfig, OutputConfig, RobotConfig, RunConfig
from qpwipe.backends.mujoco.config import ForceSensorConfig, Perturbation, SceneConfig
from qpwipe.baselines.impedance import ImpedanceConfig
from qpwipe.behaviours.wiping import WipingConfig
from qpwipe.control.controller import ControllerConfig
from qpwipe.control.solver import SolverSettings
from qpwipe.errors import ConfigError
from qpwipe.realtime.hygiene import RealtimeConfig
from qpwipe.robot.model import PadGeometry

SECTIONS: dict[str, type] = {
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
NESTED = {
    ("controller", "solver"): "solver",
    ("scene", "pad"): "pad",
    ("scene", "perturbation"): "perturbation",
}
SKIPPED = {("scene", "ink_area"), ("scene", "ink_mask"), ("scene", "ink_cell_m"),
            ("scene", "robot")}
"""Scene fields a file does not set: the ink comes from ``[ink]`` (its cell side too),
``scene.robot`` is ``[robot] model``."""


def section_fields(section: str) -> dict[str, dataclasses.Field[Any]]:
    """The fields of ``section``'s settings object that a file may set."""
    cls = SECTIONS[section]
    return {
        f.name: f
        for f in dataclasses.fields(cls)
        if (section, f.name) not in NESTED and (section, f.name) not in SKIPPED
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


def write_toml(data: dict[str, dict[str, Any]]) -> str:
    """A scenario's tables (:func:`qpwipe.apps.scenario.scenario_to_dict`) as a TOML document,
    each section's notes included."""
    lines = ["# qpwipe wiping scenario: units are m, s, N, rad (see qpwipe/apps/scenario.py)"]
    for section, values in data.items():
        lines.append("")
        lines.append(f"[{section}]")
        lines.extend(SECTION_NOTES.get(section, ()))
        for key, value in values.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


SECTION_NOTES = {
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


__all__ = ["NESTED", "SECTIONS", "SECTION_NOTES", "SKIPPED", "section_fields",
           "write_toml"]
