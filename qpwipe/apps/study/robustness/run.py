"""The whole robustness study: plan the grid's rows, run them (Dask or in-process), write every
result as it arrives, draw the figure.

The output folder::

    DIR/table.json, DIR/table.md   every row (pending ones marked), rewritten after each result
    DIR/robustness.png             where each controller holds (at the end)
    DIR/rows/<row-id>/row.json     the row: settings, status, checks, metrics, measures and its
                                   scenario, written by this process when the result arrives
    DIR/rows/<row-id>/...          with row files: the worker's log.npz, metrics.json,
                                   scenario.toml and the wipe job's figures

A crash or Ctrl-C keeps every finished row (its ``row.json`` and the tables); ``resume`` reuses
each ``row.json`` whose scenario is the row's own and that has a result, and runs only the rest.
"""

from __future__ import annotations

import datetime as _dt
import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from qpwipe.apps.files import write_json
from qpwipe.apps.scenario import scenario_to_dict
from qpwipe.apps.study.robustness.engine import (
    dask_client,
    default_worker_count,
    run_in_process,
    run_on_dask,
)
from qpwipe.apps.study.robustness.figure import plot_robustness
from qpwipe.apps.study.robustness.grid import Grid, grid_rows
from qpwipe.apps.study.robustness.row import RowTask, failed_result
from qpwipe.apps.study.robustness.table import (
    PENDING,
    PlannedRow,
    pass_counts,
    table_row,
    write_tables,
)
from qpwipe.errors import QpwipeValueError

CONTROLLERS = ("qp", "impedance")
"""The controllers the study runs every row with, by default."""

ROW_FILE = "row.json"


@dataclass
class RobustnessResult:
    """What :func:`run_robustness` returns.

    Attributes:
        out: The output folder.
        rows: The table's rows (grid order, controller by controller).
        counts: Per controller: ``passed``, ``finished`` and ``total`` rows.
        wall_time_s: Wall time of the study [s].
        cluster: Where the rows ran.
        figure: The figure's path (None when not drawn).
    """

    out: Path
    rows: list[dict[str, Any]]
    counts: dict[str, dict[str, int]]
    wall_time_s: float
    cluster: str
    figure: Path | None


def plan_rows(grid: Grid, controllers: Sequence[str], out: Path, row_files: bool = False,
              figures: bool = True) -> list[PlannedRow]:
    """Every grid row for every controller (controller by controller, grid order); raises
    :class:`~qpwipe.errors.ConfigError` for a bad grid before anything runs."""
    for c in controllers:
        if c not in CONTROLLERS:
            raise QpwipeValueError(f"controller must be one of {CONTROLLERS}, got {c!r}")
    if not controllers:
        raise QpwipeValueError("no controller to run")
    rows = grid_rows(grid)
    planned = []
    for controller in controllers:
        for row in rows:
            scenario = row.scenario.replace_values("run", {"controller": controller},
                                                     feasibility=False)
            row_id = f"{controller}-{row.name}"
            # absolute: a worker's working folder is its own
            folder = str(out.resolve() / "rows" / row_id) if row_files else None
            task = RowTask(row_id, scenario_to_dict(scenario), folder, figures)
            planned.append(PlannedRow(task, row, controller))
    return planned


def _plain(data: Any) -> Any:
    return json.loads(json.dumps(data, default=str))


def _saved_result(out: Path, planned: PlannedRow) -> dict[str, Any] | None:
    """The finished result saved in ``rows/<id>/row.json`` for this very scenario, if any."""
    path = out / "rows" / planned.row_id / ROW_FILE
    try:
        saved = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    status = str(saved.get("status", ""))
    if (saved.get("scenario") != _plain(planned.task.scenario) or status == PENDING
            or status.startswith(("failed", "not run"))):
        return None
    return {"row_id": planned.row_id, "status": status, "metrics": saved.get("metrics", {}),
            "measures": saved.get("measures", {}), "wall_s": saved.get("wall_s", 0.0),
            "worker": saved.get("worker"), "error_detail": saved.get("error_detail")}


class _Progress:
    """One progress line per arriving row; rewritten in place on a terminal."""

    def __init__(self, total: int, stream: TextIO | None) -> None:
        self.total = total
        self.stream = stream
        self.tty = bool(stream is not None and getattr(stream, "isatty", lambda: False)())
        self.start = time.perf_counter()
        self.done = 0

    def say(self, text: str) -> None:
        if self.stream is None:
            return
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(text + "\n")
        self.stream.flush()

    def arrived(self, row: Mapping[str, Any], counts: Mapping[str, Mapping[str, int]]) -> None:
        self.done += 1
        if self.stream is None:
            return
        verdict = "pass" if row["passed"] else "FAIL " + ",".join(row["missed"])
        tally = ", ".join(f"{c} {n['passed']}/{n['finished']} pass" for c, n in counts.items())
        line = (f"[{self.done}/{self.total}] {row['id']:30s} {verdict[:40]:40s} "
                f"{row.get('wall_s', 0.0):6.1f} s | {tally} | "
                f"{time.perf_counter() - self.start:.0f} s")
        if self.tty:
            self.stream.write("\r\033[K" + line)
            if self.done == self.total:
                self.stream.write("\n")
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.stream is not None and self.tty and 0 < self.done < self.total:
            self.stream.write("\n")
            self.stream.flush()


class _Collector:
    """The study's results as they arrive: each row's file and the tables, rewritten."""

    def __init__(self, out: Path, grid: Grid, planned: Sequence[PlannedRow],
                 controllers: Sequence[str], info: dict[str, Any], progress: _Progress) -> None:
        self.out, self.grid, self.planned, self.controllers = out, grid, planned, controllers
        self.info = info
        self.progress = progress
        self.by_id = {p.row_id: p for p in planned}
        self.rows = {p.row_id: table_row(p, None) for p in planned}

    def add(self, task: RowTask, result: Mapping[str, Any], quiet: bool = False) -> None:
        planned = self.by_id[task.row_id]
        row = table_row(planned, result)
        self.rows[task.row_id] = row
        write_json(self.out / "rows" / task.row_id / ROW_FILE,
                   {**row, "scenario": task.scenario})
        self.write()
        if not quiet:
            self.progress.arrived(row, self.counts())

    def counts(self) -> dict[str, dict[str, int]]:
        return pass_counts(list(self.rows.values()), self.controllers)

    def ordered(self) -> list[dict[str, Any]]:
        return [self.rows[p.row_id] for p in self.planned]

    def write(self) -> None:
        write_tables(self.out, self.grid, self.ordered(), self.controllers, self.info)


def run_robustness(grid: Grid, out: str | Path, controllers: Sequence[str] = CONTROLLERS, *,
                   scheduler: str | None = None, workers: int | None = None,
                   in_process: bool = False, row_files: bool = False, figures: bool = True,
                   resume: bool = False, progress: TextIO | None = None,
                   info: Mapping[str, Any] | None = None,
                   timeout_s: float | None = None) -> RobustnessResult:
    """Run the grid for each controller and write the study's folder (module docstring).

    Args:
        grid: The grid (:func:`~qpwipe.apps.study.robustness.grid.load_grid`).
        out: Output folder.
        controllers: ``"qp"`` and/or ``"impedance"``.
        scheduler: An existing Dask cluster's scheduler address (``tcp://host:port``); None:
            a local cluster of ``workers`` processes.
        workers: Worker processes of the local cluster (None: one per core, at most one per
            row).
        in_process: Run the rows here, one after the other, without Dask.
        row_files: Have the worker write each row's log and figures into
            ``DIR/rows/<row-id>/``.
        figures: Draw the study's figure (and, with ``row_files``, the wipe job's figures).
        resume: Reuse the finished rows already in ``out`` (same scenario).
        progress: Where the progress lines go (None: silent).
        info: Extra entries for ``table.json`` (the command line...).
        timeout_s: Give up on the grid after this long [s] (None: no limit).

    Returns:
        The :class:`RobustnessResult`. Ctrl-C keeps what finished (the rows not run are
        marked ``not run: interrupted``), draws the figure, then re-raises.
    """
    out_dir = Path(out)
    planned = plan_rows(grid, controllers, out_dir, row_files, figures)
    out_dir.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    meta: dict[str, Any] = {"started": _dt.datetime.now().isoformat(timespec="seconds"),
                            **(info or {})}
    bar = _Progress(len(planned), progress)
    collector = _Collector(out_dir, grid, planned, controllers, meta, bar)
    todo: list[RowTask] = []
    for p in planned:
        saved = _saved_result(out_dir, p) if resume else None
        if saved is not None:
            collector.add(p.task, saved, quiet=True)
        elif p.row.refused is not None:
            collector.add(p.task, failed_result(p.row_id, f"refused: {p.row.refused}"),
                          quiet=True)
        else:
            todo.append(p.task)
    bar.total = len(todo)
    reused = len(planned) - len(todo)
    interrupted = False
    cluster_text = "in this process" if in_process else ""
    meta["cluster"] = cluster_text or "starting"
    collector.write()
    try:
        if not todo:
            cluster_text = cluster_text or "nothing to run"
        elif in_process:
            bar.say(f"{len(todo)} rows in this process ({reused} reused or refused)")
            run_in_process(todo, collector.add)
        else:
            n = workers if workers is not None or scheduler is not None else (
                default_worker_count(len(todo)))
            with dask_client(scheduler, n) as cluster:
                cluster_text = cluster.description
                meta["cluster"] = cluster_text
                meta["workers"] = list(cluster.workers)
                bar.say(f"{len(todo)} rows on {cluster_text} ({reused} reused or refused)")
                run_on_dask(cluster, todo, collector.add, timeout_s)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
        why = "not run: interrupted" if interrupted else "not run: lost"
        for p in planned:
            if collector.rows[p.row_id]["status"] == PENDING:
                collector.rows[p.row_id].update(status=why, missed=["not run"])
        wall = time.perf_counter() - start
        meta.update(cluster=cluster_text, wall_time_s=round(wall, 1), interrupted=interrupted)
        collector.write()
        figure = None
        rows = collector.ordered()
        if figures:
            try:
                figure = plot_robustness(out_dir / "robustness.png", grid, rows, controllers)
            except Exception as exc:  # a figure must not lose the table
                meta["figure_error"] = f"{type(exc).__name__}: {exc}"
                collector.write()
    if interrupted:
        raise KeyboardInterrupt
    return RobustnessResult(out_dir, rows, collector.counts(), wall, cluster_text, figure)
