"""The stiffness study and its measures: a shortened real study, synthetic traces, failures."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.apps.study.analysis import (
    analyse_trace,
    error_spectrum,
    filtered_equilibrium,
    load_trace,
)
from qpwipe.apps.study.run import run_study
from qpwipe.apps.study.specs import RunOutcome, RunSpec
from qpwipe.apps.study.sweeps import stiffness_specs, sweep_specs
from qpwipe.behaviours.wiping import Phase
from qpwipe.cli.study import main
from qpwipe.motion import TrapezoidalProfile

PNG = b"\x89PNG\r\n\x1a\n"


# ------------------------------------------------------------------ a shortened real study
@pytest.mark.slow
def test_short_stiffness_study_writes_its_table_and_figures_and_qp_wins(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "study"
    code = main(["stiffness", "--values", "230", "270", "--laps", "1", "--lap-duration", "3",
                 "--jobs", "2", "--no-video", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert "[3/3]" in captured.err and "impedance K=270" in captured.err
    table = json.loads((out / "table.json").read_text())
    assert table["study"] == "stiffness"
    rows = {r["key"]: r for r in table["rows"]}
    assert set(rows) == {"impedance_K230", "impedance_K270", "qp"}
    md = (out / "table.md").read_text()
    assert md.count("\n| ") == 4  # header + 3 rows
    for key, row in rows.items():
        assert row["status"] == "ok", row
        assert row["completed"] is True
        for name in ("tracking_rms_mm", "tracking_max_mm", "force_mean_n", "force_std_n",
                     "contact_lost_ms", "coverage", "limit_violations", "osc_mm",
                     "spiral_mm_per_lap", "lag_mm", "radius_error_mm"):
            assert row[name] is not None and math.isfinite(row[name]), (key, name)
        assert len(row["radial_lap_mm"]) == 1
        for fig in ("tool_xyz.png", "top_view.png"):
            assert (out / key / fig).read_bytes().startswith(PNG)
        trace = load_trace(out / key / "trace.npz")
        again = analyse_trace(trace)
        assert again["lag_mm"] == pytest.approx(row["lag_mm"])
    for fig in ("top_views.png", "path_errors.png", "spectra.png"):
        assert (out / fig).read_bytes().startswith(PNG)
    assert not (out / "side_by_side.mp4").exists()  # --no-video
    qp = rows["qp"]
    impedance = [rows["impedance_K230"], rows["impedance_K270"]]
    assert qp["tracking_rms_mm"] < 0.1 * min(r["tracking_rms_mm"] for r in impedance)
    assert qp["limit_violations"] == 0
    for r in impedance:
        assert r["damping_stiffness"] == 200.0
        # the reconstructed filtered equilibrium is the controller's own
        assert r["equilibrium_reconstruction_error_mm"] < 1e-6
        assert r["filter_lag_mm"] + r["deflection_lag_mm"] == pytest.approx(r["lag_mm"])
    # stiffer: less spring deflection behind the equilibrium (the filter lag is K-independent)
    assert rows["impedance_K270"]["deflection_lag_mm"] < rows["impedance_K230"]["deflection_lag_mm"]
    assert rows["impedance_K270"]["filter_lag_mm"] == pytest.approx(
        rows["impedance_K230"]["filter_lag_mm"], rel=1e-6)


# ------------------------------------------------------------------ failures do not crash
def _exploding_runner(spec: RunSpec) -> RunOutcome:
    """A worker that raises (module level so that the pool can pickle it)."""
    raise RuntimeError(f"boom in {spec.key}")


def test_a_run_that_raises_is_a_failed_row_with_its_reason(tmp_path: Path) -> None:
    # jobs=1: in-process; the scenario is invalid (negative friction), caught by the worker
    bad = RunSpec("bad", "qp", friction=-1.0)
    result = run_study("stiffness", [bad], tmp_path / "a", jobs=1, figures=False)
    row = result.rows[0]
    assert row["status"].startswith("failed: ConfigError")
    assert "board_friction" in row["status"]
    assert row["tracking_rms_mm"] is None
    table = json.loads((tmp_path / "a" / "table.json").read_text())
    assert table["rows"][0]["status"] == row["status"]
    assert "failed" in (tmp_path / "a" / "table.md").read_text()
    # in the pool: an exception escaping the worker function is caught by the parent
    specs = [RunSpec("x", "qp"), RunSpec("y", "qp")]
    result = run_study("sweep", specs, tmp_path / "b", jobs=2, figures=True,
                       runner=_exploding_runner)
    assert [r["status"] for r in result.rows] == ["failed: RuntimeError: boom in x",
                                                 "failed: RuntimeError: boom in y"]
    assert (tmp_path / "b" / "table.md").exists()


def test_command_line_rejects_bad_values() -> None:
    with pytest.raises(SystemExit) as exc:
        main(["stiffness", "--values", "-3"])
    assert exc.value.code == 2
    assert main(["sweep", "--what", "all"]) == 2  # moved to the robustness study
    with pytest.raises(SystemExit):
        main(["stiffness", "--jobs", "0"])


def test_specs_of_the_studies() -> None:
    specs = stiffness_specs()
    assert [(s.controller, s.stiffness) for s in specs] == [
        ("impedance", 230.0), ("impedance", 250.0), ("impedance", 270.0), ("qp", None)]
    assert all(s.friction == 0.5 and s.damping_stiffness == 200.0 for s in specs)
    data = specs[0].scenario_dict()
    assert data["impedance"] == {"translational_stiffness": 230.0, "damping_stiffness": 200.0}
    sweep = sweep_specs("all")
    assert len(sweep) == 2 * (4 + 2 + 1)
    assert {s.friction for s in sweep if s.group == "friction"} == {0.1, 0.3, 0.5, 0.8}
    assert {s.mass_scale for s in sweep if s.group == "mass"} == {0.9, 1.1}
    fast = [s for s in sweep if s.group == "speed"]
    assert fast[0].scenario_dict()["task"]["lap_duration_s"] == pytest.approx(2.5)
    assert all(s.stiffness == 250.0 for s in sweep if s.controller == "impedance")
    assert [s.group for s in sweep_specs("mass")][:2] == ["nominal", "nominal"]
    # the seed's robot by default, the FR3 when asked; the scenario is built for it
    assert {s.robot for s in (*specs, *sweep)} == {"panda"}
    assert data["robot"] == {"model": "panda"}
    fr3 = stiffness_specs(robot="fr3")
    assert {s.robot for s in fr3} == {"fr3"}
    scenario = scenario_from_dict(fr3[-1].scenario_dict())
    assert scenario.robot.model == "fr3" and scenario.scene.robot == "fr3"
    assert {s.robot for s in sweep_specs("speed", robot="fr3")} == {"fr3"}


def test_command_line_robot_choice(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import qpwipe.cli.study as cli_study

    seen: list[set[str]] = []

    def fake_run(kind, specs, out, jobs, stream, figures, info):  # type: ignore[no-untyped-def]
        seen.append({s.robot for s in specs})
        raise KeyboardInterrupt  # stop before anything runs

    monkeypatch.setattr(cli_study, "run_study", fake_run)
    assert main(["stiffness", "--quiet", "--out", str(tmp_path)]) == 130
    assert main(["stiffness", "--robot", "fr3", "--quiet", "--out", str(tmp_path)]) == 130
    assert seen == [{"panda"}, {"fr3"}]
    with pytest.raises(SystemExit):
        main(["stiffness", "--robot", "fer"])


# ------------------------------------------------------------------ the measures, synthetic
def _synthetic(actual: Any, laps: int = 2, lap_s: float = 5.0, rho: float = 0.1
               ) -> dict[str, Any]:
    """A trace of the seed's circle (WIPE only, ramp 0.5 s) with ``actual(t_circle, theta,
    des_xy) -> act_xy`` [m] in the board frame around the centre."""
    dt = 1e-3
    ramp = 0.5
    t_f = laps * lap_s
    profile = TrapezoidalProfile(0.0, 2 * math.pi * rho * laps, t_f)
    t = np.arange(0.0, ramp + t_f, dt)
    s = np.array([profile.sample_scalar(max(ti - ramp, 0.0))[0] for ti in t])
    theta = s / rho
    centre = np.array([0.5, 0.0, 0.02])
    des = np.column_stack([rho * np.cos(theta), rho * np.sin(theta)])
    act = actual(t - ramp, theta, des)
    z = np.full((len(t), 1), 0.0)
    return {
        "t": t, "phase": np.full(len(t), int(Phase.WIPE)),
        "p_des": centre + np.hstack([des, z]), "p_act": centre + np.hstack([act, z]),
        "centre": centre, "radius": rho, "board_R": np.eye(3), "normal": np.array([0, 0, 1.0]),
        "wipe_start": 0.0, "force_ramp_s": ramp, "t_c": profile.t_c, "t_f": t_f, "laps": laps,
    }


def test_perfect_tracking_measures_zero() -> None:
    m = analyse_trace(_synthetic(lambda t, th, d: d.copy()))
    for key in ("lag_mm", "radius_error_mm", "spiral_mm_per_lap", "spiral_growth_mm", "osc_mm"):
        assert abs(m[key]) < 1e-9, key


def test_a_growing_spiral_is_measured_per_lap() -> None:
    rho = 0.1

    def spiral(t: np.ndarray, th: np.ndarray, d: np.ndarray) -> np.ndarray:
        r = rho - 0.004 * th / (2 * math.pi)  # 4 mm further inside every lap
        return np.column_stack([r * np.cos(th), r * np.sin(th)])

    m = analyse_trace(_synthetic(spiral, laps=2))
    assert m["spiral_mm_per_lap"] == pytest.approx(4.0, rel=1e-3)
    # time-averaged lap coordinate in lap 1 of the seed's trapezoid (t_c = t_f / 3): 0.3611
    mean_lap_1 = (0.5 * (10 / 3) / 3 + 0.75 * (5 - 10 / 3)) / 5
    assert m["radial_lap_mm"][0] == pytest.approx(4.0 * mean_lap_1, rel=1e-2)
    assert m["radial_lap_mm"][1] == pytest.approx(4.0 * (2 - mean_lap_1), rel=1e-2)
    assert m["spiral_growth_mm"] == pytest.approx(4.0 * (2 - 2 * mean_lap_1), rel=1e-2)
    assert m["radius_error_mm"] == pytest.approx(-4.0, abs=0.3)  # mid-way, cruise 0.5-1.5 laps
    assert m["cruise_growth_mm"] == pytest.approx(2.0, rel=0.05)
    assert abs(m["lag_mm"]) < 1e-6


def test_a_constant_lag_and_an_oscillation() -> None:
    rho = 0.1
    lag_rad = 0.03 / rho  # 30 mm of arc behind

    def lagging(t: np.ndarray, th: np.ndarray, d: np.ndarray) -> np.ndarray:
        a = th - lag_rad
        return np.column_stack([rho * np.cos(a), rho * np.sin(a)])

    m = analyse_trace(_synthetic(lagging))
    chord = 2 * rho * math.sin(lag_rad / 2)
    assert m["lag_mm"] == pytest.approx(chord * math.cos(lag_rad / 2) * 1e3, rel=1e-6)
    assert m["radius_error_mm"] == pytest.approx(0.0, abs=1e-9)
    assert m["osc_mm"] < 0.05

    amplitude = 0.002

    def ringing(t: np.ndarray, th: np.ndarray, d: np.ndarray) -> np.ndarray:
        r = rho + amplitude * np.sin(2 * math.pi * 5.0 * t)
        return np.column_stack([r * np.cos(th), r * np.sin(th)])

    m = analyse_trace(_synthetic(ringing))
    assert m["osc_mm"] == pytest.approx(amplitude / math.sqrt(2) * 1e3, rel=0.03)
    assert m["osc_peak_hz"] == pytest.approx(5.0, abs=0.15)


def test_error_spectrum_obeys_parseval() -> None:
    rng = np.random.default_rng(3)
    x = rng.normal(size=4000)
    f, P = error_spectrum(x)
    detrended = x - np.polyval(np.polyfit(np.arange(4000), x, 1), np.arange(4000))
    assert f[-1] == pytest.approx(500.0)
    assert P.sum() == pytest.approx(np.mean(detrended ** 2), rel=0.1)
    t = np.arange(5000) * 1e-3
    f, P = error_spectrum(np.sin(2 * math.pi * 40.0 * t))
    assert f[np.argmax(P)] == pytest.approx(40.0, abs=0.3)
    assert P.sum() == pytest.approx(0.5, rel=0.01)


def test_filtered_equilibrium_is_franka_ros_filter() -> None:
    target = np.zeros((400, 3))
    target[100:] = [0.1, 0.0, 0.0]
    eq = filtered_equilibrium(target, 0.005)
    assert np.all(eq[:101] == 0.0)  # the new target acts one cycle later
    assert eq[101, 0] == pytest.approx(0.0005)
    assert eq[300, 0] == pytest.approx(0.1 * (1 - 0.995 ** 200))
    # hold cycles (the law did not run) freeze the filter
    active = np.ones(400, dtype=bool)
    active[150:250] = False
    held = filtered_equilibrium(target, 0.005, active)
    np.testing.assert_array_equal(held[151:251], np.repeat(held[150:151], 100, axis=0))
    assert held[300, 0] == pytest.approx(0.1 * (1 - 0.995 ** 100))
