"""The robustness study: its grid file, its per-row targets, and the Dask path against the same
rows run in this process."""

from __future__ import annotations

import dataclasses
import json
import math
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from qpwipe.apps.scenario import Scenario
from qpwipe.apps.study.robustness import engine
from qpwipe.apps.study.robustness.engine import dask_client
from qpwipe.apps.study.robustness.grid import (
    BUILTIN_GRIDS,
    builtin_grid_text,
    grid_rows,
    load_grid,
    parse_grid,
)
from qpwipe.apps.study.robustness.row import RowTask
from qpwipe.apps.study.robustness.run import plan_rows, run_robustness
from qpwipe.apps.study.robustness.targets import (
    check_row,
    force_metric,
    path_covers_ink,
    row_targets,
)
from qpwipe.cli.study import main
from qpwipe.errors import ConfigError, QpwipeError

PNG = b"\x89PNG\r\n\x1a\n"

# A short task: a 3 cm circle in 1.5 s, a fast approach and a short descent: about 7 s of
# simulated time a row.
TINY_BASE = """
[base]
task.laps = 1
task.radius_m = 0.03
task.lap_duration_s = 1.5
task.hover_height_m = 0.01
task.descend_speed_m_s = 0.02
task.retract_distance_m = 0.02
task.done_hold_s = 0.1
task.approach_velocity_m_s = 0.4
task.approach_acceleration_m_s2 = 1.0
"""

# Low frictions: there a run repeats itself to ~1e-12. (A run whose normal force chatters,
# losing and regaining contact, amplifies last-bit differences: two runs of the same such
# scenario in one process have differed by 15 % in tracking_rms_mm.)
TINY_GRID = TINY_BASE + """
[[axis]]
key = "scene.board_friction"
label = "mu"
values = [0.1, 0.4]

[[row]]
name = "fast-20N"
set = { speed = 2.0, task.wipe_force_n = 20.0 }

[[row]]
name = "cut-short"
set = { run.max_duration_s = 2.5 }
"""


# ------------------------------------------------------------------ the grid file
def test_axes_combine_as_a_product_then_the_extra_rows() -> None:
    grid = parse_grid("""
[[axis]]
key = "scene.board_friction"
label = "mu"
values = [0.2, 0.8]

[[axis]]
key = "task.wipe_force_n"
values = [5, 20.0]

[[axis]]
key = "speed"
values = [1.0, 2.0]

[[row]]
name = "heavy"
set = { perturbation.mass_scale = 1.1, task.wipe_force_n = 12.0 }

[[row]]
name = "quoted-keys"
set = { "scene.board_friction" = 0.3 }
""")
    rows = grid_rows(grid, refusals=False)  # feasibility: see the refused-row test
    assert [r.name for r in rows] == [
        "mu0.2-wipe_force_n5-speed1", "mu0.2-wipe_force_n5-speed2",
        "mu0.2-wipe_force_n20-speed1", "mu0.2-wipe_force_n20-speed2",
        "mu0.8-wipe_force_n5-speed1", "mu0.8-wipe_force_n5-speed2",
        "mu0.8-wipe_force_n20-speed1", "mu0.8-wipe_force_n20-speed2",
        "heavy", "quoted-keys"]
    default = Scenario()
    lap = default.task.lap_duration_s
    for row in rows[:8]:
        s = row.scenario
        assert s.scene.board_friction == row.values["scene.board_friction"]
        assert s.task.wipe_force_n == row.values["task.wipe_force_n"]
        assert s.task.lap_duration_s == pytest.approx(lap / row.values["speed"])
        assert s.task.laps == 1  # no [base]: the default scenario with one lap
        assert s.scene.perturbation.mass_scale == 1.0
        assert row.kind == "product"
    heavy = rows[8].scenario
    assert heavy.scene.perturbation.mass_scale == 1.1
    assert heavy.task.wipe_force_n == 12.0
    assert heavy.scene.board_friction == default.scene.board_friction  # only what it sets
    assert rows[9].scenario.scene.board_friction == 0.3
    assert rows[8].kind == "extra" and rows[8].values == {}


def test_base_table_and_base_file(tmp_path: Path) -> None:
    (tmp_path / "base.toml").write_text("[task]\nlaps = 3\nwipe_force_n = 8.0\n")
    (tmp_path / "grid.toml").write_text("""
[base]
file = "base.toml"
scene.board_friction = 0.25

[[axis]]
key = "perturbation.mass_scale"
values = [0.9]
""")
    rows = grid_rows(load_grid(tmp_path / "grid.toml"))
    s = rows[0].scenario
    assert (s.task.laps, s.task.wipe_force_n, s.scene.board_friction) == (3, 8.0, 0.25)
    assert s.scene.perturbation.mass_scale == 0.9


def test_unknown_keys_are_named() -> None:
    with pytest.raises(ConfigError, match=r"scene\.board_colour: unknown key") as exc:
        parse_grid('[[axis]]\nkey = "scene.board_colour"\nvalues = ["red"]\n', "g.toml")
    assert "g.toml" in str(exc.value) and "board_friction" in str(exc.value)  # the valid keys
    with pytest.raises(ConfigError, match=r"row paint: unknown key paint\.colour: the scenario "
                                          r"has no section \[paint\]"):
        parse_grid('[[row]]\nname = "paint"\nset = { paint.colour = "red" }\n')
    with pytest.raises(ConfigError, match=r"task\.lap_time: unknown key"):
        parse_grid('[base]\ntask.lap_time = 3.0\n')
    with pytest.raises(ConfigError, match="'laps' is not a scenario key"):
        parse_grid('[[row]]\nname = "x"\nset = { laps = 2 }\n')


def test_bad_values_are_named_by_key_and_value() -> None:
    with pytest.raises(ConfigError) as exc:
        parse_grid('[[axis]]\nkey = "scene.board_friction"\nvalues = [0.5, -1.0]\n')
    text = str(exc.value)
    assert "axis scene.board_friction value -1.0" in text
    assert "scene.board_friction: " in text and "must be > 0" in text
    with pytest.raises(ConfigError, match=r"row slow: speed must be a number > 0.*got 0"):
        parse_grid('[[row]]\nname = "slow"\nset = { speed = 0 }\n')
    with pytest.raises(ConfigError, match=r"row v: .*perturbation\.frictionloss"):
        parse_grid('[[row]]\nname = "v"\nset = { perturbation.frictionloss = [0.5] }\n')


def test_malformed_grids_are_rejected_with_the_reason() -> None:
    cases = [
        ('[[axes]]\nkey = "speed"\nvalues = [1.0]\n', "unknown entry 'axes'"),
        ('[[axis]]\nkey = "speed"\nvalues = []\n', "values must be a non-empty list"),
        ('[[axis]]\nkey = "speed"\nvalues = [1.0, 1.0]\n', "values repeat"),
        ('[[axis]]\nkey = "friction"\nvalues = [1.0]\n', "key must be a scenario key"),
        ('[[axis]]\nkey = "speed"\nvalues = [1.0]\n[[axis]]\nkey = "speed"\nvalues = [2.0]\n',
         "an axis key appears twice"),
        ('[[row]]\nname = "a b"\nset = { speed = 2.0 }\n', "name must be a plain name"),
        ('[[row]]\nname = "a"\nset = { speed = 2.0 }\n[[row]]\nname = "a"\nset = { speed = 3.0 }\n',
         "two rows are named 'a'"),
        ('[run]\nbackend = "sim"\n', "unknown entry 'run'"),
        ('[base]\nrun.backend = "franka"\n', "runs in simulation"),
        ("[[axis]\n", "not valid TOML"),
    ]
    for text, message in cases:
        with pytest.raises(ConfigError, match=re.escape(message)):
            grid_rows(parse_grid(text))


@pytest.mark.slow
def test_an_infeasible_row_is_refused_not_a_grid_error() -> None:
    rows = grid_rows(parse_grid('[[row]]\nname = "too-hard"\nset = { task.wipe_force_n = 70.0 }\n'
                                '[[row]]\nname = "fine"\nset = { task.wipe_force_n = 15.0 }\n'))
    assert rows[0].refused is not None and "task.wipe_force_n: 70.0 N exceeds" in rows[0].refused
    assert rows[1].refused is None


@pytest.mark.slow
def test_the_default_grid() -> None:
    assert set(BUILTIN_GRIDS) == {"default", "sweep"}
    grid = load_grid()
    assert [(a.key, list(a.values)) for a in grid.axes] == [
        ("scene.board_friction", [0.1, 0.3, 0.5, 0.7, 0.9, 1.0]),
        ("task.wipe_force_n", [5.0, 10.0, 20.0]),
        ("speed", [1.0, 2.0])]
    rows = grid_rows(grid, refusals=False)
    product = [r for r in rows if r.kind == "product"]
    assert len(product) == 36
    assert all(r.scenario.task.laps == 1 for r in rows)
    extras = {r.name: r.scenario for r in rows if r.kind == "extra"}
    assert extras["mass-0.9"].scene.perturbation.mass_scale == 0.9
    assert extras["mass-1.1"].scene.perturbation.mass_scale == 1.1
    assert extras["joint-friction-0.5"].scene.perturbation.frictionloss == (0.5,) * 7
    noisy = extras["noise-1N-estimated"].sensor
    assert (noisy.mode, noisy.force_noise_std_n) == ("estimated", 1.0)
    assert len(rows) == 46
    sweep = grid_rows(load_grid("sweep"), refusals=False)
    assert [r.name for r in sweep] == ["mu0.1", "mu0.3", "mu0.5", "mu0.8", "mass-0.9",
                                       "mass-1.1", "speed-2"]
    assert sweep[-1].scenario.task.lap_duration_s == pytest.approx(2.5)
    assert all(r.scenario.task.laps == 2 for r in sweep)
    assert {r.scenario.robot.model for r in sweep} == {"panda"}  # the seed's arm


@pytest.mark.slow
def test_the_default_grids_board_rows_move_the_real_board_not_the_told_one() -> None:
    """Every board row tells the robot the nominal pose and moves the simulated board: 15 mm
    up or down along the normal, or 5 deg about the told board's x or y axis (the angle
    between the normals read back from the matrices)."""
    rows = {r.name: r.scenario for r in grid_rows(load_grid(), refusals=False)
            if r.name.startswith("board-")}
    assert sorted(rows) == ["board-down-15mm", "board-tilt-x+5deg", "board-tilt-x-5deg",
                            "board-tilt-y+5deg", "board-tilt-y-5deg", "board-up-15mm"]
    nominal = Scenario()
    for name, scenario in rows.items():
        assert scenario.board == nominal.board, name
        assert scenario.task == dataclasses.replace(nominal.task, laps=1), name
        real = np.array(scenario.scene.board_rotation)
        np.testing.assert_allclose(real @ real.T, np.eye(3), atol=1e-12)
        tilt = math.degrees(math.acos(float(real[2, 2])))
        dz = (scenario.scene.board_center[2] - nominal.board.center[2]) * 1e3
        if "tilt" in name:
            assert tilt == pytest.approx(5.0, abs=1e-9) and dz == 0.0, name
            axis = name.split("-")[2][0]  # the in-plane axis the normal turns about
            assert abs(real[2, 0 if axis == "y" else 1]) == pytest.approx(math.sin(
                math.radians(5.0)), abs=1e-12), name
        else:
            assert tilt == 0.0 and dz == pytest.approx(15.0 if "up" in name else -15.0), name


# ------------------------------------------------------------------ the targets
def _metrics(**over: Any) -> dict[str, Any]:
    good = {"tracking_rms_mm": 0.5, "tracking_max_mm": 2.0, "force_rms_error_n": 0.5,
            "contact_lost_ms": 0.0, "approach_peak_force_n": 10.0, "limit_violations": 0,
            "solver_failures": 0, "coverage": 0.99, "completed": True}
    good.update(over)
    return good


def test_the_force_targets_scale_with_the_setpoint() -> None:
    for setpoint, force_bound in ((5.0, 1.0), (10.0, 1.0), (20.0, 2.0), (40.0, 4.0)):
        bounds = {t.name: t.bound for t in row_targets(setpoint)}
        assert bounds["force_rms_error"] == pytest.approx(force_bound)
        assert bounds["approach_peak_force"] == pytest.approx(1.5 * setpoint)
        assert bounds["tracking_rms_mm"] == 1.0 and bounds["tracking_max_mm"] == 3.0
    # 1.5 N of force error fails at 10 N, passes at 20 N; a 25 N approach peak the reverse
    assert check_row(_metrics(force_rms_error_n=1.5), 10.0, True).missed == ("force_rms_error",)
    assert check_row(_metrics(force_rms_error_n=1.5, approach_peak_force_n=25.0), 20.0,
                     True).passed
    assert check_row(_metrics(approach_peak_force_n=25.0), 10.0, True).missed == (
        "approach_peak_force",)


def test_every_target_is_checked_and_the_missed_ones_named() -> None:
    assert check_row(_metrics(), 10.0, True).passed
    at_bounds = _metrics(tracking_rms_mm=1.0, tracking_max_mm=3.0, force_rms_error_n=1.0,
                         approach_peak_force_n=15.0, coverage=0.95)
    assert check_row(at_bounds, 10.0, True).passed
    over = {"tracking_rms_mm": 1.01, "tracking_max_mm": 3.1, "force_rms_error_n": 1.01,
            "contact_lost_ms": 1.0, "approach_peak_force_n": 15.1, "limit_violations": 2,
            "solver_failures": 1, "coverage": 0.9, "completed": False}
    for key, value in over.items():
        check = check_row(_metrics(**{key: value}), 10.0, True)
        assert not check.passed and len(check.missed) == 1, key
        assert check.checks[check.missed[0]]["value"] == value
    everything = check_row(_metrics(**over), 10.0, True)
    assert everything.missed == ("tracking_rms_mm", "tracking_max_mm", "force_rms_error",
                                 "contact_lost_ms", "approach_peak_force", "coverage",
                                 "limit_violations", "solver_failures", "completed")
    # a metric the run did not produce (no WIPE phase) misses
    assert check_row(_metrics(tracking_rms_mm=None), 10.0, True).missed == ("tracking_rms_mm",)
    # the coverage counts only where the path covers the ink, and where it is measured
    assert check_row(_metrics(coverage=0.1), 10.0, False).passed
    assert check_row(_metrics(coverage=None), 10.0, True).passed


def test_the_true_force_is_preferred_where_the_metrics_carry_it() -> None:
    measured_only = _metrics(force_rms_error_n=1.4)
    assert force_metric(measured_only) == ("force_rms_error_n", "measured")
    split = _metrics(force_rms_error_n=0.4, force_rms_error_measured_n=1.4)
    assert force_metric(split) == ("force_rms_error_n", "true")
    check = check_row(split, 10.0, True)
    assert check.passed and check.force_source == "true"
    robot = _metrics(force_rms_error_n=None, force_rms_error_measured_n=1.4)
    assert force_metric(robot) == ("force_rms_error_measured_n", "measured")
    assert check_row(robot, 10.0, True).missed == ("force_rms_error",)
    # a simulated run that faulted before WIPE: no force error of either kind, the true one
    # known to exist, so the row is held to (and misses) the true one
    faulted = _metrics(force_rms_error_n=None, force_rms_error_measured_n=None,
                       true_force_known=True, completed=False)
    assert force_metric(faulted) == ("force_rms_error_n", "true")
    assert check_row(faulted, 10.0, True).force_source == "true"


def test_path_covers_ink() -> None:
    default = Scenario()
    assert path_covers_ink(default)
    assert not path_covers_ink(default.replace("task", radius_m=0.05))
    assert not path_covers_ink(default.replace("task", circle_center=[0.52, 0.0, 0.02]))


# ------------------------------------------------------------------ the study machinery
def _canned(task: RowTask) -> dict[str, Any]:
    """A worker's result without simulating (for the machinery's bookkeeping only)."""
    mu = task.scenario["scene"]["board_friction"]
    return {"row_id": task.row_id, "status": "ok", "metrics": _metrics(tracking_rms_mm=mu),
            "measures": {}, "wall_s": 0.0, "worker": "here", "error_detail": None}


@pytest.mark.slow
def test_ctrl_c_keeps_the_finished_rows_and_resume_runs_only_the_rest(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    grid = parse_grid('[[axis]]\nkey = "scene.board_friction"\nvalues = [0.5, 2.0, 3.0]\n'
                      '[[row]]\nname = "refused"\nset = { task.wipe_force_n = 70.0 }\n')
    calls: list[str] = []

    def interrupted(task: RowTask) -> dict[str, Any]:
        calls.append(task.row_id)
        if len(calls) == 2:
            raise KeyboardInterrupt
        return _canned(task)

    monkeypatch.setattr(engine, "run_row", interrupted)
    out = tmp_path / "study"
    with pytest.raises(KeyboardInterrupt):
        run_robustness(grid, out, ("qp",), in_process=True, figures=False)
    assert calls == ["qp-board_friction0.5", "qp-board_friction2"]  # the refused row never ran
    table = json.loads((out / "table.json").read_text())
    status = {r["id"]: r["status"] for r in table["rows"]}
    assert status["qp-board_friction0.5"] == "ok"
    assert status["qp-board_friction2"] == status["qp-board_friction3"] == "not run: interrupted"
    assert status["qp-refused"].startswith("refused: the scenario: task.wipe_force_n: 70.0 N")
    assert table["interrupted"] is True
    saved = json.loads((out / "rows" / "qp-board_friction0.5" / "row.json").read_text())
    assert saved["passed"] is True and saved["scenario"]["scene"]["board_friction"] == 0.5
    assert "not run: interrupted" in (out / "table.md").read_text()

    calls.clear()
    monkeypatch.setattr(engine, "run_row", lambda task: (calls.append(task.row_id),
                                                         _canned(task))[1])
    result = run_robustness(grid, out, ("qp",), in_process=True, figures=True, resume=True)
    assert calls == ["qp-board_friction2", "qp-board_friction3"]
    assert [r["status"] for r in result.rows][:3] == ["ok", "ok", "ok"]
    # tracking_rms_mm = mu in the canned results: 2 and 3 mm miss the 1 mm target
    assert [r["passed"] for r in result.rows] == [True, False, False, False]
    assert result.rows[1]["missed"] == ["tracking_rms_mm"]
    assert result.counts["qp"] == {"passed": 1, "finished": 4, "total": 4}
    assert (out / "robustness.png").read_bytes().startswith(PNG)


def _assert_close(got: Any, want: Any, where: str) -> None:
    """``got`` equals ``want`` (nested dicts and lists), numbers to a relative 1e-6."""
    if isinstance(want, dict):
        assert set(got) == set(want), where
        for k in want:
            _assert_close(got[k], want[k], f"{where}.{k}")
    elif isinstance(want, list):
        assert len(got) == len(want), where
        for i, (g, w) in enumerate(zip(got, want, strict=True)):
            _assert_close(g, w, f"{where}[{i}]")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-6, abs=1e-9), where
    else:
        assert got == want, where


@pytest.mark.slow
def test_the_dask_path_gives_the_rows_of_the_in_process_path(tmp_path: Path) -> None:
    grid = parse_grid(TINY_GRID, "tiny")
    # both with row files: the job's metrics then say what it streamed (log_stream)
    here = run_robustness(grid, tmp_path / "here", ("qp",), in_process=True, row_files=True,
                          figures=False)
    dask = run_robustness(grid, tmp_path / "dask", ("qp",), workers=2, row_files=True,
                          figures=True, timeout_s=900.0)
    assert "local Dask cluster at tcp://127.0.0.1:" in dask.cluster
    assert [r["id"] for r in dask.rows] == ["qp-mu0.1", "qp-mu0.4", "qp-fast-20N",
                                            "qp-cut-short"]
    # the host's timing, not the simulation: wall times and the loop's lateness
    skip = ("wall_time_s", "step_us_p50", "step_us_p99", "loop", "late_commands",
            "command_success_rate", "longest_miss_run", "loss_warnings")
    for a, b in zip(here.rows, dask.rows, strict=True):
        assert b["status"] == a["status"], (a["status"], b["status"])
        assert b["passed"] == a["passed"] and b["missed"] == a["missed"]
        assert b["worker"] != a["worker"]  # another process did it
        assert set(b["metrics"]) == set(a["metrics"])
        for key, value in a["metrics"].items():
            if key in skip:
                continue
            if key == "board_estimate" and value is not None:  # its planning pieces' times
                # are the host's too (None: the probes had not all touched)
                _assert_close({k: v for k, v in b["metrics"][key].items() if k != "planning_us"},
                              {k: v for k, v in value.items() if k != "planning_us"}, key)
                continue
            if isinstance(value, float):
                assert b["metrics"][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
            else:
                assert b["metrics"][key] == value, key
        for key, value in a["measures"].items():
            if isinstance(value, float) and math.isfinite(value):
                assert b["measures"][key] == pytest.approx(value, rel=1e-6, abs=1e-9), key
    by_id = {r["id"]: r for r in dask.rows}
    assert [r["status"] for r in dask.rows] == ["ok", "ok", "ok", "incomplete"]
    assert by_id["qp-mu0.1"]["passed"] and by_id["qp-mu0.4"]["passed"]
    assert by_id["qp-cut-short"]["missed"][-1] == "completed"  # stopped at 2.5 s, probing
    assert "PROBE" in by_id["qp-cut-short"]["metrics"]["phases"]
    assert "WIPE" not in by_id["qp-cut-short"]["metrics"]["phases"]
    # the 20 N row is held to 2 N of force error and a 30 N approach peak
    assert by_id["qp-fast-20N"]["checks"]["force_rms_error"]["bound"] == 2.0
    assert by_id["qp-fast-20N"]["checks"]["approach_peak_force"]["bound"] == 30.0
    assert "coverage" not in by_id["qp-mu0.1"]["checks"]  # a 3 cm circle misses the ink
    out = tmp_path / "dask"
    table = json.loads((out / "table.json").read_text())
    assert table["counts"]["qp"] == {"passed": 3, "finished": 4, "total": 4}
    assert table["interrupted"] is False
    assert (out / "robustness.png").read_bytes().startswith(PNG)
    for row_id in by_id:  # the worker's files and this process's row file
        folder = out / "rows" / row_id
        assert {"row.json", "log.npz", "metrics.json", "scenario.toml"} <= {
            p.name for p in folder.iterdir()}
    md = (out / "table.md").read_text()
    assert "## qp: 3 of 4 pass" in md and "| mu0.4 | 0.4 |" in md


# The CI subset of the default grid: its hardest friction (1.0) at 10 and 20 N, 20 N at twice
# the speed, and a board 15 mm lower than told and tilted 5 deg about an in-plane axis 30 deg
# from x (neither axis of the default grid's tilt rows), on the tiny task. Rotation: Rodrigues'
# formula for 5 deg about (cos 30, sin 30, 0).
_TILT = 0.0872664626  # 5 deg [rad]
_UX, _UY = math.cos(math.pi / 6), math.sin(math.pi / 6)
_C, _S = math.cos(_TILT), math.sin(_TILT)
_TILTED = [[_C + _UX * _UX * (1 - _C), _UX * _UY * (1 - _C), _UY * _S],
           [_UX * _UY * (1 - _C), _C + _UY * _UY * (1 - _C), -_UX * _S],
           [-_UY * _S, _UX * _S, _C]]
_TILTED_SET = f"scene.board_rotation = {_TILTED}"
CI_SUBSET = TINY_BASE + f"""
[[axis]]
key = "scene.board_friction"
label = "mu"
values = [1.0]

[[axis]]
key = "task.wipe_force_n"
label = "F"
values = [10.0, 20.0]

[[row]]
name = "mu1-F20-speed2"
set = {{ scene.board_friction = 1.0, task.wipe_force_n = 20.0, speed = 2.0 }}

[[row]]
name = "mu1-board-down-15mm-tilt-5deg"
set = {{ scene.board_friction = 1.0, scene.board_center = [0.5, 0.0, 0.005], {_TILTED_SET} }}
"""


@pytest.mark.slow
def test_the_ci_subset_of_the_default_grid_meets_the_targets(tmp_path: Path) -> None:
    """Friction 1.0 at 10 and 20 N, 20 N at twice the speed, and a board lower and tilted
    from the told one, one lap of the tiny task each, in this process: every target met
    (the true force's error), the board found within 1 mm and 0.2 deg."""
    grid = parse_grid(CI_SUBSET, "ci-subset")
    rows = grid_rows(grid)
    assert {r.scenario.scene.board_friction for r in rows} == {1.0}
    tilted = rows[-1].scenario
    assert tilted.board.center == (0.5, 0.0, 0.02)  # told the nominal pose
    assert tilted.scene.board_center == (0.5, 0.0, 0.005)
    result = run_robustness(grid, tmp_path / "ci", ("qp",), in_process=True, figures=False)
    assert [r["id"] for r in result.rows] == ["qp-mu1-F10", "qp-mu1-F20", "qp-mu1-F20-speed2",
                                              "qp-mu1-board-down-15mm-tilt-5deg"]
    for row in result.rows:
        assert row["status"] == "ok", (row["id"], row["status"])
        assert row["passed"], (row["id"], {k: c for k, c in row["checks"].items()
                                            if not c["ok"]})
        assert row["force_source"] == "true"
    estimate = result.rows[-1]["metrics"]["board_estimate"]
    assert estimate["true"]["height_mm"] == pytest.approx(-15.0, abs=1e-6)
    assert estimate["true"]["tilt_deg"] == pytest.approx(5.0, abs=1e-6)
    assert abs(estimate["error"]["height_mm"]) < 1.0
    assert estimate["error"]["tilt_deg"] < 0.2
    assert result.counts["qp"] == {"passed": 4, "finished": 4, "total": 4}


@pytest.mark.slow
def test_an_existing_cluster_runs_the_rows(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    grid = parse_grid(TINY_BASE + '[[row]]\nname = "short"\nset = { run.max_duration_s = 0.3 }\n')
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  protocol="tcp", host="127.0.0.1",
                                  dashboard_address="127.0.0.1:0") as cluster:
        result = run_robustness(grid, tmp_path / "ext", ("qp",),
                                scheduler=cluster.scheduler_address, figures=False,
                                timeout_s=600.0)
    assert result.cluster.startswith(f"Dask cluster at {cluster.scheduler_address}")
    row = result.rows[0]
    assert row["status"] == "incomplete" and "completed" in row["missed"]
    assert row["metrics"]["sim_time_s"] == pytest.approx(0.3, abs=0.01)


def test_an_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(QpwipeError, match=r"cannot reach the Dask scheduler at 'tcp://127\.0\.0"
                                          r"\.1:9'"), dask_client("tcp://127.0.0.1:9",
                                                                  connect_timeout_s=0.5):
        pass
    with pytest.raises(QpwipeError, match="local cluster only"), dask_client(
            "tcp://127.0.0.1:9", workers=2):
        pass


def test_plan_rows_one_task_per_row_and_controller(tmp_path: Path) -> None:
    grid = parse_grid('[[axis]]\nkey = "scene.board_friction"\nlabel = "mu"\n'
                      'values = [0.3, 0.6]\n')
    planned = plan_rows(grid, ("qp", "impedance"), tmp_path, row_files=True)
    assert [p.row_id for p in planned] == ["qp-mu0.3", "qp-mu0.6", "impedance-mu0.3",
                                           "impedance-mu0.6"]
    assert [p.task.scenario["run"]["controller"] for p in planned] == [
        "qp", "qp", "impedance", "impedance"]
    assert planned[0].task.out_dir == str(tmp_path / "rows" / "qp-mu0.3")
    with pytest.raises(QpwipeError, match="controller must be one of"):
        plan_rows(grid, ("pid",), tmp_path)


# ------------------------------------------------------------------ the command line
def test_command_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["robustness", "--print-grid"]) == 0
    printed = capsys.readouterr().out
    assert printed == builtin_grid_text("default")
    assert len(grid_rows(parse_grid(printed), refusals=False)) == 46
    bad = tmp_path / "bad.toml"
    bad.write_text('[[axis]]\nkey = "scene.board_colour"\nvalues = [1]\n')
    assert main(["robustness", "--grid", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "scene.board_colour: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()  # nothing started
    assert main(["robustness", "--grid", "nonesuch"]) == 2
    assert "no grid file 'nonesuch'" in capsys.readouterr().err
    assert main(["robustness", "--scheduler", "tcp://127.0.0.1:9", "--workers", "2"]) == 2
    assert "neither --workers nor --in-process" in capsys.readouterr().err
    assert main(["sweep", "--what", "all"]) == 2
    assert "qpwipe study robustness --grid sweep" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["robustness", "--controller", "pid"])
