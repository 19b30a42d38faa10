"""The QP controller over the friction x force x speed grid of issue 15, in MuJoCo.

Every row is one wipe of the default scenario with ``[scene] board_friction``,
``[task] wipe_force_n`` and ``[task] lap_duration_s`` (5.0 s a lap at speed x1, 2.5 s at x2)
changed, checked against :func:`qpwipe.apps.wipe.targets_for` its setpoint. Besides the job's
metrics, each row reports ``chatter_n``: the largest period-2 amplitude of the true pressing
force on the circle (after the force ramp), ``max |f[k+1] - 2 f[k] + f[k-1]| / 4`` smoothed
over 20 cycles, the signature of the instability docs/formulation.md describes ("Stability in
contact at high friction"); the peak torque of each joint during the wipe as a fraction of
its limit; and ``rate_limited_cycles``, the cycles of the wipe whose torque step met the
controller's torque-rate bound on some joint (a period-2 instability that the rate limit holds
to a bounded chatter shows there rather than in the force).

With ``--loop`` it runs instead the analysis of the contact's period-2 loop on one wipe (the
default scenario at ``--friction``'s first value): at every 20th cycle of the circle, from
MuJoCo's own constraint matrices at the logged state (the contact rows ``J_c``, their
regularisation ``R`` and the mass matrix ``M``, armature included), the change of the summed
normal contact force within one physics step per unit generalised force ``dtau``,
``dN = -1^T (J_c M^-1 J_c^T + R)^-1 J_c M^-1 dtau``, for a unit push into the board at the
tool point (``c_n``) and a unit force along the pad's friction (``c_t``, with the sign that
makes ``dN = -c_t dF``); then, from the linear per-cycle model of
:func:`loop_matrix`, the critical friction above which the loop has a root outside the unit
circle, for the friction feedforward scaled by the filtered force (``filtered``) and by the
latest force (``latest``, the controller's law).

Usage::

    nice -n 10 python benchmarks/friction_grid.py [--laps 1] [--jobs 1] [--json PATH]
        [--markdown PATH] [--friction 0.1 0.3 ...] [--force 5 10 20] [--speed 1 2]
    nice -n 10 python benchmarks/friction_grid.py --loop [--friction 0.5] [--filter-hz 30]

Prints a markdown table and writes it (``--markdown``) and every figure as JSON (``--json``).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from qpwipe.apps.scenario import Scenario
from qpwipe.apps.wipe import check_targets, run_wipe, targets_for
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours.wiping import Phase
from qpwipe.control.controller import ControllerConfig

FRICTIONS = (0.1, 0.3, 0.5, 0.7, 0.9, 1.0)
FORCES_N = (5.0, 10.0, 20.0)
SPEEDS = (1, 2)
LAP_DURATION_X1_S = 5.0

_COLUMNS = (
    ("tracking_rms_mm", "track RMS [mm]", ".3f"),
    ("tracking_max_mm", "track max [mm]", ".3f"),
    ("force_rms_error_n", "F RMS err [N]", ".3f"),
    ("force_max_n", "F max [N]", ".2f"),
    ("chatter_n", "chatter [N]", ".3f"),
    ("contact_lost_ms", "lost [ms]", ".0f"),
    ("approach_peak_force_n", "approach [N]", ".2f"),
    ("coverage", "coverage", ".3f"),
    ("limit_violations", "limit viol.", "d"),
    ("solver_failures", "solver fail.", "d"),
    ("chatter_from_deg", "chatter from [deg]", ".0f"),
    ("torque_peak_fraction", "max tau/limit", ".2f"),
    ("rate_limited_cycles", "rate-limited", "d"),
)


CHATTER_THRESHOLD_N = 0.05
"""Period-2 amplitude [N] from which a row's ``chatter_from_deg`` counts the force as
chattering."""


def run_row(friction: float, force_n: float, speed: int, laps: int,
            controller: dict[str, float] | None = None) -> dict[str, Any]:
    """One wipe; its metrics, the chatter and the torque peaks, and which targets it missed.
    ``controller`` overrides ``[controller]`` settings."""
    scenario = (Scenario()
                .replace("scene", board_friction=friction)
                .replace("task", wipe_force_n=force_n, laps=laps,
                         lap_duration_s=LAP_DURATION_X1_S / speed))
    if controller:
        scenario = scenario.replace("controller", **controller)
    start = time.perf_counter()
    result = run_wipe(scenario, figures=False)
    m = result.metrics
    log = result.log.arrays()
    wipe = log["phase"] == int(Phase.WIPE)
    circle = wipe & (log["t"] >= result.behaviour.phase_starts.get("WIPE", np.inf)
                     + scenario.task.force_ramp_s)
    f_true = log["f_true"]
    second = np.abs(np.convolve(f_true, [1.0, -2.0, 1.0], "same")) / 4.0
    smooth = np.convolve(second, np.ones(20) / 20.0, "same")
    chatter = float(smooth[circle].max()) if np.any(circle) else None
    # where on the circle (angle of the reference about the circle's centre, board frame
    # axes as the base's for the default board) the chatter first exceeds the threshold
    offset = log["p_des"] - np.asarray(scenario.task.circle_center)
    angles = np.degrees(np.arctan2(offset[:, 1], offset[:, 0]))
    loud = np.flatnonzero(circle & (smooth > CHATTER_THRESHOLD_N))
    chatter_from = float(angles[loud[0]]) if loud.size else None
    # cycles of WIPE whose torque step met the controller's rate bound on some joint: a
    # period-2 instability that the torque-rate limit holds to a bounded chatter shows here
    limits = result.behaviour.controller.robot.limits  # the run's robot's ([robot] model)
    step_bound = limits.dtau_max * 1e-3 * (1.0 - ControllerConfig().rate_margin)
    steps = np.abs(np.diff(log["tau_cmd"], axis=0, prepend=log["tau_cmd"][:1]))
    rate_limited = int(np.sum(np.any(steps >= step_bound - 1e-9, axis=1) & wipe))
    tau_peak = (np.max(np.abs(log["tau"][wipe]), axis=0) / limits.tau_max
                if np.any(wipe) else np.full(7, np.nan))
    targets = targets_for(force_n)
    met = check_targets(m, targets)
    return {
        "friction": friction, "force_n": force_n, "speed": speed,
        "lap_duration_s": scenario.task.lap_duration_s, "laps": laps,
        **{key: m.get(key) for key, _, _ in _COLUMNS if key in m},
        "force_rms_error_measured_n": m.get("force_rms_error_measured_n"),
        "chatter_n": chatter,
        "chatter_from_deg": chatter_from,
        "controller": controller or {},
        "torque_peak_fraction": float(np.nanmax(tau_peak)),
        "rate_limited_cycles": rate_limited,
        "torque_peak_fraction_per_joint": [float(v) for v in tau_peak],
        "completed": m["completed"], "fault_reason": m["fault_reason"],
        "missed": [key for key, ok in met.items() if ok is False],
        "wall_s": time.perf_counter() - start,
    }


def _cell(value: Any, fmt: str) -> str:
    if value is None:
        return "n/a"
    return format(value, fmt)


def format_table(rows: list[dict[str, Any]]) -> str:
    """The rows as a markdown table, with the targets each missed."""
    head = ["friction", "force [N]", "speed", *[title for _, title, _ in _COLUMNS], "missed"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for row in rows:
        cells = [f"{row['friction']:g}", f"{row['force_n']:.0f}", f"x{row['speed']}",
                 *[_cell(row.get(key), fmt) for key, _, fmt in _COLUMNS],
                 ", ".join(row["missed"]) or "-"]
        lines.append("| " + " | ".join(cells) + " |")
    passed = sum(not row["missed"] for row in rows)
    lines.append("")
    lines.append(f"{passed} of {len(rows)} rows meet every target.")
    overrides = {key: value for row in rows for key, value in row["controller"].items()}
    if overrides:
        lines.append("[controller] " + ", ".join(f"{k} = {v}" for k, v in overrides.items()))
    return "\n".join(lines)


def loop_matrix(c_n: float, c_t: float, mu: float, law: str, kp: float, ki_dt: float,
                alpha: float) -> np.ndarray:
    """The contact's linear per-cycle map ``x_{k+1} = A x_k``, deviations from steady sliding.

    State ``x_k = [N_k, N_{k-1}, I_{k-1}, a_{k-1}, b_{k-1}]``: the pressing force the
    controller reads at cycle k [N], the previous one, the force integrator, and the wrench
    filter's friction ``a`` and pressing force ``b``. The controller commands the push
    ``p_k = kp e_k + I_k`` (``e_k = -N_k``, ``I_k = I_{k-1} + ki T e_k``) and feeds forward
    ``phi_k``; over the next cycle the board's friction is ``mu N_k`` (the simulator holds it
    from the last normal force) while the friction the controller measured at k is
    ``T_k = mu N_{k-1}``; the filter ``a_k = a_{k-1} + alpha (T_k - a_{k-1})``,
    ``b_k = b_{k-1} + alpha (N_k - b_{k-1})``. Law ``filtered``: ``phi_k = a_k``; law
    ``latest``: ``phi_k = (a_k / b_k) N_k``, linearised ``mu N_k + a_k - mu b_k``. The
    contact answers within the cycle: ``N_{k+1} = c_n p_k - c_t (mu N_k - phi_k)``.
    """
    # rows of p_k, a_k, b_k, phi_k as linear forms of x_k
    e = np.array([-1.0, 0.0, 0.0, 0.0, 0.0])
    integral = np.array([0.0, 0.0, 1.0, 0.0, 0.0]) + ki_dt * e
    push = kp * e + integral
    a = np.array([0.0, alpha * mu, 0.0, 1.0 - alpha, 0.0])
    b = np.array([alpha, 0.0, 0.0, 0.0, 1.0 - alpha])
    if law == "filtered":
        phi = a
    elif law == "latest":
        phi = mu * np.array([1.0, 0.0, 0.0, 0.0, 0.0]) + a - mu * b
    else:
        raise ValueError(f"law must be 'filtered' or 'latest', got {law!r}")
    n_next = c_n * push - c_t * (mu * np.array([1.0, 0.0, 0.0, 0.0, 0.0]) - phi)
    return np.vstack([n_next, [1.0, 0.0, 0.0, 0.0, 0.0], integral, a, b])


def critical_friction(c_n: float, c_t: float, law: str, kp: float, ki_dt: float,
                      alpha: float, mu_max: float = 10.0) -> float:
    """The smallest friction coefficient (bisection, to 1e-4) at which
    :func:`loop_matrix` has an eigenvalue of modulus > 1 (beyond 1e-9: without the integrator,
    ``ki_dt = 0``, its state is a decoupled eigenvalue 1 that grows nothing); ``inf`` below
    ``mu_max``."""
    def unstable(mu: float) -> bool:
        matrix = loop_matrix(c_n, c_t, mu, law, kp, ki_dt, alpha)
        return bool(np.max(np.abs(np.linalg.eigvals(matrix))) > 1.0 + 1e-9)

    if not unstable(mu_max):
        return math.inf
    lo, hi = 0.0, mu_max
    while hi - lo > 1e-4:
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if unstable(mid) else (mid, hi)
    return hi


def contact_coefficients(backend: MujocoBackend, q: np.ndarray, dq: np.ndarray,
                         u: np.ndarray) -> tuple[float, float]:
    """``(c_n, c_t)`` at the state ``(q, dq)`` (module docstring): the summed normal contact
    force's change [N] within one physics step per newton pushed into the board at the tool
    point, and its decrease per newton of friction on the pad along ``u`` (base frame)."""
    model, data = backend.model, backend.data
    data.qpos[:7] = q
    data.qvel[:7] = dq
    mujoco.mj_forward(model, data)
    rows = data.nefc
    if rows == 0:
        return math.nan, math.nan
    J_c = data.efc_J[:rows * model.nv].reshape(rows, model.nv)
    M_inv = np.zeros((model.nv, model.nv))
    mujoco.mj_solveM(model, data, M_inv, np.eye(model.nv))
    response = np.linalg.solve(J_c @ M_inv @ J_c.T + np.diag(data.efc_R[:rows]), J_c @ M_inv)
    J_tool = np.zeros((3, model.nv))
    mujoco.mj_jacSite(model, data, J_tool, None, backend.info.tool_site_id)
    normal = backend.board_normal
    c_n = -float(np.sum(response @ (J_tool.T @ -normal)))
    c_t = float(np.sum(response @ (J_tool.T @ u)))
    return c_n, c_t


def loop_analysis(friction: float, force_n: float, speed: int, filter_hz: float,
                  kp_force: float | None = None) -> dict[str, Any]:
    """``c_n``, ``c_t`` along one wipe's circle and the critical friction of both laws."""
    scenario = (Scenario()
                .replace("scene", board_friction=friction)
                .replace("task", wipe_force_n=force_n, laps=1,
                         lap_duration_s=LAP_DURATION_X1_S / speed))
    config = ControllerConfig()
    kp = config.kp_force if kp_force is None else kp_force
    result = run_wipe(scenario, figures=False)
    log = result.log.arrays()
    start = result.behaviour.phase_starts["WIPE"] + scenario.task.force_ramp_s
    centre = np.asarray(scenario.task.circle_center)
    alpha = 1.0 - math.exp(-2.0 * math.pi * filter_hz * config.dt) if filter_hz > 0 else 1.0
    ki_dt = config.ki_force * config.dt
    backend = MujocoBackend(scenario.scene)
    points = []
    for k in range(0, len(log["t"]), 20):
        v = (log["p_des"][min(k + 1, len(log["t"]) - 1)] - log["p_des"][k]) / config.dt
        speed_m_s = float(np.linalg.norm(v))
        if (log["phase"][k] != int(Phase.WIPE) or log["t"][k] < start or speed_m_s < 0.02
                or log["f_true"][k] < 0.5 * force_n):
            continue
        c_n, c_t = contact_coefficients(backend, log["q"][k], log["dq"][k], -v / speed_m_s)
        offset = log["p_des"][k] - centre
        points.append({
            "t": float(log["t"][k]),
            "angle_deg": math.degrees(math.atan2(offset[1], offset[0])),
            "c_n": c_n, "c_t": c_t,
            **{f"mu_critical_{law}": critical_friction(c_n, c_t, law, kp, ki_dt, alpha)
               for law in ("filtered", "latest")},
        })
    backend.close()
    return {"friction": friction, "force_n": force_n, "speed": speed, "filter_hz": filter_hz,
            "alpha": alpha, "kp_force": kp, "ki_force_dt": ki_dt,
            "points": points}


def format_loop(analysis: dict[str, Any]) -> str:
    """Every 5th point of :func:`loop_analysis` and the minima over the circle."""
    points = analysis["points"]
    lines = ["| t [s] | angle [deg] | c_n | c_t | mu* filtered | mu* latest |",
             "|---|---|---|---|---|---|"]
    for p in points[::5]:
        lines.append(f"| {p['t']:.2f} | {p['angle_deg']:.0f} | {p['c_n']:.3f} | "
                     f"{p['c_t']:.3f} | {p['mu_critical_filtered']:.3f} | "
                     f"{p['mu_critical_latest']:.3f} |")
    for law in ("filtered", "latest"):
        worst = min(points, key=lambda p: p[f"mu_critical_{law}"])
        lines.append(f"\nlaw {law}: critical friction {worst[f'mu_critical_{law}']:.3f} at "
                     f"{worst['angle_deg']:.0f} deg (c_t {worst['c_t']:.3f}, "
                     f"c_n {worst['c_n']:.3f})")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--laps", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--friction", type=float, nargs="+", default=None,
                        help=f"default {FRICTIONS} (--loop: 0.5)")
    parser.add_argument("--force", type=float, nargs="+", default=None,
                        help=f"[N], default {FORCES_N} (--loop: 10)")
    parser.add_argument("--speed", type=int, nargs="+", default=None,
                        help=f"default {SPEEDS} (--loop: 1)")
    parser.add_argument("--controller", nargs="+", default=[], metavar="KEY=VALUE",
                        help="[controller] settings for every row, e.g. kp_force=0")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--markdown", type=Path, default=None)
    parser.add_argument("--loop", action="store_true", help="the loop analysis instead")
    parser.add_argument("--filter-hz", type=float, default=ControllerConfig().wrench_filter_hz,
                        help="wrench filter of the loop analysis [Hz]")
    parser.add_argument("--kp-force", type=float, default=None,
                        help="force gain of the loop analysis (default: the controller's)")
    args = parser.parse_args(argv)
    if args.loop:
        analysis = loop_analysis((args.friction or [0.5])[0], (args.force or [10.0])[0],
                                 (args.speed or [1])[0], args.filter_hz, args.kp_force)
        print(format_loop(analysis))
        if args.json is not None:
            args.json.write_text(json.dumps(analysis, indent=2) + "\n")
        return 0
    try:
        overrides = {key: float(value) for key, value in
                     (item.split("=", 1) for item in args.controller)}
    except ValueError:
        parser.error(f"--controller takes KEY=NUMBER items, got {args.controller}")
    grid = [(mu, f, s, args.laps, overrides) for mu in args.friction or FRICTIONS
            for f in args.force or FORCES_N for s in args.speed or SPEEDS]
    rows: list[dict[str, Any]] = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as pool:
        for row in pool.map(run_row, *zip(*grid, strict=True)):
            rows.append(row)
            print(f"mu {row['friction']:.1f} F {row['force_n']:4.0f} N x{row['speed']}: "
                  f"RMS {row['force_rms_error_n']:.3f} N, chatter {row['chatter_n']:.3f} N, "
                  f"missed {row['missed'] or '-'} ({row['wall_s']:.1f} s)",
                  file=sys.stderr, flush=True)
    table = format_table(rows)
    print(table)
    if args.markdown is not None:
        args.markdown.write_text(table + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
