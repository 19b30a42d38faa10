"""A study's output folder: each run's files written, and read back to re-plot.

``<out>/<run>/metrics.json`` (the run's spec, status, metrics and measures), ``trace.npz`` and
the run's figures; the study's table and overview sit beside them
(:mod:`qpwipe.apps.study.tables`, :mod:`qpwipe.apps.study.figures`).
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

import numpy as np

from qpwipe.apps.files import atomic_write, write_json
from qpwipe.apps.study.analysis import load_trace
from qpwipe.apps.study.figures import plot_overview, plot_tool_xyz, plot_top_view
from qpwipe.apps.study.specs import RunOutcome, RunSpec


def write_run_files(out: Path, outcome: RunOutcome, figures: bool = True) -> None:
    """Write ``<out>/<key>/`` for one run: ``metrics.json`` (the run's metrics and the
    study's measures), ``trace.npz`` and, with ``figures``, ``tool_xyz.png`` and
    ``top_view.png``."""
    folder = out / outcome.spec.key
    folder.mkdir(parents=True, exist_ok=True)
    write_json(folder / "metrics.json", {"spec": asdict(outcome.spec), "status": outcome.status,
                                         "wall_s": outcome.wall_s, "metrics": outcome.metrics,
                                         "measures": outcome.measures,
                                         "error_detail": outcome.error_detail})
    if not outcome.has_data:
        return
    arrays = {k: np.asarray(v) for k, v in outcome.trace.items()}

    def write_npz(p: Path) -> None:
        with open(p, "wb") as fh:
            np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]

    atomic_write(folder / "trace.npz", write_npz)
    if figures and len(outcome.trace.get("t", ())) > 1:
        plot_tool_xyz(folder / "tool_xyz.png", outcome)
        plot_top_view(folder / "top_view.png", outcome)


def load_outcomes(out: str | Path) -> list[RunOutcome]:
    """The outcomes of a study folder written by :func:`qpwipe.apps.study.run.run_study`, in
    its table's order (spec, status, metrics and measures from each run's ``metrics.json``, the
    trace from its ``trace.npz``), to re-plot or re-analyse without simulating again."""
    out_dir = Path(out)
    table = json.loads((out_dir / "table.json").read_text())
    outcomes = []
    for row in table["rows"]:
        folder = out_dir / row["key"]
        saved = json.loads((folder / "metrics.json").read_text())
        trace = load_trace(folder / "trace.npz") if (folder / "trace.npz").exists() else {}
        outcomes.append(RunOutcome(RunSpec(**saved["spec"]), saved["status"], saved["metrics"],
                                   saved["measures"], trace, float(saved["wall_s"]),
                                   saved.get("error_detail")))
    return outcomes


def replot(out: str | Path, progress: bool = False) -> list[Path]:
    """Redraw every figure of a study folder from its saved traces; returns the overview's.
    ``progress``: a bar over the runs on stderr (:mod:`qpwipe.apps.progress`)."""
    from qpwipe.apps.progress import progress_bar

    out_dir = Path(out)
    outcomes = load_outcomes(out_dir)
    bar = progress_bar(len(outcomes), progress, "replot", unit="run")
    try:
        for o in outcomes:
            if o.has_data and len(o.trace.get("t", ())) > 1:
                plot_tool_xyz(out_dir / o.spec.key / "tool_xyz.png", o)
                plot_top_view(out_dir / o.spec.key / "top_view.png", o)
            bar.update(1)
    finally:
        bar.close()
    return plot_overview(out_dir, outcomes)
