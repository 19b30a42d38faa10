"""The scenario's checks at load, before anything moves: exact TOML types, the rules across
keys, the planned motions against the robot's limits, all problems of a file at once. Rows of
issue 17's table, each named; the planned-motion check is held to a simulated run."""

from __future__ import annotations

import math
import tomllib

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.apps.feasibility import (
    POSITION_MARGIN_RAD,
    VELOCITY_SHARE,
    joint_profile,
    plan_motions,
)
from qpwipe.apps.scenario import Scenario, load_scenario, robot_for, scenario_from_dict
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.behaviours.wiping import Phase, WipingConfig
from qpwipe.cli import main as cli_main
from qpwipe.errors import ConfigError


def _problems(data: dict) -> tuple[str, ...]:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(data)
    return info.value.problems


def test_contact_threshold_ten_times_the_wipe_force_is_refused() -> None:
    """Row "[task] contact_threshold_n = 100.0 (meant 10): accepted; the descent pressed to
    99.9 N": refused, naming both keys, the max force and the rule."""
    (line,) = _problems({"task": {"contact_threshold_n": 100.0}})
    assert line.startswith("task.contact_threshold_n: 100.0 N is above task.wipe_force_n = "
                           "10.0 N and above controller.max_force_n = 60.0 N")
    assert "contact_threshold_n <= wipe_force_n <= controller.max_force_n" in line


@pytest.mark.slow
def test_contact_threshold_above_the_wipe_force_is_refused() -> None:
    """Row "contact_threshold_n = 50: accepted; pressed 56 N during the approach; exit 0"."""
    (line,) = _problems({"task": {"contact_threshold_n": 50}})
    assert line.startswith("task.contact_threshold_n: 50.0 N is above task.wipe_force_n")
    assert scenario_from_dict({"task": {"contact_threshold_n": 10}}).task.wipe_force_n == 10.0


@pytest.mark.parametrize("key", ["release_threshold_n", "contact_lost_threshold_n"])
def test_release_and_contact_lost_thresholds_stay_below_the_wipe_force(key: str) -> None:
    (line,) = _problems({"task": {key: 12.0}})
    assert line.startswith(f"task.{key}: ")
    assert "wipe_force_n" in line


def test_a_lap_too_fast_for_the_joints_is_refused_naming_the_key_and_the_joint() -> None:
    """Row "lap_duration_s = 0.05: accepted; solver-failure fault with 26 velocity-limit
    violations": the planned circle needs joint 4 far beyond its velocity limit, and a torque
    beyond joint 1's."""
    (line,) = _problems({"task": {"lap_duration_s": 0.05}})
    assert line.startswith("task.lap_duration_s: 0.05 is too short: the planned circle needs "
                           "joint 4 at ")
    limit = robot_for(Scenario()).limits.dq_max[3]  # the chosen robot's (the FR3 by default)
    assert f"limit {limit} rad/s, 90% of it allowed" in line
    assert "a lap of at least" in line and "N m at joint 1" in line


@pytest.mark.parametrize(
    ("section", "key", "value", "expected"),
    [
        ("task", "radius_m", "0.1", 'expected a number, got a string ("0.1")'),
        ("task", "descend_speed_m_s", "0.01", 'expected a number, got a string ("0.01")'),
        ("task", "lap_duration_s", "5.0", 'expected a number, got a string ("5.0")'),
        ("controller", "kp_pos", "900", 'expected a number, got a string ("900")'),
        ("task", "wipe_force_n", True, "expected a number, got a boolean (true)"),
        ("task", "laps", 2.0, "expected an integer, got a float (2.0)"),
        ("solver", "warm_start", 1, "expected a boolean (true or false), got an integer (1)"),
        ("scene", "board_center", [0.5, 0.0], "expected an array of 3 numbers, got an array"),
        ("scene", "board_collision", "mesh", "expected one of 'plane', 'box'"),
        ("realtime", "cpus", ["1"], "expected an array of integers, got an array"),
    ],
)
def test_toml_types_are_exact(section: str, key: str, value: object, expected: str) -> None:
    """Rows "radius_m = "0.1", descend_speed_m_s = "0.01" (numbers as strings): raw Python
    traceback; lap_duration_s = "5.0" gave t_f must be a real number, got '5.05.0'; kp_pos =
    "900" was silently accepted" and "wipe_force_n = true: accepted; wiped at 1 N": each is an
    error naming the key and the type."""
    (line,) = _problems({section: {key: value}})
    assert line.startswith(f"{section}.{key}: {expected}")


def test_integers_are_numbers_and_become_floats() -> None:
    scenario = scenario_from_dict({"task": {"lap_duration_s": 5}})
    assert scenario.task.lap_duration_s == 5.0 and isinstance(scenario.task.lap_duration_s, float)


def test_every_problem_of_a_file_is_reported_at_once(tmp_path, capsys) -> None:
    """All errors of a file together, one line per key, and exit status 2 before anything
    moves."""
    path = tmp_path / "careless.toml"
    path.write_text(
        '[task]\nradius_m = "0.1"\nwipe_force_n = true\ncontact_threshold_n = 100.0\n'
        'lap_duration_s = 0.05\ncolour = "red"\n[controller]\nkp_pos = "900"\n'
        '[run]\nconnect_timeout_s = -1.0\n[tasks]\n'
    )
    with pytest.raises(ConfigError) as info:
        load_scenario(path)
    problems = info.value.problems
    keys = [line.split(": ", 1)[0] for line in problems]
    assert sorted(keys) == sorted(["[tasks]", "task.colour", "task.radius_m",
                                   "task.wipe_force_n", "controller.kp_pos",
                                   "run.connect_timeout_s", "task.contact_threshold_n",
                                   "task.lap_duration_s"])
    message = str(info.value)
    assert message.startswith(f"{path}: 8 problems:\n")
    assert all(f"\n  {line}" in message for line in problems)
    out = tmp_path / "o"
    assert cli_main(["wipe", "--config", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n  ") == 8 and not out.exists()


def test_the_defaults_and_their_toml_pass_every_check() -> None:
    from qpwipe.apps.scenario import scenario_to_toml

    assert scenario_from_dict(tomllib.loads(scenario_to_toml())) == Scenario()


# ------------------------------------------------------------ the planned motions, checked


def test_the_joint_profile_follows_the_planned_tool_motion() -> None:
    """The planned circle mapped to joint space: forward kinematics of q gives the planned
    tool positions, finite differences of q give dq, and at the circle's start (at rest)
    the torque is gravity plus the pressing force through J^T (an independent Pinocchio
    computation)."""
    scenario = Scenario()
    robot = robot_for(scenario)
    motions = plan_motions(scenario, robot)
    probes = [f"probe {i} {what}" for i in (1, 2, 3) for what in ("move", "descent", "lift")]
    assert [m.name for m in motions] == ["approach", *probes[1:], "descent", "circle",
                                         "lift-off", "return"]
    unprobed = plan_motions(Scenario(task=WipingConfig(probe_points=0)), robot)
    assert [m.name for m in unprobed] == ["approach", "descent", "circle", "lift-off", "return"]
    q = robot.q_home.copy()
    circle = motions[-3]
    for motion in motions[:-3]:
        q = joint_profile(motion, robot, q).q[-1]
    joints = joint_profile(circle, robot, q)
    for k in range(0, len(circle.t), 10):
        np.testing.assert_allclose(robot.tool_pose(joints.q[k]).translation, circle.p[k],
                                   atol=1e-7)
    dt = np.diff(circle.t)
    finite = np.diff(joints.q, axis=0) / dt[:, None]
    middle = 0.5 * (joints.dq[1:] + joints.dq[:-1])
    assert np.abs(finite - middle).max() < 0.02 * np.abs(joints.dq).max()
    J = pin.computeFrameJacobian(robot.model, robot.data, joints.q[0], robot.tool_frame_id,
                                 pin.LOCAL_WORLD_ALIGNED)
    n = np.array(scenario.scene.board_rotation)[:, 2]
    static = robot.gravity(joints.q[0]) - J[:3].T @ (scenario.task.wipe_force_n * n)
    np.testing.assert_allclose(joints.tau_static[0], static, atol=1e-9)
    # the torque against Pinocchio's RNEA on finite differences of q (second order; worst at
    # the time law's switches between acceleration and cruise)
    h = circle.t[1] - circle.t[0]
    errors = []
    for k in range(1, len(circle.t) - 1):
        dq = (joints.q[k + 1] - joints.q[k - 1]) / (2 * h)
        ddq = (joints.q[k + 1] - 2 * joints.q[k] + joints.q[k - 1]) / h**2
        Jk = pin.computeFrameJacobian(robot.model, robot.data, joints.q[k], robot.tool_frame_id,
                                      pin.LOCAL_WORLD_ALIGNED)
        tau = pin.rnea(robot.model, robot.data, joints.q[k], dq, ddq) - Jk[:3].T @ circle.force[k]
        errors.append(np.abs(tau - joints.tau[k]).max())
    dynamic = np.abs(joints.tau - joints.tau_static).max()
    assert dynamic > 0.5  # the check sees the motion's own torque
    assert max(errors) < 0.1 * dynamic and float(np.median(errors)) < 0.01 * dynamic


def _short(lap_s: float) -> WipingConfig:
    return WipingConfig(laps=1, lap_duration_s=lap_s, force_ramp_s=0.3, done_hold_s=0.2,
                        descend_speed_m_s=0.02, hover_height_m=0.02)


@pytest.mark.slow
def test_the_planned_joint_speeds_are_the_simulated_runs() -> None:
    """The check is the plan, not a guess: on a lap it accepts (1.8 s), the joints' peak speeds
    during the circle in MuJoCo, under the QP controller, are the planned ones (within 10 % of
    the limit for each joint that moves)."""
    scenario = Scenario(task=_short(1.8))
    robot = robot_for(scenario)
    motions = plan_motions(scenario, robot)
    q = robot.q_home.copy()
    for motion in motions[:-3]:  # up to the circle, the probes included
        q = joint_profile(motion, robot, q).q[-1]
    assert motions[-3].name == "circle"
    planned = np.abs(joint_profile(motions[-3], robot, q).dq).max(axis=0)
    result = run_wipe(scenario, figures=False)
    assert result.metrics["completed"], result.metrics["fault_reason"]
    log = result.log
    wipe = log.phase[:log.n] == int(Phase.WIPE)
    measured = np.abs(log.dq[:log.n][wipe]).max(axis=0)
    limit = robot.limits.dq_max
    moving = planned > 0.2 * limit
    assert moving.sum() >= 3
    np.testing.assert_allclose(measured[moving] / limit[moving], planned[moving] / limit[moving],
                               atol=0.1)
    assert planned.max() / limit[np.argmax(planned)] < VELOCITY_SHARE  # why it was accepted


@pytest.mark.slow
def test_a_lap_the_check_refuses_fails_in_simulation() -> None:
    """And on a lap it refuses (1.0 s: joint 4 would need 1.5 times its limit), the same run,
    let through by building the scenario without the check, holds joint 4 at the controller's
    velocity bound and still fails: a fault, or the tracking target missed."""
    with pytest.raises(ConfigError, match=r"task\.lap_duration_s: 1\.0 is too short"):
        scenario_from_dict({"task": {"laps": 1, "lap_duration_s": 1.0, "force_ramp_s": 0.3,
                                     "done_hold_s": 0.2, "descend_speed_m_s": 0.02,
                                     "hover_height_m": 0.02}})
    scenario = Scenario(task=_short(1.0))
    result = run_wipe(scenario, figures=False)
    m = result.metrics
    assert not m["completed"] or m["tracking_max_mm"] > 3.0, m
    log = result.log
    wipe = log.phase[:log.n] == int(Phase.WIPE)
    limit = robot_for(scenario).limits.dq_max[3]
    assert np.abs(log.dq[:log.n][wipe, 3]).max() > 0.9 * limit


@pytest.mark.slow
def test_the_check_holds_the_plan_to_the_chosen_robots_limits() -> None:
    """The same 1.5 s lap: the Panda's joint 4 (2.175 rad/s) cannot follow it, the FR3's
    (2.62 rad/s) can."""
    (line,) = _problems({"robot": {"model": "panda"}, "task": {"lap_duration_s": 1.5}})
    assert line.startswith("task.lap_duration_s: 1.5 is too short: the planned circle needs "
                           "joint 4")
    assert "limit 2.175 rad/s" in line
    fr3 = scenario_from_dict({"robot": {"model": "fr3"}, "task": {"lap_duration_s": 1.5}})
    assert fr3.task.lap_duration_s == 1.5


def test_a_task_that_would_cross_the_fr3s_joint_6_limit_is_refused() -> None:
    """Issue 16: the whole planned task is checked against the chosen robot's position limits
    before anything moves. A board tilted 1.35 rad about y puts the pad where the FR3's wrist
    (joint 6, [0.5445, 4.5169] rad) would have to bend past its lower limit: refused, naming
    the joint, where it would be and the FR3's limits."""
    tilt = np.array([[math.cos(1.35), 0.0, math.sin(1.35)], [0.0, 1.0, 0.0],
                     [-math.sin(1.35), 0.0, math.cos(1.35)]])
    problems = _problems({"robot": {"model": "fr3"},
                          "board": {"rotation": tilt.tolist(), "center": [0.5, 0.0, 0.25]},
                          "task": {"circle_center": [0.5, 0.0, 0.25], "radius_m": 0.05}})
    text = " ".join(problems)
    assert "joint 6 would be at 0.5" in text
    assert "outside the fr3's limits [0.5445, 4.5169] rad" in text


@pytest.mark.slow
def test_a_task_that_comes_too_near_a_joint_limit_is_refused() -> None:
    """A circle pulled toward the base takes the FR3's elbow (joint 4) within the check's
    margin of its limit -3.0421 rad: refused with the joint, its planned position, the motion
    and the margin; 2 cm further out it is accepted."""
    problems = _problems({"task": {"circle_center": [0.40, 0.0, 0.02]}})
    text = " ".join(problems)
    assert problems[0].startswith("task.circle_center: ")
    assert "takes joint 4 to -3.0" in text
    assert f"within {POSITION_MARGIN_RAD} rad of the fr3's limits [-3.0421, -0.1518] rad" in text
    scenario_from_dict({"task": {"circle_center": [0.42, 0.0, 0.02]}})
