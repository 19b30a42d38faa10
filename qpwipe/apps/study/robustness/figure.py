"""The robustness study's figure: where each controller holds.

One line of panels per controller: the product rows as a grid of cells over the first two axes
(friction across, force up, in the default grid), one panel per value of the remaining axes
(speed), and the extra rows as a strip at the end. A cell is green when the row met every
target, red with the missed targets' short names when it did not, grey when it has no result.
Matplotlib (headless Agg) is imported when the figure is drawn.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from qpwipe.apps.files import atomic_write
from qpwipe.apps.study.robustness.grid import Grid, product_row_name
from qpwipe.apps.study.robustness.table import PENDING
from qpwipe.apps.study.robustness.targets import row_targets

PASS_COLOUR = "#4daf4a"
FAIL_COLOUR = "#e41a1c"
NONE_COLOUR = "#bdbdbd"
FIGURE_DPI = 100

_SHORT = {t.name: t.short for t in row_targets(10.0)}


def _cell(row: Mapping[str, Any] | None) -> tuple[str, str]:
    """(colour, text) of one row's cell."""
    if row is None:
        return NONE_COLOUR, ""
    status = str(row["status"])
    if status == PENDING or status.startswith("not run"):
        return NONE_COLOUR, "not run"
    if row["passed"]:
        return PASS_COLOUR, "ok"
    if status.startswith(("refused", "failed")):
        return FAIL_COLOUR, status.split(":")[0]
    missed = [_SHORT.get(m, m) for m in row["missed"]]
    if len(missed) > 3:
        missed = [*missed[:2], f"+{len(missed) - 2}"]
    return FAIL_COLOUR, "\n".join(missed)


def _draw_cells(ax: Any, cells: list[list[tuple[str, str]]], xticks: Sequence[str],
                yticks: Sequence[str]) -> None:
    from matplotlib.patches import Rectangle

    for j, line in enumerate(cells):
        for i, (colour, text) in enumerate(line):
            ax.add_patch(Rectangle((i, j), 1, 1, facecolor=colour, edgecolor="white", lw=2))
            ax.text(i + 0.5, j + 0.5, text, ha="center", va="center", fontsize=7,
                    color="white" if colour != NONE_COLOUR else "black")
    ax.set_xlim(0, max(1, len(xticks)))
    ax.set_ylim(0, max(1, len(yticks)))
    ax.set_xticks([i + 0.5 for i in range(len(xticks))], xticks, fontsize=8)
    ax.set_yticks([j + 0.5 for j in range(len(yticks))], yticks, fontsize=8)
    ax.tick_params(length=0)
    for spine in ax.spines.values():
        spine.set_visible(False)


def plot_robustness(path: Path, grid: Grid, rows: Sequence[Mapping[str, Any]],
                    controllers: Sequence[str]) -> Path:
    """Draw the figure (see the module docstring) into ``path`` (PNG, atomically)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_key = {(r["controller"], r["row"]): r for r in rows}
    axes = grid.axes
    x_axis = axes[0] if axes else None
    y_axis = axes[1] if len(axes) > 1 else None
    rest = axes[2:]
    panels = list(itertools.product(*(a.values for a in rest))) if axes else []
    extras = [r.name for r in grid.rows]
    n_x = len(x_axis.values) if x_axis else 0
    n_y = len(y_axis.values) if y_axis else 1
    ratios = [max(n_x, 1)] * len(panels) + ([max(len(extras), 1)] if extras else [])
    ncols = len(ratios)
    if ncols == 0:
        raise ValueError("the grid has no rows to draw")
    width = max(5.0, 1.0 + 0.75 * sum(ratios) + 0.6 * ncols)
    height = 0.9 + (0.6 * n_y + 1.2) * len(controllers)
    fig = plt.figure(figsize=(width, height))
    spec = fig.add_gridspec(len(controllers), ncols, width_ratios=ratios)
    for ci, controller in enumerate(controllers):
        for pi, combo in enumerate(panels):
            ax = fig.add_subplot(spec[ci, pi])
            cells = []
            for yv in (y_axis.values if y_axis else (None,)):
                line = []
                for xv in x_axis.values if x_axis else ():
                    values = {x_axis.key: xv} if x_axis else {}
                    if y_axis:
                        values[y_axis.key] = yv
                    values.update({a.key: v for a, v in zip(rest, combo, strict=True)})
                    name = _product_name(grid, values)
                    line.append(_cell(by_key.get((controller, name))))
                cells.append(line)
            _draw_cells(ax, cells, [f"{v:g}" if isinstance(v, float) else str(v)
                                    for v in (x_axis.values if x_axis else ())],
                        [f"{v:g}" if isinstance(v, float) else str(v)
                         for v in (y_axis.values if y_axis else ())])
            title = ", ".join(f"{a.label} {v:g}" if isinstance(v, float) else f"{a.label} {v}"
                              for a, v in zip(rest, combo, strict=True))
            ax.set_title(f"{controller}" + (f": {title}" if title else ""), fontsize=9)
            if x_axis:
                ax.set_xlabel(f"{x_axis.label} ({x_axis.key})", fontsize=8)
            if y_axis and pi == 0:
                ax.set_ylabel(f"{y_axis.label} ({y_axis.key})", fontsize=8)
        if extras:
            ax = fig.add_subplot(spec[ci, len(panels)])
            line = [_cell(by_key.get((controller, name))) for name in extras]
            _draw_cells(ax, [line], extras, [])
            ax.set_xticks([i + 0.5 for i in range(len(extras))], extras, fontsize=7,
                          rotation=30, ha="right")
            ax.set_title(f"{controller}: extra rows", fontsize=9)
    counts = []
    for c in controllers:
        mine = [r for r in rows if r["controller"] == c]
        counts.append(f"{c} {sum(1 for r in mine if r['passed'])}/{len(mine)}")
    fig.suptitle(f"Where each controller holds: {grid.source}\ngreen: every target met; red: "
                 f"the targets missed. Rows passed: {', '.join(counts)}", fontsize=8)
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=FIGURE_DPI, format="png"))
    plt.close(fig)
    return path


def _product_name(grid: Grid, values: Mapping[str, Any]) -> str:
    """The name :func:`~.grid.grid_rows` gives the product row of ``values``."""
    return product_row_name(grid, [values[a.key] for a in grid.axes])
