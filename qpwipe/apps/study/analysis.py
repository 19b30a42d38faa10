"""The measures of one study run (on top of :func:`qpwipe.apps.wipe.metrics.compute_metrics`).

All are computed from the run's trace during WIPE after the force ramp (the circle itself), in
the board plane, with the in-plane error ``e = p_des - p_act`` expressed in the path frame of
the desired point: along the path (``e_t``, > 0 when the tool trails the reference) and radial
(``e_n``, > 0 when the tool is outside the reference):

``lag_mm``
    mean along-path error ``e_t`` during the cruise of the trapezoidal profile [mm];
``radius_error_mm``
    mean of ``|p_act - c| - rho`` during the cruise [mm] (< 0: the tool runs a smaller circle);
``radial_lap_mm``
    mean ``| |p_act - c| - rho |`` in each lap [mm] (laps counted on the reference);
``spiral_mm_per_lap``
    least-squares slope of ``| |p_act - c| - rho |`` against the lap coordinate
    ``lambda = s / (2 pi rho)`` of the reference [mm/lap]: > 0 when the radial error grows lap
    after lap (the seed's spiral), ~ 0 when it does not;
``spiral_growth_mm``
    ``radial_lap_mm`` of the last lap minus the first [mm] (None for one lap);
``cruise_growth_mm``
    mean ``| |p_act - c| - rho |`` in the second half of the cruise minus the first half [mm]:
    the growth of the radial error at constant speed, i.e. accumulation rather than the
    speed-driven contraction;
``osc_mm``
    RMS [mm] of the part of ``(e_t, e_n)`` above :data:`OSC_CUTOFF_HZ` (2 Hz): both components
    detrended (mean and slope removed), Hann-windowed, FFT, the power above the cut-off summed
    (Parseval, corrected for the window's power). The path frame keeps the slow lag near 0 Hz
    (in base x, y it would rotate at the lap rate); the path's own content (lap rate 0.2 Hz at
    5 s a lap, and the trapezoid's corners) and the arm's Cartesian mode under K = 230-270 N/m
    (about 1.0-1.1 Hz with the ~5 kg apparent mass at the board) lie below the cut-off, so the
    band holds the abrupt, jerky part of the motion;
``osc_peak_hz``
    frequency [Hz] of the largest spectral line above the cut-off;
``approach_overshoot_mm``, ``approach_peak_s``
    the step response at the end of the approach: the largest in-plane excursion of the tool
    past the hover point along the approach direction during the descent that follows, until
    it touches (DESCEND, or the first probe's descent in PROBE: the in-plane reference is at
    rest there) [mm], and when it peaks after the reference stopped [s];
``filter_lag_mm``, ``deflection_lag_mm``
    (impedance runs) the lag split in two: reference to the controller's filtered equilibrium
    (franka_ros' 0.005-per-cycle target filter, reconstructed from the log exactly as the
    controller computes it), and equilibrium to tool (the spring's deflection under friction,
    damping and inertia), both along the path during the cruise [mm].
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

OSC_CUTOFF_HZ = 2.0
"""Lower edge [Hz] of the band the oscillation measure ``osc_mm`` sums."""


def filtered_equilibrium(target: NDArray[np.float64], factor: float,
                         active: NDArray[np.bool_] | None = None) -> NDArray[np.float64]:
    """The impedance controller's filtered equilibrium at each cycle [m], from its targets.

    franka_ros (and :class:`~qpwipe.baselines.impedance.ImpedanceController`) uses ``x_d[k]``
    in cycle ``k`` and then sets ``x_d[k+1] = x_d[k] + factor (target[k] - x_d[k])``, with
    ``x_d[0] = target[0]``. A safe-hold cycle does not run the law, nor the filter.

    Args:
        target: The equilibrium targets, one row per cycle [m], shape (n, 3).
        factor: The filter factor per cycle (0.005).
        active: Per cycle, whether the law ran (False: a hold cycle); None = every cycle.

    Returns:
        ``x_d`` per cycle, shape (n, 3).
    """
    target = np.asarray(target, dtype=float)
    out = np.empty_like(target)
    if len(target) == 0:
        return out
    ran = np.ones(len(target), dtype=bool) if active is None else np.asarray(active, dtype=bool)
    x = target[0].copy()
    keep = 1.0 - factor
    for k in range(len(target)):
        out[k] = x
        if ran[k]:
            x = keep * x + factor * target[k]
    return out


def path_frame(trace: dict[str, Any]) -> dict[str, NDArray[np.float64]] | None:
    """Board-plane coordinates of the circle part of a trace (None when there is none)."""
    from qpwipe.behaviours.wiping import Phase

    t = np.asarray(trace["t"], dtype=float)
    phase = np.asarray(trace["phase"])
    t0 = float(trace["wipe_start"]) + float(trace["force_ramp_s"])
    sel = (phase == int(Phase.WIPE)) & (t >= t0)
    if np.count_nonzero(sel) < 16 or not math.isfinite(t0):
        return None
    R = np.asarray(trace["board_R"], dtype=float)[:, :2]
    c = np.asarray(trace["centre"], dtype=float)
    d = (np.asarray(trace["p_des"])[sel] - c) @ R
    a = (np.asarray(trace["p_act"])[sel] - c) @ R
    r_des = np.linalg.norm(d, axis=1)
    r_hat = d / np.maximum(r_des, 1e-12)[:, None]
    # The circle runs counter-clockwise about the board normal (CircularPath), t = n x r.
    t_hat = np.column_stack([-r_hat[:, 1], r_hat[:, 0]])
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    frame = {
        "t": t[sel] - t0, "des": d, "act": a, "r_hat": r_hat, "t_hat": t_hat,
        "lap": np.abs(theta - theta[0]) / (2.0 * math.pi),
    }
    if "p_eq" in trace:
        frame["eq"] = (np.asarray(trace["p_eq"])[sel] - c) @ R
    return frame


def error_spectrum(e: NDArray[np.float64], dt: float = 1e-3
                   ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """One-sided power spectrum of an error signal [m^2 per bin] (sums to its mean square).

    Each column of ``e`` (shape (n,) or (n, m)) is detrended (least-squares line removed),
    Hann-windowed and transformed; the columns' powers are added, and the window's power is
    corrected for so that ``P.sum()`` is the detrended signal's mean square.

    Args:
        e: The signal [m], sampled every ``dt`` [s].
        dt: Sample period [s].

    Returns:
        ``(f, P)``: frequencies [Hz] and the power of each bin [m^2].
    """
    x = np.asarray(e, dtype=float)
    if x.ndim == 1:
        x = x[:, None]
    n = len(x)
    s = np.arange(n, dtype=float)
    A = np.column_stack([np.ones(n), s])
    coef, *_ = np.linalg.lstsq(A, x, rcond=None)
    x = x - A @ coef
    w = np.hanning(n)
    X = np.fft.rfft(x * w[:, None], axis=0)
    P = np.sum(np.abs(X) ** 2, axis=1) / (n * n * float(np.mean(w * w)))
    P[1:] *= 2.0
    if n % 2 == 0:
        P[-1] /= 2.0
    freqs = np.asarray(np.fft.rfftfreq(n, dt), dtype=np.float64)
    return freqs, np.asarray(P, dtype=np.float64)


def approach_overshoot(trace: dict[str, Any]) -> dict[str, float | None]:
    """The step response at the end of the approach (see the module docstring).

    Returns:
        ``approach_overshoot_mm`` [mm] (> 0: the tool went past the hover point) and
        ``approach_peak_s`` [s after DESCEND began]; None when there is no DESCEND or the
        approach had no in-plane motion.
    """
    from qpwipe.behaviours.wiping import Phase

    out: dict[str, float | None] = {"approach_overshoot_mm": None, "approach_peak_s": None}
    phase = np.asarray(trace["phase"])
    after = np.flatnonzero(phase != int(Phase.APPROACH))
    if len(after) < 2:
        return out
    t = np.asarray(trace["t"], dtype=float)
    p_des, p_act = np.asarray(trace["p_des"]), np.asarray(trace["p_act"])
    n = np.asarray(trace["normal"], dtype=float)
    first = int(after[0])
    hover = p_des[first]
    # the descent after the approach, in its phase, until the touch (1 N; a trace without
    # forces: the whole phase)
    force = trace.get("f_meas")
    touched = (np.zeros(len(phase) - first, dtype=bool) if force is None
               else np.asarray(force, dtype=float)[first:] > 1.0)
    ends = np.flatnonzero(touched | (phase[first:] != phase[first]))
    desc = np.arange(first, first + (int(ends[0]) if len(ends) else len(touched)))
    if len(desc) < 2 or phase[first] not in (int(Phase.PROBE), int(Phase.DESCEND)):
        return out
    u = hover - p_act[0]
    u = u - float(u @ n) * n
    length = float(np.linalg.norm(u))
    if length < 1e-3:
        return out
    u /= length
    past = (p_act[desc] - hover) @ u
    k = int(np.argmax(past))
    out["approach_overshoot_mm"] = float(past[k] * 1e3)
    out["approach_peak_s"] = float(t[desc[k]] - t[desc[0]])
    return out


def load_trace(path: str | Path) -> dict[str, Any]:
    """Read a run's ``trace.npz`` back (0-d arrays as Python scalars), for :func:`analyse_trace`
    or the plots."""
    with np.load(path) as data:
        return {k: (data[k].item() if data[k].ndim == 0 else np.array(data[k])) for k in data}


def analyse_trace(trace: dict[str, Any], osc_cutoff_hz: float = OSC_CUTOFF_HZ
                  ) -> dict[str, Any]:
    """The study's measures of one run (see the module docstring) from its trace.

    Args:
        trace: ``t`` [s], ``phase``, ``p_des``, ``p_act`` [m] (and ``p_eq`` for an impedance
            run), ``centre`` [m], ``radius`` [m], ``board_R``, ``wipe_start`` [s],
            ``force_ramp_s`` [s], ``t_c`` and ``t_f`` of the wiping profile [s], ``laps``.
        osc_cutoff_hz: Lower edge of the oscillation band [Hz].

    Returns:
        ``lag_mm``, ``radius_error_mm``, ``radial_lap_mm`` (list), ``spiral_mm_per_lap``,
        ``spiral_growth_mm``, ``cruise_growth_mm``, ``osc_mm``, ``osc_peak_hz``,
        ``osc_cutoff_hz``, ``approach_overshoot_mm``, ``approach_peak_s``, and for
        impedance runs ``filter_lag_mm``, ``deflection_lag_mm``, ``equilibrium_radius_error_mm``;
        None values when the run never reached the circle.
    """
    keys = ("lag_mm", "radius_error_mm", "spiral_mm_per_lap", "spiral_growth_mm",
            "cruise_growth_mm", "osc_mm", "osc_peak_hz")
    out: dict[str, Any] = dict.fromkeys(keys)
    out["radial_lap_mm"] = []
    out["osc_cutoff_hz"] = osc_cutoff_hz
    out.update(approach_overshoot(trace))
    frame = path_frame(trace)
    if frame is None:
        return out
    t, des, act = frame["t"], frame["des"], frame["act"]
    t_hat, r_hat, lap = frame["t_hat"], frame["r_hat"], frame["lap"]
    rho = float(trace["radius"])
    err = des - act
    e_t = np.sum(err * t_hat, axis=1)
    e_n = -np.sum(err * r_hat, axis=1)
    radial = np.linalg.norm(act, axis=1) - rho
    t_c, t_f = float(trace["t_c"]), float(trace["t_f"])
    cruise = (t >= t_c) & (t <= t_f - t_c)
    if np.count_nonzero(cruise) < 10:  # triangular profile: take the middle third
        cruise = (t >= t_f / 3.0) & (t <= 2.0 * t_f / 3.0)
    if np.count_nonzero(cruise) < 10:
        cruise = np.ones_like(t, dtype=bool)
    out["lag_mm"] = float(np.mean(e_t[cruise]) * 1e3)
    out["radius_error_mm"] = float(np.mean(radial[cruise]) * 1e3)
    laps = int(trace["laps"])
    per_lap = []
    for k in range(laps):
        m = (lap >= k) & (lap < k + 1)
        per_lap.append(float(np.mean(np.abs(radial[m])) * 1e3) if np.any(m) else math.nan)
    out["radial_lap_mm"] = per_lap
    if len(lap) > 2 and np.ptp(lap) > 0.0:
        out["spiral_mm_per_lap"] = float(np.polyfit(lap, np.abs(radial), 1)[0] * 1e3)
    out["spiral_growth_mm"] = per_lap[-1] - per_lap[0] if laps >= 2 else None
    tc = t[cruise]
    if len(tc) >= 20:
        mid = 0.5 * (tc[0] + tc[-1])
        abs_r = np.abs(radial[cruise])
        out["cruise_growth_mm"] = float(
            (np.mean(abs_r[tc >= mid]) - np.mean(abs_r[tc < mid])) * 1e3)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 1e-3
    f, P = error_spectrum(np.column_stack([e_t, e_n]), dt)
    band = f > osc_cutoff_hz
    if np.any(band):
        out["osc_mm"] = float(math.sqrt(float(np.sum(P[band]))) * 1e3)
        out["osc_peak_hz"] = float(f[band][int(np.argmax(P[band]))])
    if "eq" in frame:
        eq = frame["eq"]
        out["filter_lag_mm"] = float(np.mean(np.sum((des - eq) * t_hat, axis=1)[cruise]) * 1e3)
        out["deflection_lag_mm"] = float(
            np.mean(np.sum((eq - act) * t_hat, axis=1)[cruise]) * 1e3)
        out["equilibrium_radius_error_mm"] = float(
            np.mean(np.linalg.norm(eq, axis=1)[cruise] - rho) * 1e3)
    return out
