"""One row of the robustness study, as a Dask worker (or the caller) runs it.

A :class:`RowTask` is plain data (the scenario as TOML-able tables, a few flags), so it pickles
small; :func:`run_row` is a module-level function, sent to a worker by reference: the worker
must be able to ``import qpwipe`` (a worker of an external cluster needs qpwipe installed in its
own environment). It returns only the row's metrics and measures, a few kilobytes, never the
log: the log and the run's figures are written by the worker itself into
:attr:`RowTask.out_dir` when one is given (``DIR/rows/<row-id>/`` on the worker's file system).
"""

from __future__ import annotations

import os
import socket
import time
import traceback
from dataclasses import dataclass
from typing import Any

ROW_RESULT_KEYS = ("row_id", "status", "metrics", "measures", "wall_s", "worker",
                   "error_detail")
"""The keys of the dictionary :func:`run_row` returns."""


@dataclass(frozen=True)
class RowTask:
    """One row for one controller: what a worker gets.

    Attributes:
        row_id: ``<controller>-<row name>``: the row's id and its folder name.
        scenario: The row's scenario as tables
            (:func:`~qpwipe.apps.scenario.scenario_to_dict`), the controller set in ``[run]``.
        out_dir: Where the worker writes the row's ``log.npz``, ``metrics.json``,
            ``scenario.toml`` and figures (None: nothing written by the worker).
        figures: With ``out_dir``, also the wipe job's PNG figures.
    """

    row_id: str
    scenario: dict[str, dict[str, Any]]
    out_dir: str | None = None
    figures: bool = True


def _worker_name() -> str:
    return f"{socket.gethostname()}:{os.getpid()}"


def failed_result(row_id: str, status: str, detail: str | None = None,
                  wall_s: float = 0.0) -> dict[str, Any]:
    """A row result without metrics (the run raised, was refused, or never ran)."""
    return {"row_id": row_id, "status": status, "metrics": {}, "measures": {},
            "wall_s": wall_s, "worker": None, "error_detail": detail}


def run_row(task: RowTask) -> dict[str, Any]:
    """Run one row: rebuild and validate its scenario, run the wipe job headless, measure it.

    Never raises: a scenario that :func:`~qpwipe.apps.scenario.check_feasibility` refuses is a
    ``refused: <why>`` result, an exception a ``failed: <error>`` result with the traceback's
    last lines.

    Returns:
        A dictionary with :data:`ROW_RESULT_KEYS`: ``status`` (``ok``, ``fault: <reason>``,
        ``incomplete``, ``refused: ...`` or ``failed: ...``), ``metrics``
        (:func:`~qpwipe.apps.wipe.metrics.compute_metrics` and the job's run information),
        ``measures`` (:func:`~qpwipe.apps.study.analysis.analyse_trace`), ``wall_s`` (the
        run's wall time in the worker [s]) and ``worker`` (``host:pid``).
    """
    start = time.perf_counter()
    try:
        from qpwipe.apps.scenario import scenario_from_dict
        from qpwipe.errors import ConfigError

        try:
            scenario = scenario_from_dict(task.scenario)
        except ConfigError as exc:
            return failed_result(task.row_id, f"refused: {exc}",
                                 wall_s=time.perf_counter() - start)
        from qpwipe.apps.study.worker import run_status, trace_and_measures
        from qpwipe.apps.wipe.job import run_wipe

        result = run_wipe(scenario, out_dir=task.out_dir, figures=task.figures, progress=None)
        try:
            _, measures = trace_and_measures(result)
        except TypeError:  # another path than the circle: the metrics only
            measures = {}
        metrics = dict(result.metrics)
        return {"row_id": task.row_id, "status": run_status(metrics), "metrics": metrics,
                "measures": measures, "wall_s": time.perf_counter() - start,
                "worker": _worker_name(), "error_detail": None}
    except Exception as exc:
        detail = "".join(traceback.format_exception(exc)[-6:])
        out = failed_result(task.row_id, f"failed: {type(exc).__name__}: {exc}", detail,
                            time.perf_counter() - start)
        out["worker"] = _worker_name()
        return out


def worker_environment() -> dict[str, Any]:
    """What a worker reports before the study starts: its ``host:pid`` and qpwipe's version
    and location (run on every worker: a worker without qpwipe cannot even unpickle it)."""
    import qpwipe

    return {"worker": _worker_name(), "qpwipe": getattr(qpwipe, "__version__", "?"),
            "path": os.path.dirname(qpwipe.__file__)}
