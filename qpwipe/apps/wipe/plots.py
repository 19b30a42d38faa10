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


_INK_BEFORE = (0.62, 0.79, 0.88, 1.0)  # pale blue: ink wiped during the run
_INK_LEFT = (0.03, 0.19, 0.42, 1.0)  # dark blue: ink still on the board at the end


def _ink_image(ink: Any) -> tuple[np.ndarray, list[float]]:
    """An RGBA image of the ink grid (rows along board y, row 0 lowest) and its extent [mm]."""
    inked = np.asarray(ink.inked, dtype=bool)
    left = inked & ~np.asarray(ink.wiped, dtype=bool)
    image = np.zeros((*inked.shape, 4))
    image[inked] = _INK_BEFORE
    image[left] = _INK_LEFT
    half = 0.5 * ink.cell_m
    x, y = ink.x_centers, ink.y_centers
    extent = [(x[0] - half) * 1e3, (x[-1] + half) * 1e3, (y[0] - half) * 1e3,
              (y[-1] + half) * 1e3]
    return image, extent


def _masked(values: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``values`` (N, k) with NaN rows where ``keep`` is False (a line breaks there)."""
    out = np.array(values, dtype=float)
    out[~keep] = np.nan
    return out


def draw_top_view(ax: Any, arrays: dict[str, np.ndarray], behaviour: WipingBehaviour,
                  ink: Any) -> None:
    """The board from above, board frame [mm]: the ink before (pale) and left after (dark),
    the desired path in contact (dashed), the actual one, and the desired moves in the air
    between the first contact and the last lift-off (dotted)."""
    R, origin = behaviour.board_R, behaviour.board.point
    phase = arrays["phase"]
    if ink is not None:
        image, extent = _ink_image(ink)
        ax.imshow(image, origin="lower", extent=extent, interpolation="nearest", zorder=0)
        n_left = int(np.count_nonzero(np.asarray(ink.inked) & ~np.asarray(ink.wiped)))
        ax.plot([], [], "s", color=_INK_BEFORE, label=f"ink before ({ink.n_cells} cells)")
        ax.plot([], [], "s", color=_INK_LEFT, label=f"ink left ({n_left} cells)")
    wipe = phase == int(Phase.WIPE)
    des = (arrays["p_des"] - origin) @ R * 1e3
    act = (arrays["p_act"] - origin) @ R * 1e3
    if np.any(wipe):
        first, last = np.flatnonzero(wipe)[[0, -1]]
        between = np.zeros_like(wipe)
        between[first:last + 1] = True
        air = between & ~wipe
        if np.any(air):
            in_air = _masked(des, air)
            ax.plot(in_air[:, 0], in_air[:, 1], color="0.5", ls=":", lw=1, label="in the air")
    in_contact = _masked(des, wipe)
    actual = _masked(act, wipe)
    ax.plot(in_contact[:, 0], in_contact[:, 1], "k--", lw=1, label="desired")
    ax.plot(actual[:, 0], actual[:, 1], "C3", lw=1, label="actual")
    ax.set_aspect("equal")
    ax.set_xlabel("board x [mm]")
    ax.set_ylabel("board y [mm]")
    ax.set_title("Top view of the board: the ink and the path in contact")
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=3, fontsize=8)


def write_run_figures(
    out: Path,
    log: WipeLog,
    behaviour: WipingBehaviour,
    ink: Any,
    atomic: Callable[[Path, Callable[[Path], object]], None],
) -> list[Path]:
    """Write the run's figures into ``out``; returns their paths.

    * ``tool_xyz.png``: the tool's x, y, z against time, desired and actual (the seed's Fig. 1-3);
    * ``top_view.png``: the board seen from above (board frame): the ink before the run, the
      ink left after it, the desired and actual path in contact, the moves in the air between
      passes (:func:`draw_top_view`);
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
    draw_top_view(ax, a, behaviour, ink)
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
