"""What one run of a study is (:class:`RunSpec`) and what it gives back (:class:`RunOutcome`).

A spec names a variant of the default scenario (controller, stiffness, friction, masses, speed)
and builds its scenario tables; the outcome carries the run's status, metrics, measures and
trace. The machinery that runs specs (:mod:`qpwipe.apps.study.pool`) knows nothing else of a
study.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

SEED_DAMPING_STIFFNESS = 200.0
"""The stiffness [N/m] whose ``2 sqrt(K)`` damping every impedance run uses: franka_ros'
nominal 200 N/m, which the seed left unchanged while it varied K."""

NOMINAL_FRICTION = 0.5
"""Board friction [-] of the stiffness study and of the mass and speed sweeps."""

STUDY_ROBOT = "panda"
"""The arm of the studies (``qpwipe study --robot`` changes it): the seed's, a Panda, since the
stiffness study reproduces the seed's runs and the sweeps compare against them."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: which controller, on which variant of the default scenario.

    Attributes:
        key: Folder of the run under the study's output folder (``"impedance_K250"``,
            ``"friction_0.8/qp"``...).
        controller: ``"qp"`` or ``"impedance"``.
        stiffness: The impedance controller's translational stiffness K [N/m] (None for qp).
        damping_stiffness: The stiffness [N/m] whose ``2 sqrt(K)`` damping the impedance
            controller uses (:data:`SEED_DAMPING_STIFFNESS`).
        friction: Board friction coefficient [-] (``scene.board_friction``).
        mass_scale: Simulated link masses against the model (``perturbation.mass_scale``).
        speed_factor: Wiping speed against the default (``lap_duration_s`` divided by it).
        laps: Laps of the circle.
        lap_duration_s: Time per lap [s] at ``speed_factor`` 1 (None: the scenario default).
        group: The sweep or study the run belongs to (``"stiffness"``, ``"friction"``...).
        robot: The arm (``[robot] model``): :data:`STUDY_ROBOT`, the seed's Panda, by default.
    """

    key: str
    controller: str
    stiffness: float | None = None
    damping_stiffness: float = SEED_DAMPING_STIFFNESS
    friction: float = NOMINAL_FRICTION
    mass_scale: float = 1.0
    speed_factor: float = 1.0
    laps: int = 2
    lap_duration_s: float | None = None
    group: str = ""
    robot: str = STUDY_ROBOT

    @property
    def label(self) -> str:
        """Short human name: ``"impedance K=250 mu=0.5"``, ``"qp mass x1.1"``..."""
        name = "qp" if self.controller == "qp" else f"impedance K={self.stiffness:g}"
        extra = []
        if self.group in ("friction", "stiffness") or self.friction != NOMINAL_FRICTION:
            extra.append(f"mu={self.friction:g}")
        if self.mass_scale != 1.0:
            extra.append(f"mass x{self.mass_scale:g}")
        if self.speed_factor != 1.0:
            extra.append(f"speed x{self.speed_factor:g}")
        return " ".join([name, *extra])

    def scenario_dict(self) -> dict[str, dict[str, Any]]:
        """The scenario tables (for :func:`qpwipe.apps.scenario.scenario_from_dict`) of this run."""
        from qpwipe.behaviours.wiping import WipingConfig

        lap = self.lap_duration_s if self.lap_duration_s is not None else (
            WipingConfig().lap_duration_s)
        data: dict[str, dict[str, Any]] = {
            "robot": {"model": self.robot},
            "run": {"controller": self.controller, "backend": "sim"},
            "task": {"laps": self.laps, "lap_duration_s": lap / self.speed_factor},
            "scene": {"board_friction": self.friction},
            "perturbation": {"mass_scale": self.mass_scale},
        }
        if self.controller == "impedance":
            data["impedance"] = {"translational_stiffness": self.stiffness,
                                 "damping_stiffness": self.damping_stiffness}
        return data


@dataclass
class RunOutcome:
    """What a worker sends back for one :class:`RunSpec`.

    Attributes:
        spec: The run.
        status: ``"ok"``, ``"fault: <reason>"`` (the task faulted; metrics still valid),
            ``"incomplete"`` (ended without completing), ``"failed: <error>"`` (an exception;
            no metrics) or ``"not run: <why>"``.
        metrics: :func:`qpwipe.apps.wipe.metrics.compute_metrics` of the run (empty when
            failed).
        measures: :func:`qpwipe.apps.study.analysis.analyse_trace` of the run (empty when
            failed).
        trace: The log arrays the figures need (``t``, ``phase``, ``p_des``, ``p_act``,
            ``f_des``, ``f_meas`` and, for impedance runs, ``p_eq``), board geometry included.
        wall_s: Wall time of the run in its worker [s].
        error_detail: The traceback's last lines when the run raised.
    """

    spec: RunSpec
    status: str
    metrics: dict[str, Any] = field(default_factory=dict)
    measures: dict[str, Any] = field(default_factory=dict)
    trace: dict[str, Any] = field(default_factory=dict)
    wall_s: float = 0.0
    error_detail: str | None = None

    @property
    def has_data(self) -> bool:
        """True when the run produced a log (ok, fault or incomplete)."""
        return bool(self.metrics)
