"""The robustness study's table: one row per scenario and controller, every metric, the targets
each one missed; written as ``table.json`` and ``table.md`` (atomically, again after every row
that arrives, so the files always hold every finished row)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpwipe.apps.files import atomic_write, write_json
from qpwipe.apps.study.robustness.grid import Grid, GridRow
from qpwipe.apps.study.robustness.row import RowTask
from qpwipe.apps.study.robustness.targets import check_row, path_covers_ink

PENDING = "pending"
"""Status of a row whose result has not arrived (``not run: ...`` once the study ended)."""


@dataclass(frozen=True)
class PlannedRow:
    """A grid row for one controller, as the study plans it.

    Attributes:
        task: What the worker gets.
        row: The grid row.
        controller: ``"qp"`` or ``"impedance"``.
    """

    task: RowTask
    row: GridRow
    controller: str

    @property
    def row_id(self) -> str:
        """``<controller>-<row name>``."""
        return self.task.row_id


def table_row(planned: PlannedRow, result: Mapping[str, Any] | None) -> dict[str, Any]:
    """The table's row for ``planned`` and its :func:`~.row.run_row` result (None: pending):
    the settings, the status, ``passed``, the targets ``missed``, every check, the metrics and
    measures."""
    row = planned.row
    setpoint = float(row.scenario.task.wipe_force_n)
    out: dict[str, Any] = {
        "id": planned.row_id, "row": row.name, "controller": planned.controller,
        "kind": row.kind, "values": dict(row.values), "settings": dict(row.settings),
        "setpoint_n": setpoint, "covers_ink": path_covers_ink(row.scenario),
    }
    if result is None:
        out.update(status=PENDING, passed=False, missed=[], checks={}, metrics={},
                   measures={})
        return out
    status = str(result["status"])
    metrics = dict(result.get("metrics") or {})
    out["status"] = status
    if metrics:
        check = check_row(metrics, setpoint, out["covers_ink"])
        out.update(passed=check.passed, missed=list(check.missed),
                   checks={k: dict(v) for k, v in check.checks.items()},
                   force_source=check.force_source)
    else:  # refused, failed or never ran: no metrics to hold to the targets
        out.update(passed=False, missed=[status.split(":")[0]], checks={})
    out.update(metrics=metrics, measures=dict(result.get("measures") or {}),
               wall_s=round(float(result.get("wall_s") or 0.0), 2),
               worker=result.get("worker"))
    if result.get("error_detail"):
        out["error_detail"] = result["error_detail"]
    return out


def pass_counts(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]
                ) -> dict[str, dict[str, int]]:
    """Per controller: ``passed``, ``finished`` (a result arrived) and ``total`` rows."""
    counts = {}
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        counts[c] = {"passed": sum(1 for r in mine if r["passed"]),
                     "finished": sum(1 for r in mine if r["status"] != PENDING
                                     and not r["status"].startswith("not run")),
                     "total": len(mine)}
    return counts


def _num(value: Any, fmt: str = ".3g") -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return format(value, fmt)
    return str(value)


def _checked(row: Mapping[str, Any], target: str, fmt: str = ".3g") -> str:
    check = row.get("checks", {}).get(target)
    if check is None:
        return "-"
    text = _num(check["value"], fmt)
    return text if check["ok"] else f"**{text}**"


def _result(row: Mapping[str, Any]) -> str:
    status = str(row["status"])
    if status == PENDING or status.startswith("not run"):
        return status
    if row["passed"]:
        return "pass"
    missed = ", ".join(row["missed"])
    if status.startswith(("refused", "failed")):
        return f"{status}".replace("|", "/").replace("\n", " ")
    return f"FAIL: {missed}" + ("" if status == "ok" else f" ({status})")


def format_table(grid: Grid, rows: Sequence[Mapping[str, Any]], controller: str) -> str:
    """The Markdown table of one controller's rows (misses in bold)."""
    labels = [a.label for a in grid.axes]
    header = ["row", *labels, "RMS [mm]", "max [mm]", "F err [N] (bound)", "lost [ms]",
              "approach peak [N] (bound)", "limit viol.", "solver fail.", "coverage",
              "result"]
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    for row in rows:
        if row["controller"] != controller:
            continue
        axis_cells = [_num(row["values"].get(a.key), "g") if row["kind"] == "product" else "-"
                      for a in grid.axes]
        checks = row.get("checks", {})
        f_bound = checks.get("force_rms_error", {}).get("bound")
        p_bound = checks.get("approach_peak_force", {}).get("bound")
        cells = [
            row["row"], *axis_cells,
            _checked(row, "tracking_rms_mm"), _checked(row, "tracking_max_mm"),
            _checked(row, "force_rms_error") + (f" ({f_bound:g})" if f_bound else ""),
            _checked(row, "contact_lost_ms", ".0f"),
            _checked(row, "approach_peak_force") + (f" ({p_bound:g})" if p_bound else ""),
            _checked(row, "limit_violations", "d"), _checked(row, "solver_failures", "d"),
            _checked(row, "coverage", ".3f") if "coverage" in checks else (
                _num(row.get("metrics", {}).get("coverage"), ".3f") + " (n/a)"),
            _result(row),
        ]
        lines.append("| " + " | ".join(c.replace("|", "/") for c in cells) + " |")
    return "\n".join(lines)


def write_tables(out: Path, grid: Grid, rows: Sequence[Mapping[str, Any]],
                 controllers: Sequence[str], info: Mapping[str, Any]) -> None:
    """Write ``table.json`` (the grid, the targets, the counts and every row) and
    ``table.md`` (one table per controller) into ``out``."""
    counts = pass_counts(rows, controllers)
    sources = sorted({r["force_source"] for r in rows if "force_source" in r})
    doc = {"study": "robustness", **info, "grid": grid.describe(), "controllers":
           list(controllers), "counts": counts, "force_source": sources,
           "targets": _TARGET_TEXT, "rows": list(rows)}
    write_json(out / "table.json", doc)
    lines = ["# qpwipe study robustness", ""]
    for key in ("command", "started", "cluster", "wall_time_s", "interrupted"):
        if key in info:
            lines.append(f"- {key}: {info[key]}")
    lines.append(f"- grid: {grid.source} ({len(grid.axes)} axes, {len(grid.rows)} extra rows)")
    lines.append("- force error held to: " + (", ".join(
        "the true contact force" if s == "true" else "the measured force signal"
        for s in sources) or "-"))
    lines.append("- " + "; ".join(f"{c}: {n['passed']} of {n['total']} rows pass"
                                  f" ({n['finished']} finished)" for c, n in counts.items()))
    lines.extend(["", "Targets: " + "; ".join(_TARGET_TEXT.values()) +
                  ". Values that miss their target are in bold.", ""])
    for c in controllers:
        n = counts[c]
        lines.extend([f"## {c}: {n['passed']} of {n['total']} pass", "",
                      format_table(grid, rows, c), ""])
    text = "\n".join(lines)
    atomic_write(out / "table.md", lambda p: p.write_text(text))


_TARGET_TEXT = {
    "tracking_rms_mm": "tracking_rms_mm <= 1.0",
    "tracking_max_mm": "tracking_max_mm <= 3.0",
    "force_rms_error": "force RMS error <= max(1.0, 0.1 x setpoint) N (the true force where "
                       "known)",
    "contact_lost_ms": "contact_lost_ms == 0",
    "approach_peak_force": "approach_peak_force_n <= 1.5 x setpoint",
    "limit_violations": "limit_violations == 0",
    "solver_failures": "solver_failures == 0",
    "coverage": "coverage >= 0.95 where the path covers the ink",
    "completed": "the task completed",
}
