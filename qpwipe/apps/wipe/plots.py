"""Figures of a wiping run (matplotlib, headless Agg backend)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from qpwipe.apps.wipe.log import WipeLog
from qpwipe.behaviours.wiping import Phase, WipingBehaviour

_PHASE_COLOURS = {
    Phase.APPROACH: "#9ecae1", Phase.PROBE: "#bcbddc", Phase.DESCEND: "#6baed6",
    Phase.WIPE: "#fdae6b",
    Phase.RETRACT: "#a1d99b", Phase.RETURN: "#74c476", Phase.DONE: "#d9d9d9",
    Phase.FAULT: "#fb6a4a",
}


def _shade_phases(ax: Any, t: np.ndarray, phase: np.ndarray) -> None:
    if len(t) == 0:
        return
    edges = np.flatnonzero(np.diff(phase)) + 1
    starts = np.concatenate([[0], edges])
    ends = np.concatenate([edges, [len(t) - 1]])
    for s, e in zip(starts, ends, strict=True):
        ax.axvspan(t[s], t[e], color=_PHASE_COLOURS[Phase(int(phase[s]))], alpha=0.25, lw=0)


def _save(fig: Any, path: Path, atomic: Callable[[Path, Callable[[Path], object]], None]) -> None:
    atomic(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def write_run_figures(
    out: Path,
    log: WipeLog,
    behaviour: WipingBehaviour,
    ink: Any,
    atomic: Callable[[Path, Callable[[Path], object]], None],
) -> list[Path]:
    """Write the run's figures into ``out``; returns their paths.

    * ``tool_xyz.png``: the tool's x, y, z against time, desired and actual (the seed's Fig. 1-3);
    * ``top_view.png``: desired and actual path on the board, with the wiped ink;
    * ``force.png``: the pressing force against the desired one;
    * ``torques.png``: commanded torques (without gravity) against Franka's limits;
    * ``phases.png``: the phase timeline.
    """
    a = log.arrays()
    t, phase = a["t"], a["phase"]
    paths = []

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    for i, (ax, name) in enumerate(zip(axes, "xyz", strict=True)):
        _shade_phases(ax, t, phase)
        ax.plot(t, a["p_des"][:, i] * 1e3, "k--", lw=1, label="desired")
        ax.plot(t, a["p_act"][:, i] * 1e3, "C0", lw=1, label="actual")
        ax.set_ylabel(f"{name} [mm]")
    axes[0].legend(loc="upper right")
    axes[0].set_title("Tool position, base frame")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "tool_xyz.png")
    _save(fig, paths[-1], atomic)

    fig, ax = plt.subplots(figsize=(7, 7))
    R, origin = behaviour.board_R, behaviour.surface.point  # the board wiped: probed or told
    if ink is not None:
        centres = ink.cell_centers()
        wiped = ink.wiped[ink.inked]
        ax.scatter(centres[~wiped, 0] * 1e3, centres[~wiped, 1] * 1e3, s=4, c="#3182bd",
                   label="ink left", marker="s")
        ax.scatter(centres[wiped, 0] * 1e3, centres[wiped, 1] * 1e3, s=4, c="#f0f0f0",
                   marker="s", label="wiped")
    wipe = phase == int(Phase.WIPE)
    des = (a["p_des"] - origin) @ R
    act = (a["p_act"] - origin) @ R
    ax.plot(des[wipe, 0] * 1e3, des[wipe, 1] * 1e3, "k--", lw=1, label="desired")
    ax.plot(act[wipe, 0] * 1e3, act[wipe, 1] * 1e3, "C3", lw=1, label="actual")
    ax.set_aspect("equal")
    ax.set_xlabel("board x [mm]")
    ax.set_ylabel("board y [mm]")
    ax.set_title("Top view of the board during WIPE")
    ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    paths.append(out / "top_view.png")
    _save(fig, paths[-1], atomic)

    fig, ax = plt.subplots(figsize=(9, 4))
    _shade_phases(ax, t, phase)
    ax.plot(t, a["f_des"], "k--", lw=1, label="desired")
    ax.plot(t, a["f_meas"], "C1", lw=0.8, label="measured")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("pressing force [N]")
    ax.legend(loc="upper right")
    fig.tight_layout()
    paths.append(out / "force.png")
    _save(fig, paths[-1], atomic)

    limits = behaviour.controller.robot.limits  # the run's robot's (FR3 or Panda)
    fig, axes = plt.subplots(7, 1, figsize=(9, 11), sharex=True)
    for j, ax in enumerate(axes):
        lim = limits.tau_max[j]
        ax.plot(t, a["tau_cmd"][:, j], "C2", lw=0.8)
        ax.axhline(lim, color="r", lw=0.8)
        ax.axhline(-lim, color="r", lw=0.8)
        ax.set_ylabel(f"J{j + 1} [N m]")
        span = max(float(np.max(np.abs(a["tau_cmd"][:, j]), initial=0.0)) * 1.3, 1.0)
        ax.set_ylim(-min(span, lim * 1.1), min(span, lim * 1.1))
    axes[0].set_title(f"Commanded torque without gravity (red: the {limits.name}'s limits, "
                      "off-scale when far)")
    axes[-1].set_xlabel("time [s]")
    fig.tight_layout()
    paths.append(out / "torques.png")
    _save(fig, paths[-1], atomic)

    fig, ax = plt.subplots(figsize=(9, 2.2))
    _shade_phases(ax, t, phase)
    for p, start in behaviour.phase_starts.items():
        ax.axvline(start, color="k", lw=0.6)
        ax.text(start, 0.5, " " + p, rotation=90, va="center", fontsize=8)
    ax.set_yticks([])
    ax.set_xlabel("time [s]")
    ax.set_title("Phases")
    fig.tight_layout()
    paths.append(out / "phases.png")
    _save(fig, paths[-1], atomic)
    return paths
