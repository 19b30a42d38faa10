"""The robustness study's grid file: which scenarios to run, as TOML.

A grid names scenario keys (``section.key``, as in ``qpwipe wipe --print-config``) and the
values to give them::

    [base]                        # optional: the scenario every row starts from
    file = "my-scenario.toml"     # optional, relative to the grid file (default: the default
    task.laps = 1                 #   scenario); then any scenario keys

    [[axis]]                      # the axes, combined as a product, in file order
    key = "scene.board_friction"
    label = "mu"                  # optional: the name in row ids and figures (default: the
    values = [0.1, 0.5, 1.0]      #   key's last part)

    [[axis]]
    key = "speed"                 # the one grid key that is no scenario key: a factor on the
    values = [1.0, 2.0]           #   wiping speed (task.lap_duration_s divided by it)

    [[row]]                       # extra single rows, each from the base
    name = "mass-0.9"
    set = { perturbation.mass_scale = 0.9 }

A grid without ``[base]`` starts from the default scenario with ``task.laps = 1``. Every row is a
:class:`~qpwipe.apps.scenario.Scenario` built from the base with
:meth:`~qpwipe.apps.scenario.Scenario.replace_values`, so every value is validated as in a
scenario file; a key the scenario does not have, or a bad value, raises
:class:`~qpwipe.errors.ConfigError` naming the grid, the row or axis, and the key. Whether a
valid scenario is physically feasible (:func:`~qpwipe.apps.scenario.check_feasibility`) is
decided per row: an infeasible row is not a grid error, it is a row the study reports as
refused, with the reason.

``qpwipe study robustness --print-grid`` prints the default grid (:data:`BUILTIN_GRIDS`).
"""

from __future__ import annotations

import itertools
import math
import re
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from qpwipe.apps.scenario import (
    Scenario,
    check_feasibility,
    load_scenario,
    scenario_to_dict,
)
from qpwipe.errors import ConfigError

SPEED_KEY = "speed"
"""The grid key that scales the wiping speed: ``task.lap_duration_s`` is divided by it."""

BUILTIN_GRIDS = ("default", "sweep")
"""The grids shipped in the package (``qpwipe/apps/study/robustness/<name>.toml``)."""

DEFAULT_BASE: Mapping[str, Any] = {"task.laps": 1}
"""The base settings of a grid that has no ``[base]`` table (on the default scenario)."""

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+=-]*$")
_TOP_KEYS = ("base", "axis", "row")
_AXIS_KEYS = ("key", "values", "label", "note")
_ROW_KEYS = ("name", "set", "note")


@dataclass(frozen=True)
class Axis:
    """One axis of the grid.

    Attributes:
        key: ``section.key`` of the scenario, or :data:`SPEED_KEY`.
        values: The values, in order (each one valid for the key).
        label: Short name of the axis in row ids, tables and figures.
        note: Free text from the file.
    """

    key: str
    values: tuple[Any, ...]
    label: str
    note: str = ""


@dataclass(frozen=True)
class ExtraRow:
    """One extra row of the grid: ``settings`` (``section.key`` -> value) on the base."""

    name: str
    settings: Mapping[str, Any]
    note: str = ""


@dataclass(frozen=True)
class Grid:
    """A parsed grid file (see the module docstring).

    Attributes:
        source: Where it came from (a path, or ``builtin:<name>``).
        axes: The product axes, in file order.
        rows: The extra rows.
        base_settings: ``section.key`` -> value applied to the base scenario.
        base_file: The base scenario file (None: the default scenario).
    """

    source: str
    axes: tuple[Axis, ...] = ()
    rows: tuple[ExtraRow, ...] = ()
    base_settings: Mapping[str, Any] = field(default_factory=lambda: dict(DEFAULT_BASE))
    base_file: Path | None = None

    def describe(self) -> dict[str, Any]:
        """The grid as plain data, for ``table.json``."""
        return {
            "source": self.source,
            "base_file": str(self.base_file) if self.base_file is not None else None,
            "base": dict(self.base_settings),
            "axes": [{"key": a.key, "label": a.label, "values": list(a.values), "note": a.note}
                     for a in self.axes],
            "rows": [{"name": r.name, "set": dict(r.settings), "note": r.note}
                     for r in self.rows],
        }


@dataclass(frozen=True)
class GridRow:
    """One scenario of the grid, before a controller is chosen.

    Attributes:
        name: The row's name: the axis labels and values (``"mu0.1-F5-speed1"``) for a
            product row, the file's ``name`` for an extra row.
        kind: ``"product"`` or ``"extra"``.
        values: Axis key -> value (product rows; empty for extra rows).
        settings: Every ``section.key`` (or :data:`SPEED_KEY`) the row sets on the base.
        scenario: The row's scenario, every value validated.
        refused: Why :func:`~qpwipe.apps.scenario.check_feasibility` refuses the scenario
            (None: feasible).
    """

    name: str
    kind: str
    values: Mapping[str, Any]
    settings: Mapping[str, Any]
    scenario: Scenario
    refused: str | None = None


# ------------------------------------------------------------------------------- reading
def builtin_grid_text(name: str = "default") -> str:
    """The TOML text of a grid shipped in the package (one of :data:`BUILTIN_GRIDS`)."""
    if name not in BUILTIN_GRIDS:
        raise ConfigError(f"unknown built-in grid {name!r}; built-in grids: {BUILTIN_GRIDS}")
    return (resources.files("qpwipe.apps.study.robustness") / f"{name}.toml").read_text()


def load_grid(where: str | Path | None = None) -> Grid:
    """Read a grid: a TOML file, or the name of a built-in grid (None: ``"default"``)."""
    if where is None:
        where = "default"
    path = Path(where)
    if path.is_file():
        try:
            text = path.read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read grid file {str(path)!r}: {exc}") from exc
        return parse_grid(text, str(path), path.parent)
    if str(where) in BUILTIN_GRIDS:
        return parse_grid(builtin_grid_text(str(where)), f"builtin:{where}", None)
    raise ConfigError(f"no grid file {str(where)!r} (built-in grids: {', '.join(BUILTIN_GRIDS)})")


def _flatten(table: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``{"task": {"laps": 1}}`` and ``{"task.laps": 1}`` both as ``{"task.laps": 1}``."""
    out: dict[str, Any] = {}

    def walk(prefix: tuple[str, ...], value: Any) -> None:
        if isinstance(value, Mapping):
            for k, v in value.items():
                walk((*prefix, *str(k).split(".")), v)
            return
        key = ".".join(prefix)
        if len(prefix) != 2 and key != SPEED_KEY:
            raise ConfigError(f"{where}: {key!r} is not a scenario key (section.key) "
                              f"nor {SPEED_KEY!r}")
        if key in out:
            raise ConfigError(f"{where}: {key} is set twice")
        out[key] = value

    for k, v in table.items():
        walk(tuple(str(k).split(".")), v)
    return out


def _check_keys(table: Mapping[str, Any], allowed: Sequence[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ConfigError(f"{where}: unknown entry {key!r}; valid: {list(allowed)}")


def _value_text(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float):
        return f"{value:g}"
    if isinstance(value, list | tuple):
        return "_".join(_value_text(v) for v in value)
    return str(value)


def parse_grid(text: str, source: str = "<grid>", base_dir: Path | None = None) -> Grid:
    """Parse a grid document (see the module docstring) and validate every value against the
    base scenario; raises :class:`~qpwipe.errors.ConfigError` naming what is wrong."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"grid {source}: not valid TOML: {exc}") from exc
    _check_keys(data, _TOP_KEYS, f"grid {source}")
    base_file: Path | None = None
    base_settings: dict[str, Any] = dict(DEFAULT_BASE)
    if "base" in data:
        base = dict(data["base"])
        file = base.pop("file", None)
        if file is not None:
            if not isinstance(file, str):
                raise ConfigError(f"grid {source}: [base] file must be a path string")
            base_file = Path(file) if base_dir is None else base_dir / file
        base_settings = _flatten(base, f"grid {source} [base]")
    axes = []
    for i, raw in enumerate(data.get("axis", [])):
        where = f"grid {source}, axis {i + 1}"
        _check_keys(raw, _AXIS_KEYS, where)
        key = raw.get("key")
        if not isinstance(key, str) or (len(key.split(".")) != 2 and key != SPEED_KEY):
            raise ConfigError(f"{where}: key must be a scenario key 'section.key' or "
                              f"{SPEED_KEY!r}, got {key!r}")
        values = raw.get("values")
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where} ({key}): values must be a non-empty list")
        label = raw.get("label", key.split(".")[-1])
        if not isinstance(label, str) or not _NAME.match(label):
            raise ConfigError(f"{where} ({key}): label must be a plain name, got {label!r}")
        texts = [_value_text(v) for v in values]
        if len(set(texts)) != len(texts):
            raise ConfigError(f"{where} ({key}): values repeat: {values}")
        axes.append(Axis(key, tuple(values), label, str(raw.get("note", ""))))
    if len({a.key for a in axes}) != len(axes):
        raise ConfigError(f"grid {source}: an axis key appears twice")
    rows = []
    for i, raw in enumerate(data.get("row", [])):
        where = f"grid {source}, row {i + 1}"
        _check_keys(raw, _ROW_KEYS, where)
        name = raw.get("name")
        if not isinstance(name, str) or not _NAME.match(name):
            raise ConfigError(f"{where}: name must be a plain name ([A-Za-z0-9._+=-]), "
                              f"got {name!r}")
        settings = raw.get("set", {})
        if not isinstance(settings, Mapping) or not settings:
            raise ConfigError(f"{where} ({name}): set must be a non-empty table of keys")
        rows.append(ExtraRow(name, _flatten(settings, f"{where} ({name})"),
                             str(raw.get("note", ""))))
    grid = Grid(source, tuple(axes), tuple(rows), base_settings, base_file)
    _validate(grid)
    return grid


# ------------------------------------------------------------------------------ building
def apply_settings(base: Scenario, settings: Mapping[str, Any], where: str) -> Scenario:
    """``base`` with ``settings`` (``section.key`` -> value, and :data:`SPEED_KEY`) applied
    with :meth:`~qpwipe.apps.scenario.Scenario.replace_values`, section by section (feasibility not
    checked); raises :class:`~qpwipe.errors.ConfigError` naming ``where`` and the key."""
    sections = scenario_to_dict(base)
    by_section: dict[str, dict[str, Any]] = {}
    speed = None
    for key, value in settings.items():
        if key == SPEED_KEY:
            speed = value
            continue
        section, name = key.split(".")
        if section not in sections:
            raise ConfigError(f"{where}: unknown key {key}: the scenario has no section "
                              f"[{section}] (sections: {sorted(sections)})")
        by_section.setdefault(section, {})[name] = value
    scenario = base
    for section, values in by_section.items():
        try:
            scenario = scenario.replace_values(section, values, feasibility=False)
        except ConfigError as exc:  # its message names each key and what is wrong with it
            raise ConfigError(f"{where}: {exc}") from exc
    if speed is not None:
        if (isinstance(speed, bool) or not isinstance(speed, int | float)
                or not math.isfinite(speed) or speed <= 0.0):
            raise ConfigError(f"{where}: {SPEED_KEY} must be a number > 0 (a factor on the "
                              f"wiping speed), got {speed!r}")
        lap = scenario.task.lap_duration_s / float(speed)
        try:
            scenario = scenario.replace_values("task", {"lap_duration_s": lap}, feasibility=False)
        except ConfigError as exc:
            raise ConfigError(f"{where}: {SPEED_KEY} = {speed!r}: {exc}") from exc
    return scenario


def base_scenario(grid: Grid) -> Scenario:
    """The scenario every row of ``grid`` starts from (checked for the study's needs)."""
    try:
        scenario = load_scenario(grid.base_file)
    except ConfigError as exc:
        raise ConfigError(f"grid {grid.source}: [base] file: {exc}") from exc
    scenario = apply_settings(scenario, grid.base_settings, f"grid {grid.source} [base]")
    if scenario.run.backend != "sim":
        raise ConfigError(f"grid {grid.source}: the robustness study runs in simulation; "
                          f"run.backend must be 'sim', got {scenario.run.backend!r}")
    return scenario


def _validate(grid: Grid) -> None:
    """Every axis value alone and every extra row on the base: errors name the key."""
    base = base_scenario(grid)
    for axis in grid.axes:
        for value in axis.values:
            apply_settings(base, {axis.key: value},
                           f"grid {grid.source}, axis {axis.key} value {value!r}")
    for row in grid.rows:
        apply_settings(base, row.settings, f"grid {grid.source}, row {row.name}")


def _refusal(scenario: Scenario) -> str | None:
    try:
        check_feasibility(scenario)
    except ConfigError as exc:
        return str(exc)
    return None


def product_row_name(grid: Grid, combo: Sequence[Any]) -> str:
    """The name of the product row with the axis values ``combo`` (in axis order):
    ``"mu0.1-F5-speed1"``."""
    name = "-".join(f"{a.label}{_value_text(v)}" for a, v in zip(grid.axes, combo, strict=True))
    return re.sub(r"[^A-Za-z0-9._+=-]", "_", name)


def grid_rows(grid: Grid, refusals: bool = True) -> list[GridRow]:
    """Every row of ``grid``: the product of the axes in file order (the last axis fastest),
    then the extra rows; raises :class:`~qpwipe.errors.ConfigError` when two rows share a
    name or a combination of values is invalid. With ``refusals`` (default) each row's
    :attr:`GridRow.refused` is decided (:func:`~qpwipe.apps.scenario.check_feasibility`
    plans the row's motions: about half a second a row); without, it is None."""
    base = base_scenario(grid)
    rows: list[GridRow] = []
    if grid.axes:
        for combo in itertools.product(*(a.values for a in grid.axes)):
            values = {a.key: v for a, v in zip(grid.axes, combo, strict=True)}
            name = product_row_name(grid, combo)
            settings = {**values}
            scenario = apply_settings(base, settings, f"grid {grid.source}, row {name}")
            rows.append(GridRow(name, "product", values, settings, scenario,
                                _refusal(scenario) if refusals else None))
    for extra in grid.rows:
        scenario = apply_settings(base, extra.settings, f"grid {grid.source}, row {extra.name}")
        rows.append(GridRow(extra.name, "extra", {}, dict(extra.settings), scenario,
                            _refusal(scenario) if refusals else None))
    seen: dict[str, int] = {}
    for i, row in enumerate(rows):
        if row.name in seen:
            raise ConfigError(f"grid {grid.source}: two rows are named {row.name!r}")
        seen[row.name] = i
    return rows
