"""The main job end to end in MuJoCo: targets, phase order, limits on every logged cycle,
bad configuration, interrupted runs."""

from __future__ import annotations

import json

import mujoco
import numpy as np
import pytest

from qpwipe.apps.scenario import load_scenario, scenario_from_dict, scenario_to_toml
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.apps.wipe.metrics import TARGETS, check_targets, format_summary, targets_for
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours.wiping import Phase
from qpwipe.cli import main as cli_main
from qpwipe.errors import ConfigError
from qpwipe.robot.limits import PANDA_LIMITS
from qpwipe.robot.model import RobotModel

SHORT = {"task": {"laps": 1, "lap_duration_s": 4.0, "force_ramp_s": 0.3, "done_hold_s": 0.2,
                  "descend_speed_m_s": 0.02, "hover_height_m": 0.02}}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("wipe")
    result = run_wipe(scenario_from_dict(SHORT), out_dir=out)
    return result, out


@pytest.mark.slow
def test_shortened_scenario_meets_the_targets(short_run) -> None:
    result, _ = short_run
    m = result.metrics
    assert m["completed"], m["fault_reason"]
    failed = {k: m[k] for k, ok in check_targets(m).items() if not ok}
    assert not failed, f"targets missed: {failed} (targets {TARGETS})"


@pytest.mark.slow
def test_phases_in_order_and_limits_on_every_logged_cycle(short_run) -> None:
    result, out = short_run
    log = np.load(out / "log.npz")
    phase = log["phase"]
    changes = [int(p) for i, p in enumerate(phase) if i == 0 or p != phase[i - 1]]
    assert changes == [Phase.APPROACH, Phase.PROBE, Phase.DESCEND, Phase.WIPE, Phase.RETRACT,
                       Phase.RETURN, Phase.DONE]
    # independent re-check of every hard limit from the saved log
    L = PANDA_LIMITS
    assert np.all(log["q"] <= L.q_max) and np.all(log["q"] >= L.q_min)
    assert np.all(np.abs(log["dq"]) <= L.dq_max)
    assert np.all(np.abs(log["tau"]) <= L.tau_max + 1e-9)
    assert np.all(np.abs(log["tau_cmd"]) <= L.tau_max + 1e-9)
    steps = np.diff(np.vstack([np.zeros((1, 7)), log["tau_cmd"]]), axis=0)
    assert np.all(np.abs(steps) <= L.dtau_max * 1e-3 + 1e-9)
    assert np.allclose(np.diff(log["t"]), 1e-3)
    assert log["coverage"][-1] == pytest.approx(result.metrics["coverage"])


@pytest.mark.slow
def test_each_log_row_holds_the_state_its_command_answers(short_run) -> None:
    """The loop logs before the simulator's step: row k's time, joints and tool position are
    those the controller computed row k's torque from (the tool position re-computed here with
    Pinocchio's kinematics from the logged joints), as with a robot."""
    _, out = short_run
    log = np.load(out / "log.npz")
    np.testing.assert_allclose(log["t"], np.arange(len(log["t"])) * 1e-3, atol=1e-9)
    robot = RobotModel()
    rows = np.linspace(0, len(log["t"]) - 1, 400).astype(int)
    for k in rows:
        position = robot.tool_pose(log["q"][k]).translation
        np.testing.assert_allclose(position, log["p_act"][k], rtol=0.0, atol=1e-12)


@pytest.mark.slow
def test_outputs_are_written_and_readable(short_run) -> None:
    _, out = short_run
    metrics = json.loads((out / "metrics.json").read_text())
    for key in ("tracking_rms_mm", "tracking_max_mm", "force_rms_error_n", "force_max_n",
                "contact_lost_ms", "approach_peak_force_n", "coverage", "limit_violations",
                "solver_failures", "sim_time_s", "wall_time_s", "phases"):
        assert key in metrics
    for name in ("tool_xyz.png", "top_view.png", "force.png", "torques.png", "phases.png"):
        assert (out / name).stat().st_size > 1000
    assert load_scenario(out / "scenario.toml").task.laps == 1
    assert not list(out.glob(".*.tmp"))  # no half-written files left


@pytest.mark.slow
def test_true_force_metrics_equal_the_measured_ones_without_noise(short_run) -> None:
    """With the ideal sensor (no noise, no filter) the measured wrench along the board's
    normal is the simulator's contact force, so both sets of figures agree: to rounding but
    for the probed normal the controller measures along, 0.03 deg from the board's here (a
    share of 5e-4 of the friction's 5 N)."""
    result, out = short_run
    m = result.metrics
    log = np.load(out / "log.npz")
    assert m["true_force_known"] is True
    n = log["board_rotation"][:, 2]  # the simulator's board
    along = np.maximum(-(log["f_ext"][:, :3] @ n), 0.0)
    np.testing.assert_allclose(log["f_true"], along, rtol=0, atol=1e-9)
    assert m["board_estimate"]["error"]["tilt_deg"] < 0.1
    for name in ("force_rms_error", "force_max", "force_mean", "force_std"):
        assert m[f"{name}_n"] == pytest.approx(m[f"{name}_measured_n"], abs=5e-3), name


@pytest.mark.slow
def test_true_force_metric_differs_from_the_measured_one_under_noise(tmp_path) -> None:
    """With 1 N of gaussian noise on each force component, the measured force's error is the
    true error plus the noise: measured minus true is the noise itself (std 1 N, mean 0), and
    since this cycle's noise is independent of this cycle's true force, the mean squares add,
    ``rms_measured^2 = rms_true^2 + 1 N^2`` (within the sampling error of ~4000 cycles)."""
    scenario = scenario_from_dict({**SHORT, "sensor": {"force_noise_std_n": 1.0, "seed": 3}})
    result = run_wipe(scenario, out_dir=tmp_path, figures=False)
    m = result.metrics
    log = np.load(tmp_path / "log.npz")
    wipe = log["phase"] == int(Phase.WIPE)
    noise = (log["f_meas"] - log["f_true"])[wipe]
    assert noise.size > 3000
    assert np.std(noise) == pytest.approx(1.0, rel=0.05)
    assert abs(np.mean(noise)) < 0.1
    true_rms = float(np.sqrt(np.mean((log["f_des"] - log["f_true"])[wipe] ** 2)))
    assert m["force_rms_error_n"] == pytest.approx(true_rms, rel=1e-12)
    assert m["force_rms_error_measured_n"] ** 2 == pytest.approx(true_rms**2 + 1.0, rel=0.1)
    assert m["force_rms_error_measured_n"] > m["force_rms_error_n"] + 0.3
    assert m["force_max_measured_n"] > m["force_max_n"]
    assert m["targets_met"]["force_rms_error_n"] is True


def test_targets_follow_the_setpoint_and_an_unknown_true_force_is_not_a_miss() -> None:
    assert targets_for(10.0) == TARGETS
    assert targets_for(20.0)["force_rms_error_n"] == ("<=", 2.0)
    assert targets_for(20.0)["approach_peak_force_n"] == ("<=", 30.0)
    assert targets_for(5.0)["force_rms_error_n"] == ("<=", 1.0)
    assert targets_for(5.0)["approach_peak_force_n"] == ("<=", 7.5)
    robot = {"force_rms_error_n": None, "true_force_known": False}
    assert check_targets(robot)["force_rms_error_n"] is None
    no_wipe = {"force_rms_error_n": None, "true_force_known": True}
    assert check_targets(no_wipe)["force_rms_error_n"] is False
    assert check_targets({"force_rms_error_n": 1.5}, targets_for(20.0))["force_rms_error_n"]


@pytest.mark.slow
@pytest.mark.parametrize("friction", [0.7, 1.0])
def test_high_friction_wipe_meets_the_targets_without_chattering(friction) -> None:
    """Issue 15's regression: at board friction 0.7 the feedforward of the filtered friction
    made the normal force chatter at period 2 in bursts of +-9 N (force RMS error 1.78 N,
    contact lost; at 1.0: 3.83 N, 184 ms lost, this shortened lap at twice the speed). The
    friction scaled by the latest force holds the contact: every target of the setpoint, and
    the period-2 part of the true force, ``|f[k+1] - 2 f[k] + f[k-1]| / 4`` over 20 cycles,
    stays a small fraction of a newton."""
    task = {**SHORT["task"], "lap_duration_s": 2.5}
    scenario = scenario_from_dict({"task": task, "scene": {"board_friction": friction}})
    result = run_wipe(scenario, figures=False)
    m = result.metrics
    assert m["completed"], m["fault_reason"]
    failed = {k: m[k] for k, ok in check_targets(m, targets_for(10.0)).items() if not ok}
    assert not failed, f"targets missed: {failed}"
    log = result.log.arrays()
    wipe = log["phase"] == int(Phase.WIPE)
    second = np.abs(np.convolve(log["f_true"], [1.0, -2.0, 1.0], "same")) / 4.0
    chatter = np.convolve(second, np.ones(20) / 20.0, "same")[wipe]
    assert chatter.max() < 0.5, chatter.max()


class _FailingBackend(MujocoBackend):
    """A sim that dies after a number of cycles (a lost robot)."""

    def __init__(self, fail_after: int, exc: BaseException) -> None:
        super().__init__()
        self._fail_after = fail_after
        self._exc = exc

    def write(self, command) -> None:  # type: ignore[no-untyped-def]
        if self.cycles >= self._fail_after:
            raise self._exc
        super().write(command)


@pytest.mark.slow
@pytest.mark.parametrize("exc", [RuntimeError("link down"), KeyboardInterrupt()])
def test_interrupted_run_leaves_readable_output(tmp_path, exc) -> None:
    backend = _FailingBackend(700, exc)
    with pytest.raises(type(exc)):
        run_wipe(scenario_from_dict(SHORT), out_dir=tmp_path, backend=backend, figures=False)
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["interrupted"].startswith(type(exc).__name__)
    log = np.load(tmp_path / "log.npz")
    assert 600 <= len(log["t"]) <= 701
    assert not metrics["completed"]


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"task": {"radius_m": -0.1}}, "task.radius_m"),
        ({"task": {"wipe_force_n": 500.0}}, "task.wipe_force_n"),
        ({"task": {"colour": "red"}}, "task.colour"),
        ({"tasks": {}}, "tasks"),
        ({"scene": {"board_friction": -1.0}}, "scene.board_friction"),
        ({"run": {"controller": "pid"}}, "run.controller"),
        ({"controller": {"kp_pos": "stiff"}}, "controller.kp_pos"),
        ({"task": {"radius_m": 0.35}}, "task.radius_m"),
        ({"realtime": {"fifo_priority": 0}}, "realtime.fifo_priority"),
        ({"realtime": {"cpus": [-1]}}, "realtime.cpus"),
        ({"realtime": {"gc": False}}, "realtime.gc"),
        ({"run": {"wait": "nap"}}, "run.wait"),
        ({"robot": {"model": "fer"}}, "robot.model"),
        ({"scene": {"robot": "panda"}}, "scene.robot"),
    ],
)
def test_bad_configuration_is_rejected_with_the_key_named(data, key) -> None:
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        scenario_from_dict(data)


def test_print_config_round_trips(tmp_path, capsys) -> None:
    assert cli_main(["wipe", "--print-config"]) == 0
    text = capsys.readouterr().out
    assert text == scenario_to_toml()
    path = tmp_path / "s.toml"
    path.write_text(text)
    assert load_scenario(path) == load_scenario(None)


@pytest.mark.slow
def test_the_robot_section_round_trips_and_builds_every_part(tmp_path) -> None:
    default = load_scenario(None)
    assert default.robot.model == "fr3" and default.scene.robot == "fr3"
    assert "[robot]\nmodel = \"fr3\"" in scenario_to_toml(default)
    panda = default.replace("robot", model="panda")
    assert panda.scene.robot == "panda" and panda.robot_model().name == "panda"
    path = tmp_path / "panda.toml"
    path.write_text(scenario_to_toml(panda))
    again = load_scenario(path)
    assert again == panda and again.scene.robot == "panda"
    assert again.robot_model().limits is PANDA_LIMITS
    # the sim is built from the same section
    backend = MujocoBackend(again.scene)
    try:
        q = again.robot_model().q_home + 0.05
        backend.reset(q)
        backend.data.qvel[:] = 0.0
        mujoco.mj_forward(backend.model, backend.data)
        np.testing.assert_allclose(backend.data.qfrc_bias[:7], again.robot_model().gravity(q),
                                   atol=1e-9)
    finally:
        backend.close()


@pytest.mark.slow
@pytest.mark.parametrize("robot", ["fr3", "panda"])
def test_cli_robot_meets_every_target_of_the_default_scenario(robot, tmp_path, capsys) -> None:
    """``qpwipe wipe --robot ROBOT``: the whole default scenario in MuJoCo."""
    out = tmp_path / "out"
    rc = cli_main(["wipe", "--robot", robot, "--out", str(out), "--no-figures"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert f"robot={robot}" in text
    m = json.loads((out / "metrics.json").read_text())
    assert m["robot"] == robot and m["completed"], m
    assert all(ok for ok in m["targets_met"].values()), m["targets_met"]
    saved = load_scenario(out / "scenario.toml")
    assert saved.robot.model == robot and saved.scene.robot == robot


def test_cli_rejects_bad_config_before_anything_moves(tmp_path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[task]\nlaps = 0\n")
    assert cli_main(["wipe", "--config", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "task.laps" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_the_realtime_section_sets_the_loops_hygiene(tmp_path) -> None:
    """``[realtime]`` round-trips through TOML and is what the job's loop applies; a measure
    the process may not take (a CPU that does not exist) is reported and the run goes on."""
    import os
    import tomllib

    from qpwipe.realtime.hygiene import RealtimeConfig

    rt = scenario_from_dict({"realtime": {"cpus": [1, 0], "fifo_priority": 80,
                                          "lock_memory": True}})
    assert rt.realtime == RealtimeConfig(cpus={0, 1}, fifo_priority=80, lock_memory=True)
    assert scenario_from_dict(tomllib.loads(scenario_to_toml(rt))) == rt
    data = {"realtime": {"cpus": [4095], "disable_gc": False, "freeze_gc": False},
            "run": {"max_duration_s": 0.3}}
    scenario = scenario_from_dict(data)
    assert scenario_from_dict(tomllib.loads(scenario_to_toml(scenario))) == scenario
    affinity = os.sched_getaffinity(0)
    result = run_wipe(scenario, figures=False)
    hygiene = result.metrics["loop"]["realtime"]
    assert "cpu_affinity" in hygiene["refused"]
    assert not any(name.startswith("gc") for name in hygiene["applied"])
    assert os.sched_getaffinity(0) == affinity
    assert "real-time measures refused" in format_summary(result.metrics)
    assert result.metrics["sim_time_s"] == pytest.approx(0.3, abs=0.01)


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["spin", "one-sleep", "pieces", "adaptive"])
def test_the_wait_mode_reaches_the_loop(mode, tmp_path, monkeypatch, capsys) -> None:
    """``--wait`` (``[run] wait``) sets how the job's loop waits; the run is paced at 1 kHz."""
    import qpwipe.apps.wipe.job as wipe_module
    from qpwipe.realtime.config import LoopConfig, wait_settings
    from qpwipe.realtime.loop import ControlLoop

    configs: list[LoopConfig] = []

    class Recording(ControlLoop):
        def __init__(self, *args, **kwargs) -> None:
            super().__init__(*args, **kwargs)
            configs.append(self.config)

    monkeypatch.setattr(wipe_module, "ControlLoop", Recording)
    config = tmp_path / "short.toml"
    config.write_text("[run]\nmax_duration_s = 0.2\n")
    assert cli_main(["wipe", "--realtime", "--wait", mode, "--config", str(config),
                     "--no-figures", "--out", str(tmp_path / "o")]) in (0, 1)
    (loop_config,) = configs
    assert {name: getattr(loop_config, name) for name in wait_settings(mode)} == wait_settings(mode)
    assert loop_config.realtime
    metrics = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert metrics["wait"] == mode and metrics["realtime"] is True
    # the job's paced loop counts the sleeps that woke past their tick; only adaptive spins
    assert metrics["loop"]["late_wakes"] >= 0
    if loop_config.late_wake_spin_s is None:
        assert metrics["loop"]["spun_waits"] == 0
    if mode == "spin":  # never sleeps, so no sleep can wake late
        assert metrics["loop"]["late_wakes"] == 0
    assert metrics["loop"]["compute_us"]["p50"] > 0.0
    # MuJoCo's step is timed apart from the cycle's work
    assert metrics["loop"]["plant_timed"] is True and metrics["loop"]["plant_us"]["p50"] > 0.0
    assert metrics["loop"]["work_us"]["p50"] >= metrics["loop"]["compute_us"]["p50"]
    default = LoopConfig()
    assert wait_settings("adaptive") == {"sleep_chunk_s": default.sleep_chunk_s,
                                         "spin_margin_s": default.spin_margin_s,
                                         "late_wake_spin_s": default.late_wake_spin_s}
    assert wait_settings("pieces") == {**wait_settings("adaptive"), "late_wake_spin_s": None}
    assert wait_settings("spin")["spin_margin_s"] == 1e-3
    assert wait_settings("one-sleep")["sleep_chunk_s"] is None
