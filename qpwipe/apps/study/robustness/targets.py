"""The targets every row of the robustness study is held to, scaled by the row's force setpoint.

For a row pressing with ``F`` [N] (``task.wipe_force_n``), the wipe job's
:func:`~qpwipe.apps.wipe.metrics.targets_for` and whether the task completed:

======================  ======================================================================
``tracking_rms_mm``     <= 1.0 mm (in-plane tool error during WIPE, RMS)
``tracking_max_mm``     <= 3.0 mm (the same, largest)
``force_rms_error``     <= max(1.0, 0.1 F) N: the true contact force's RMS error where the
                        metrics carry it (``force_rms_error_n`` beside
                        ``force_rms_error_measured_n``), else the measured one
``contact_lost_ms``     == 0 (time in WIPE after the force ramp with the force below 1 N)
``approach_peak_force``  <= 1.5 F N (the largest force before the circle starts)
``coverage``            >= 0.95, where the row's path covers the ink (:func:`path_covers_ink`)
``limit_violations``    == 0 (cycles with a joint position, velocity, torque or rate limit out)
``solver_failures``     == 0
``completed``           the task ran to its end (no fault, not stopped by ``max_duration_s``)
======================  ======================================================================

A metric that is missing (``None``: for example no WIPE phase at all) misses its target.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpwipe.apps.scenario import Scenario
from qpwipe.apps.wipe.metrics import targets_for

_TRUE_FORCE_KEY = "force_rms_error_n"
_MEASURED_FORCE_KEY = "force_rms_error_measured_n"


@dataclass(frozen=True)
class Target:
    """One target: ``metric op bound``.

    Attributes:
        name: The target's name (what a row's ``missed`` lists).
        metric: The metrics key it reads.
        op: ``"<="``, ``">="`` or ``"=="``.
        bound: The bound, in the metric's unit.
        short: A few letters for the figure's cells.
    """

    name: str
    metric: str
    op: str
    bound: float
    short: str

    def met(self, value: Any) -> bool:
        """Whether ``value`` meets the target (None or NaN never does)."""
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return False
        if self.op == "<=":
            return bool(value <= self.bound)
        if self.op == ">=":
            return bool(value >= self.bound)
        return bool(value == self.bound)


@dataclass(frozen=True)
class RowCheck:
    """A row's metrics against its targets.

    Attributes:
        passed: Every target met.
        missed: The names of the targets missed, in :func:`row_targets` order.
        checks: Per target: ``value``, ``op``, ``bound``, ``ok`` (and ``metric``).
        force_source: ``"true"`` (the simulator's contact force) or ``"measured"`` (the
            force signal the controller saw), for the force target.
    """

    passed: bool
    missed: tuple[str, ...]
    checks: Mapping[str, Mapping[str, Any]]
    force_source: str


def force_metric(metrics: Mapping[str, Any]) -> tuple[str, str]:
    """Which force-error metric the row is held to, and whether it is the true force:
    ``("force_rms_error_n", "true")`` when the metrics carry the measured one beside it under
    its own name and the true one is known, ``("force_rms_error_measured_n", "measured")`` when
    the true one is None (a backend without the true force), and ``("force_rms_error_n",
    "measured")`` for metrics with one force error only, the measured one. A simulator's run
    with no WIPE phase (``true_force_known`` but no force error) is held to the true one, and
    misses it."""
    if _MEASURED_FORCE_KEY in metrics:
        # a simulator knows the true force even where a run had no WIPE to measure it in
        if metrics.get(_TRUE_FORCE_KEY) is not None or metrics.get("true_force_known"):
            return _TRUE_FORCE_KEY, "true"
        return _MEASURED_FORCE_KEY, "measured"
    return _TRUE_FORCE_KEY, "measured"


_NAMES = {"force_rms_error_n": "force_rms_error", "approach_peak_force_n": "approach_peak_force"}
_SHORT = {"tracking_rms_mm": "rms", "tracking_max_mm": "max", "force_rms_error_n": "F",
          "contact_lost_ms": "lost", "approach_peak_force_n": "peak", "coverage": "cov",
          "limit_violations": "lim", "solver_failures": "qp"}


def row_targets(setpoint_n: float, force_key: str = _TRUE_FORCE_KEY,
                coverage: bool = True) -> tuple[Target, ...]:
    """The targets of a row pressing with ``setpoint_n`` [N]: the wipe job's
    :func:`~qpwipe.apps.wipe.metrics.targets_for` (the force error read from ``force_key``),
    then ``completed``; without ``coverage`` the coverage target is left out (the path does not
    cover the ink)."""
    targets = []
    for metric, (op, bound) in targets_for(setpoint_n).items():
        if metric == "coverage" and not coverage:
            continue
        key = force_key if metric == _TRUE_FORCE_KEY else metric
        targets.append(Target(_NAMES.get(metric, metric), key, op, float(bound),
                              _SHORT.get(metric, metric[:4])))
    targets.append(Target("completed", "completed", "==", True, "end"))
    return tuple(targets)


def check_row(metrics: Mapping[str, Any], setpoint_n: float, covers_ink: bool) -> RowCheck:
    """The row's metrics (:func:`qpwipe.apps.wipe.metrics.compute_metrics`) against
    :func:`row_targets` for ``setpoint_n`` [N]; the coverage is held to its target when
    ``covers_ink`` and the backend measured it."""
    key, source = force_metric(metrics)
    coverage = covers_ink and metrics.get("coverage") is not None
    checks: dict[str, dict[str, Any]] = {}
    missed = []
    for target in row_targets(setpoint_n, key, coverage):
        value = metrics.get(target.metric)
        ok = target.met(value)
        checks[target.name] = {"metric": target.metric, "value": value, "op": target.op,
                               "bound": target.bound, "ok": ok}
        if not ok:
            missed.append(target.name)
    return RowCheck(not missed, tuple(missed), checks, source)


def path_covers_ink(scenario: Scenario, tol_m: float = 1e-3) -> bool:
    """True when the circle the pad sweeps covers the scene's whole inked annulus: the
    circle's centre, projected on the (real) board, within ``tol_m`` [m] of the ink's centre,
    and ``[radius - pad, radius + pad]`` containing the ink's ``[r_inner, r_outer]``.
    An ink area that is no annulus (a rectangle) is not covered by a circle."""
    scene, task = scenario.scene, scenario.task
    ink = scene.effective_ink_area()
    if not math.isfinite(ink.r_outer):
        return False
    R = np.array(scene.board_rotation, dtype=float)
    c = np.array(task.circle_center, dtype=float) - np.array(scene.board_center, dtype=float)
    local = R.T @ c
    offset = math.hypot(float(local[0]) - ink.center[0], float(local[1]) - ink.center[1])
    pad = scene.pad.radius_m
    return (offset <= tol_m and task.radius_m - pad <= ink.r_inner + tol_m
            and task.radius_m + pad >= ink.r_outer - tol_m)
