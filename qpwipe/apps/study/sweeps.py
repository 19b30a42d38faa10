"""The runs of the seed's stiffness study and of the sweeps (see :mod:`qpwipe.apps.study`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from qpwipe.apps.study.specs import NOMINAL_FRICTION, STUDY_ROBOT, RunSpec

SEED_STIFFNESSES: tuple[float, ...] = (230.0, 250.0, 270.0)
"""The seed's translational stiffnesses [N/m] (its section 2.2, Fig. 1-3)."""

SWEEP_STIFFNESS = 250.0
"""The impedance controller's stiffness [N/m] in the sweeps (the seed's middle value)."""

SWEEP_FRICTIONS: tuple[float, ...] = (0.1, 0.3, 0.5, 0.8)
"""Board friction coefficients of the friction sweep."""

SWEEP_MASS_SCALES: tuple[float, ...] = (0.9, 1.1)
"""Simulated link masses against the controller's model (``perturbation.mass_scale``)."""

SWEEP_SPEED_FACTORS: tuple[float, ...] = (2.0,)
"""Wiping speed factors of the speed sweep (``lap_duration_s`` divided by the factor)."""

SWEEPS = ("friction", "mass", "speed")
"""The sweeps :func:`sweep_specs` knows, by name."""


def stiffness_specs(values: Sequence[float] = SEED_STIFFNESSES,
                    friction: float = NOMINAL_FRICTION, laps: int = 2,
                    lap_duration_s: float | None = None,
                    robot: str = STUDY_ROBOT) -> list[RunSpec]:
    """The stiffness study's runs: one impedance run per K [N/m], then the QP controller, on
    ``robot`` (the seed's Panda by default)."""
    specs = [RunSpec(f"impedance_K{k:g}", "impedance", stiffness=float(k), friction=friction,
                     laps=laps, lap_duration_s=lap_duration_s, group="stiffness", robot=robot)
             for k in values]
    specs.append(RunSpec("qp", "qp", friction=friction, laps=laps,
                         lap_duration_s=lap_duration_s, group="stiffness", robot=robot))
    return specs


def sweep_specs(what: str = "all", laps: int = 2, lap_duration_s: float | None = None,
                stiffness: float = SWEEP_STIFFNESS, robot: str = STUDY_ROBOT) -> list[RunSpec]:
    """The sweeps' runs (``what``: ``friction``, ``mass``, ``speed`` or ``all``): the QP and
    the impedance controller (K = ``stiffness`` [N/m]) at every point, on ``robot``."""
    if what not in (*SWEEPS, "all"):
        raise ValueError(f"what must be one of {(*SWEEPS, 'all')}, got {what!r}")
    chosen = SWEEPS if what == "all" else (what,)
    points: list[tuple[str, str, dict[str, float]]] = []
    if "friction" in chosen:
        points += [("friction", f"friction_{mu:g}", {"friction": mu}) for mu in SWEEP_FRICTIONS]
    else:
        points.append(("nominal", "nominal", {}))
    if "mass" in chosen:
        points += [("mass", f"mass_x{m:g}", {"mass_scale": m}) for m in SWEEP_MASS_SCALES]
    if "speed" in chosen:
        points += [("speed", f"speed_x{v:g}", {"speed_factor": v}) for v in SWEEP_SPEED_FACTORS]
    specs = []
    for group, folder, values in points:
        common: dict[str, Any] = dict(laps=laps, lap_duration_s=lap_duration_s, group=group,
                                      robot=robot, **values)
        specs.append(RunSpec(f"{folder}/qp", "qp", **common))
        specs.append(RunSpec(f"{folder}/impedance_K{stiffness:g}", "impedance",
                             stiffness=stiffness, **common))
    return specs
