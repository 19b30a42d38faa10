"""``qpwipe study robustness``: a grid of scenarios, run on Dask, held to the targets.

The parts: :mod:`~qpwipe.apps.study.robustness.grid` (the grid file: axes, extra rows, the
scenarios they make), :mod:`~qpwipe.apps.study.robustness.targets` (the targets, scaled by each
row's force setpoint), :mod:`~qpwipe.apps.study.robustness.row` (one row, as a worker runs it),
:mod:`~qpwipe.apps.study.robustness.engine` (a local or an existing Dask cluster, or this
process), :mod:`~qpwipe.apps.study.robustness.table` and
:mod:`~qpwipe.apps.study.robustness.figure` (the outputs) and
:mod:`~qpwipe.apps.study.robustness.run` (the whole study). The grids shipped with qpwipe are
``default.toml`` (the issue's grid) and ``sweep.toml`` (friction, mass and speed, two laps).
See docs/robustness.md.
"""

from qpwipe.apps.study.robustness.engine import (
    Cluster,
    DaskUnavailable,
    dask_client,
    run_in_process,
    run_on_dask,
)
from qpwipe.apps.study.robustness.grid import (
    BUILTIN_GRIDS,
    SPEED_KEY,
    Axis,
    ExtraRow,
    Grid,
    GridRow,
    apply_settings,
    builtin_grid_text,
    grid_rows,
    load_grid,
    parse_grid,
)
from qpwipe.apps.study.robustness.row import RowTask, run_row
from qpwipe.apps.study.robustness.run import (
    CONTROLLERS,
    RobustnessResult,
    plan_rows,
    run_robustness,
)
from qpwipe.apps.study.robustness.table import format_table, table_row, write_tables
from qpwipe.apps.study.robustness.targets import (
    RowCheck,
    Target,
    check_row,
    force_metric,
    path_covers_ink,
    row_targets,
)

__all__ = [
    "BUILTIN_GRIDS",
    "CONTROLLERS",
    "SPEED_KEY",
    "Axis",
    "Cluster",
    "DaskUnavailable",
    "ExtraRow",
    "Grid",
    "GridRow",
    "RobustnessResult",
    "RowCheck",
    "RowTask",
    "Target",
    "apply_settings",
    "builtin_grid_text",
    "check_row",
    "dask_client",
    "force_metric",
    "format_table",
    "grid_rows",
    "load_grid",
    "parse_grid",
    "path_covers_ink",
    "plan_rows",
    "row_targets",
    "run_in_process",
    "run_on_dask",
    "run_robustness",
    "run_row",
    "table_row",
    "write_tables",
]
