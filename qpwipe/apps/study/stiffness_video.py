"""The stiffness study's video: the impedance run and the QP run side by side.

After the runs, from their traces (the logged ``t``, ``phase``, ``q``, tool positions and
forces; no simulation again), :func:`write_stiffness_video` renders ``side_by_side.mp4`` in
the study folder with :func:`qpwipe.apps.render.side_by_side.render_side_by_side`: on the left
the impedance controller at the middle of the stiffnesses studied (250 N/m for the seed's 230,
250, 270), on the right the QP controller, each with its actual tool path drawn as it goes
(the seed's spiral against the circle) and its overlay (phase, force, in-plane error,
coverage). The ink each panel shows is replayed from its run's tool path and measured force
on the scenario's ink grid (:func:`qpwipe.apps.render.run_record.ink_from_tool_path`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpwipe.apps.render.run_record import RunRecord, record_from_arrays
from qpwipe.apps.study.specs import RunOutcome

VIDEO_NAME = "side_by_side.mp4"
"""The video's file name in the study folder."""

_ARRAYS = ("t", "phase", "q", "p_des", "p_act", "f_des", "f_meas")


def pick_runs(outcomes: Sequence[RunOutcome]) -> tuple[RunOutcome, RunOutcome] | str:
    """The impedance run at the middle stiffness and the QP run, or why there are none (a
    run missing, without data, or traced without joint positions)."""
    usable = [o for o in outcomes if o.has_data and "q" in o.trace]
    impedance = sorted((o for o in usable if o.spec.controller == "impedance"),
                       key=lambda o: float(o.spec.stiffness or 0.0))
    qp = [o for o in usable if o.spec.controller == "qp"]
    if not impedance or not qp:
        missing = "an impedance run" if not impedance else "the QP run"
        return f"no video: {missing} with a trace of its joint positions is missing"
    return impedance[(len(impedance) - 1) // 2], qp[0]  # the middle K (the lower of two)


def outcome_record(outcome: RunOutcome) -> RunRecord:
    """A study run as a :class:`~qpwipe.apps.render.run_record.RunRecord` (its scenario from
    its spec, its board pose and arrays from its trace)."""
    from qpwipe.apps.scenario import scenario_from_dict

    trace = outcome.trace
    arrays: dict[str, Any] = {k: np.asarray(trace[k]) for k in _ARRAYS}
    if "board_point" in trace:
        arrays["board_center"] = np.asarray(trace["board_point"], dtype=float)
        arrays["board_rotation"] = np.asarray(trace["board_R"], dtype=float)
    return record_from_arrays(arrays, scenario_from_dict(outcome.spec.scenario_dict()))


def title(outcome: RunOutcome) -> str:
    """The panel's caption: the controller (and its stiffness [N/m])."""
    if outcome.spec.controller == "impedance":
        return f"impedance K={outcome.spec.stiffness:g} N/m"
    return "QP controller"


def write_stiffness_video(out: str | Path, outcomes: Sequence[RunOutcome], *,
                          fps: int = 30, speed: float = 1.0,
                          panel_size: tuple[int, int] = (640, 480),
                          progress: bool = False) -> dict[str, Any]:
    """Render ``<out>/side_by_side.mp4`` from the study's outcomes; never raises for a render
    failure.

    Returns:
        The :class:`~qpwipe.apps.render.video.VideoReport` as a dict plus ``runs`` (the two
        runs' keys), or ``{"error": text}`` (no runs to show, or the renderer's error).
    """
    from qpwipe.apps.render.side_by_side import render_side_by_side
    from qpwipe.errors import QpwipeError

    chosen = pick_runs(outcomes)
    if isinstance(chosen, str):
        return {"error": chosen}
    try:
        records = [outcome_record(o) for o in chosen]
        report = render_side_by_side(records, [title(o) for o in chosen],
                                     Path(out) / VIDEO_NAME, fps, speed, panel_size,
                                     progress=progress)
    except (QpwipeError, OSError) as exc:
        return {"error": f"{type(exc).__name__}: {exc}"}
    return {**report.as_dict(), "runs": [o.spec.key for o in chosen]}
