"""How well the wiping task finds a board that is not where it was told, and what it costs.

Runs the default scenario in MuJoCo (friction 0.5, 10 N, two laps) with the simulated board
(``[scene] board_center``, ``board_rotation``) moved from the told one (``[board]``, the
default) by a height and tilts about the told board's x and y axes, the board turned about its
centre. For each variant it prints the estimate (``metrics.json``'s ``board_estimate``): its
height and tilt against the told board, its error against the simulated board, then the
task's targets in the real board's plane, the duration and the time of the planning pieces
on the probed plane. The first row is the default without probes (``probe_points = 0``),
for the duration and torques the probes change.

Usage::

    python benchmarks/board_estimate.py [--variants default,up15,...] [--laps 2] [--json PATH]

Prints the figures and writes them as JSON. It never asserts a timing or a target.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np

VARIANTS: dict[str, tuple[float, float, float]] = {
    "default": (0.0, 0.0, 0.0),
    "up15": (15.0, 0.0, 0.0), "down15": (-15.0, 0.0, 0.0),
    "tx+5": (0.0, 5.0, 0.0), "tx-5": (0.0, -5.0, 0.0),
    "ty+5": (0.0, 0.0, 5.0), "ty-5": (0.0, 0.0, -5.0),
    "up15_tx+5": (15.0, 5.0, 0.0), "down15_ty-5": (-15.0, 0.0, -5.0),
    "up15_diag5": (15.0, 3.5355, 3.5355), "down15_diag5": (-15.0, -3.5355, 3.5355),
    "up15_tx+5_ty+5": (15.0, 5.0, 5.0), "down15_tx-5_ty+5": (-15.0, -5.0, 5.0),
}
"""Name: (height [mm], tilt about the told x [deg], about the told y [deg]); the board's
rotation is ``Rx(tx) Ry(ty)``."""


def rotation(tx_deg: float, ty_deg: float) -> list[list[float]]:
    """``Rx(tx) Ry(ty)`` as rows."""
    tx, ty = math.radians(tx_deg), math.radians(ty_deg)
    rx = np.array([[1, 0, 0], [0, math.cos(tx), -math.sin(tx)], [0, math.sin(tx), math.cos(tx)]])
    ry = np.array([[math.cos(ty), 0, math.sin(ty)], [0, 1, 0], [-math.sin(ty), 0, math.cos(ty)]])
    return (rx @ ry).tolist()


def run(name: str, laps: int, probes: int | None = None) -> dict[str, Any]:
    """One variant; its metrics, the WIPE torques and the figures this benchmark prints."""
    from qpwipe.apps.scenario import scenario_from_dict
    from qpwipe.apps.wipe.job import run_wipe

    dz_mm, tx, ty = VARIANTS[name]
    task: dict[str, Any] = {"laps": laps}
    if probes is not None:
        task["probe_points"] = probes
    data = {"task": task, "scene": {"board_center": [0.5, 0.0, 0.02 + dz_mm * 1e-3],
                                    "board_rotation": rotation(tx, ty), "robot_meshes": False}}
    wall = time.perf_counter()
    result = run_wipe(scenario_from_dict(data), out_dir=None, figures=False)
    m = result.metrics
    arrays = result.log.arrays()
    keys = ("completed", "fault_reason", "tracking_rms_mm", "tracking_max_mm",
            "force_rms_error_n", "contact_lost_ms", "approach_peak_force_n", "coverage",
            "limit_violations", "solver_failures", "sim_time_s", "phases", "targets_met",
            "board_estimate")
    row = {k: m.get(k) for k in keys}
    row.update(name=name, probes=probes, wall_s=round(time.perf_counter() - wall, 1))
    from qpwipe.behaviours.wiping import Phase

    row["_wipe_tau"] = arrays["tau"][arrays["phase"] == int(Phase.WIPE)]
    return row


def fmt(value: float | None, width: int, digits: int) -> str:
    """``value`` right-aligned in ``width`` with ``digits`` decimals, ``n/a`` for None."""
    return f"{'n/a':>{width}s}" if value is None else f"{value:{width}.{digits}f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated, of {', '.join(VARIANTS)}")
    parser.add_argument("--laps", type=int, default=2)
    parser.add_argument("--json", default=None, help="write the rows here")
    args = parser.parse_args()
    rows = [run("default", args.laps, probes=0)]
    rows += [run(name, args.laps) for name in args.variants.split(",")]
    base = rows[0]
    print(f"{'variant':24s} {'est h mm':>8s} {'est deg':>7s} {'err h mm':>8s} {'err deg':>7s} "
          f"{'rms mm':>6s} {'max mm':>6s} {'F rms':>5s} {'peak N':>6s} {'cover':>5s} "
          f"{'T s':>6s} {'plan us med':>11s} {'max':>6s}  targets")
    for row in rows:
        est = row["board_estimate"] or {}
        e, err = est.get("estimated") or {}, est.get("error") or {}
        plan = est.get("planning_us") or [math.nan]
        missed = [k for k, ok in (row["targets_met"] or {}).items() if not ok]
        label = row["name"] + (" (no probes)" if row["probes"] == 0 else "")
        cells = [
            fmt(e.get("height_mm"), 8, 2), fmt(e.get("tilt_deg"), 7, 2),
            fmt(err.get("height_mm"), 8, 2), fmt(err.get("tilt_deg"), 7, 3),
            fmt(row["tracking_rms_mm"], 6, 3), fmt(row["tracking_max_mm"], 6, 3),
            fmt(row["force_rms_error_n"], 5, 3), fmt(row["approach_peak_force_n"], 6, 2),
            fmt(row["coverage"], 5, 3), fmt(row["sim_time_s"], 6, 2),
            fmt(float(np.median(plan)), 11, 0), fmt(float(np.max(plan)), 6, 0),
        ]
        verdict = "all met" if not missed else "MISSED " + ",".join(missed)
        if not row["completed"]:
            verdict += f"  fault: {row['fault_reason']}"
        print(f"{label:24s} {' '.join(cells)}  {verdict}")
    default = next((r for r in rows[1:] if r["name"] == "default"), None)
    if default is not None:
        a, b = base["_wipe_tau"], default["_wipe_tau"]
        n = min(len(a), len(b))
        diff = np.abs(a[:n] - b[:n])
        extra = default["sim_time_s"] - base["sim_time_s"]
        print(f"default: {base['sim_time_s']:.2f} s without probes, {default['sim_time_s']:.2f} "
              f"s with ({extra:+.2f} s); the WIPE torques, cycle for cycle from contact, differ "
              f"by at most {diff.max():.4f} N m (RMS {np.sqrt(np.mean(diff ** 2)):.5f}; the "
              f"largest WIPE torque is {np.abs(a).max():.2f} N m)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump([{k: v for k, v in r.items() if not k.startswith("_")} for r in rows], f,
                      indent=1)


if __name__ == "__main__":
    main()
