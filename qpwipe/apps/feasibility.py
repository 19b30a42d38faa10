"""Can the chosen robot follow the planned task? A check on the planned trajectory, at load.

The wiping task's motions are known before anything moves: the approach from home to the
hover point, the probes' descents, lifts and moves between them on the told board (with
``probe_points``: what the touches will find is not known, and moves by millimetres), the
descent to the board, the circle (its laps under one trapezoidal time law), the lift-off and
the return home, each a path under a time law (the plan of
:class:`qpwipe.behaviours.wiping.WipingBehaviour` with its default circle, rebuilt here from
the same settings with :mod:`qpwipe.motion` and the behaviour's own rules).
:func:`check_planned_motion` samples each motion in time, maps every sample to joint space
and asks what the arm would need there:

* ``q`` by inverse kinematics (:meth:`qpwipe.robot.model.RobotModel.inverse_kinematics`), each
  sample started from the one before, so the arm follows one continuous branch;
* ``dq = J^+ [v; w]`` and ``ddq = J^+ ([a; dw] - dJ dq)`` with the tool Jacobian ``J`` (base
  frame axes, damped pseudo-inverse: the smallest joint motion that gives the tool's);
* the torque ``tau = M ddq + h - J^T f`` (Pinocchio's RNEA), with ``f`` the board's reaction
  on the pad while wiping: ``wipe_force_n`` along the board normal and the sliding friction
  ``board_friction * wipe_force_n`` against the pad's velocity.

Each joint must stay :data:`POSITION_MARGIN_RAD` inside its position limits (a pose the arm
can only reach past a limit is reported with the joint that would cross it, found by the
same inverse kinematics without the limits), each joint's speed within :data:`VELOCITY_SHARE`
of its limit and each torque,
with and without gravity (the motors bound the first, Franka's command check the second),
within :data:`TORQUE_SHARE`: the rest is the controller's, for its feedback. A motion that
needs more is reported with the key that sets it, the joint, the figure and the limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from qpwipe.errors import QpwipeValueError
from qpwipe.motion.paths import CircularPath, RectilinearPath
from qpwipe.motion.profiles import TrapezoidalProfile
from qpwipe.motion.trajectory import PathTrajectory
from qpwipe.robot.model import RobotModel

if TYPE_CHECKING:
    from qpwipe.apps.scenario_sections import BoardConfig
    from qpwipe.backends.mujoco.config import SceneConfig
    from qpwipe.behaviours.config import WipingConfig


class Scenario(Protocol):
    """What the check reads of a scenario (a :class:`qpwipe.apps.scenario.Scenario`; a
    protocol, so this module does not import the module that imports it)."""

    @property
    def task(self) -> WipingConfig: ...
    @property
    def scene(self) -> SceneConfig: ...
    @property
    def board(self) -> BoardConfig: ...

POSITION_MARGIN_RAD = 0.05
"""How far [rad] inside its position limits every joint must stay along the planned motion: the
controller keeps 0.02 rad of margin and brakes toward it, and the rest is room for its
feedback."""
VELOCITY_SHARE = 0.9
"""Share of each joint's velocity limit the planned motion may use."""
TORQUE_SHARE = 0.9
"""Share of each joint's torque limit the planned motion may use."""
SAMPLE_PERIOD_S = 2e-3
"""Time between samples [s] of a short motion."""
MAX_SAMPLES = 150
"""Samples of one motion at most (a long, slow motion is sampled more sparsely)."""
MIN_SAMPLES = 40
"""Samples of one motion at least."""
_PSEUDO_INVERSE_DAMPING = 1e-8


@dataclass
class PlannedMotion:
    """One motion of the plan, sampled: times [s] from its start, tool position, velocity and
    acceleration [m, m/s, m/s^2], rotation, angular velocity and acceleration [rad/s, rad/s^2],
    all in the base frame, and the board's reaction force on the pad [N] (base frame)."""

    name: str
    speed_key: str
    """The key that sets the motion's speed (named when a joint would be too fast)."""
    effort_key: str
    """The key named when the torque is too high while the tool moves."""
    t: NDArray[np.float64]
    p: NDArray[np.float64]
    v: NDArray[np.float64]
    a: NDArray[np.float64]
    R: NDArray[np.float64]
    w: NDArray[np.float64]
    dw: NDArray[np.float64]
    force: NDArray[np.float64]


def _sample_times(duration_s: float) -> NDArray[np.float64]:
    count = min(MAX_SAMPLES, max(MIN_SAMPLES, math.ceil(duration_s / SAMPLE_PERIOD_S) + 1))
    return np.linspace(0.0, duration_s, count)


def _pose_motion(name: str, speed_key: str, effort_key: str, start: NDArray[np.float64],
                 end: NDArray[np.float64], R_start: NDArray[np.float64],
                 R_end: NDArray[np.float64], v_max: float, a_max: float) -> PlannedMotion:
    """A straight move with the orientation slerped under the same trapezoid, as the
    behaviour plans its approach, descent, lift-off and return."""
    length = float(np.linalg.norm(end - start))
    rotvec = np.asarray(pin.log3(R_start.T @ R_end), dtype=float)
    axis_base = R_start @ rotvec
    if length < 1e-9:
        profile = TrapezoidalProfile.from_limits(0.0, 1.0, 1.0, 1.0)
        total = 1.0
    else:
        profile = TrapezoidalProfile.from_limits(0.0, length, v_max, a_max)
        total = length
    t = _sample_times(profile.t_f)
    s, ds, dds = profile.sample(t)
    if length < 1e-9:
        n = len(t)
        p, v, a = np.tile(end, (n, 1)), np.zeros((n, 3)), np.zeros((n, 3))
    else:
        p, v, a = PathTrajectory(RectilinearPath(start, end), profile).sample(t)
    frac, dfrac, ddfrac = s / total, ds / total, dds / total
    R = np.array([R_start @ pin.exp3(f * rotvec) for f in frac])
    return PlannedMotion(name, speed_key, effort_key, t, p, v, a, R,
                         np.outer(dfrac, axis_base), np.outer(ddfrac, axis_base),
                         np.zeros((len(t), 3)))


def plan_motions(scenario: Scenario, robot: RobotModel) -> list[PlannedMotion]:
    """The task's motions as the behaviour plans them from the scenario (from home)."""
    # the behaviour's own orientation rule, time law and normal acceleration, so that this
    # plan and the behaviour's cannot differ
    from qpwipe.behaviours.phases import (
        NORMAL_ACCELERATION_M_S2,
        lap_time_law,
        wipe_orientation,
    )
    from qpwipe.behaviours.probing import choose_probe_points, probe_descents

    task, scene, told = scenario.task, scenario.scene, scenario.board.board()
    n = told.normal
    board_point = told.point
    home = robot.tool_pose(robot.q_home)
    R_home, p_home = home.rotation.copy(), home.translation.copy()
    R_wipe = wipe_orientation(R_home, n)
    centre = np.array(task.circle_center, dtype=float)
    centre = centre - float(n @ (centre - board_point)) * n
    circle = CircularPath(centre, task.radius_m, normal=n)
    profile = lap_time_law(circle, task.laps, task.lap_duration_s)
    touch = circle.position(0.0)
    approach = ("approach", "task.approach_velocity_m_s", "task.approach_acceleration_m_s2")
    motions: list[PlannedMotion] = []
    if task.probe_points:
        points = choose_probe_points(circle, profile, task.probe_points)  # the start last
        hovers, _ = probe_descents(told, points, task)
        start, R_start = p_home, R_home
        for i, (point, probe_hover) in enumerate(zip(points, hovers, strict=True)):
            name = approach if i == 0 else (f"probe {i + 1} move", *approach[1:])
            motions.append(_pose_motion(*name, start, probe_hover, R_start, R_wipe,
                                        task.approach_velocity_m_s,
                                        task.approach_acceleration_m_s2))
            probe_keys = ("task.probe_speed_m_s",) * 2
            motions.append(_pose_motion(f"probe {i + 1} descent", *probe_keys, probe_hover, point,
                                        R_wipe, R_wipe, task.probe_speed_m_s,
                                        NORMAL_ACCELERATION_M_S2))
            start, R_start = point + task.probe_clearance_m * n, R_wipe
            motions.append(_pose_motion(f"probe {i + 1} lift", "task.retract_speed_m_s",
                                        "task.retract_speed_m_s", point, start, R_wipe, R_wipe,
                                        task.retract_speed_m_s, NORMAL_ACCELERATION_M_S2))
        hover = start  # the last probe touched the path's start
    else:
        hover = touch + task.hover_height_m * n
        motions.append(_pose_motion(*approach, p_home, hover, R_home, R_wipe,
                                    task.approach_velocity_m_s, task.approach_acceleration_m_s2))
    # to the board only: the planned descent goes descend_depth_m further, into the board,
    # where it ends in FAULT
    motions.append(_pose_motion("descent", "task.descend_speed_m_s", "task.descend_speed_m_s",
                                hover, touch, R_wipe, R_wipe, task.descend_speed_m_s,
                                NORMAL_ACCELERATION_M_S2))
    t = _sample_times(profile.t_f)
    p, v, a = PathTrajectory(circle, profile).sample(t)
    count = len(t)
    speed = np.linalg.norm(v, axis=1)
    sliding = np.divide(v, speed[:, None], out=np.zeros_like(v), where=speed[:, None] > 1e-9)
    # the board pushes the pad back along n and drags it against its velocity
    force = task.wipe_force_n * (n[None, :] - scene.board_friction * sliding)
    motions.append(PlannedMotion("circle", "task.lap_duration_s", "task.lap_duration_s", t, p,
                                 v, a, np.tile(R_wipe, (count, 1, 1)), np.zeros((count, 3)),
                                 np.zeros((count, 3)), force))
    end = p[-1]
    lifted = end + task.retract_distance_m * n
    motions.append(_pose_motion("lift-off", "task.retract_speed_m_s", "task.retract_speed_m_s",
                                end, lifted, R_wipe, R_wipe, task.retract_speed_m_s,
                                NORMAL_ACCELERATION_M_S2))
    motions.append(_pose_motion("return", "task.approach_velocity_m_s",
                                "task.approach_acceleration_m_s2", lifted, p_home, R_wipe, R_home,
                                task.approach_velocity_m_s, task.approach_acceleration_m_s2))
    return motions


@dataclass
class JointProfile:
    """A motion in joint space: ``q`` [rad], ``dq`` [rad/s], ``tau`` total torque [N m],
    ``tau_static`` the torque at rest with the same force [N m], ``gravity`` [N m]; rows are
    the motion's samples."""

    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    tau: NDArray[np.float64]
    tau_static: NDArray[np.float64]
    gravity: NDArray[np.float64]


def joint_profile(motion: PlannedMotion, robot: RobotModel, q_start: NDArray[np.float64]
                  ) -> JointProfile:
    """Map ``motion`` to joint space from ``q_start`` [rad] (see the module docstring).

    Raises:
        QpwipeValueError: a sample's pose is out of the arm's reach (inverse kinematics fails);
            the message names the motion and the time.
    """
    model, data, frame = robot.model, robot.data, robot.tool_frame_id
    count = len(motion.t)
    nv = robot.nv
    q_all, dq_all = np.zeros((count, nv)), np.zeros((count, nv))
    tau_all, static_all, g_all = (np.zeros((count, nv)) for _ in range(3))
    q = np.array(q_start, dtype=float)
    zero = np.zeros(nv)
    twist, accel = np.zeros(6), np.zeros(6)
    wrench = np.zeros(6)
    damping = _PSEUDO_INVERSE_DAMPING * np.eye(6)
    for k in range(count):
        try:
            q = robot.inverse_kinematics(motion.p[k], motion.R[k], q_start=q, tolerance=1e-9,
                                         max_iterations=100)
        except QpwipeValueError as exc:
            raise QpwipeValueError(
                f"the {motion.name} leaves the arm's reach {motion.t[k]:.3f} s into it "
                f"(tool at {np.round(motion.p[k], 4).tolist()} m): "
                f"{_beyond_limits(robot, motion.p[k], motion.R[k], q) or exc}"
            ) from exc
        J = pin.computeFrameJacobian(model, data, q, frame, pin.LOCAL_WORLD_ALIGNED)
        pinv = J.T @ np.linalg.inv(J @ J.T + damping)
        twist[:3], twist[3:] = motion.v[k], motion.w[k]
        dq = pinv @ twist
        pin.forwardKinematics(model, data, q, dq, zero)
        drift = pin.getFrameClassicalAcceleration(model, data, frame, pin.LOCAL_WORLD_ALIGNED)
        accel[:3] = motion.a[k] - drift.linear
        accel[3:] = motion.dw[k] - drift.angular
        ddq = pinv @ accel
        wrench[:3] = motion.force[k]
        reaction = J.T @ wrench
        g = pin.computeGeneralizedGravity(model, data, q)
        q_all[k], dq_all[k], g_all[k] = q, dq, g
        tau_all[k] = pin.rnea(model, data, q, dq, ddq) - reaction
        static_all[k] = g - reaction
    return JointProfile(q_all, dq_all, tau_all, static_all, g_all)


def _beyond_limits(robot: RobotModel, position: NDArray[np.float64],
                   rotation: NDArray[np.float64], q_start: NDArray[np.float64]) -> str | None:
    """Which joint the pose takes past its limit, when the inverse kinematics reaches it only
    without the limits (None when it does not reach it either way)."""
    try:
        q = robot.inverse_kinematics(position, rotation, q_start=q_start, tolerance=1e-9,
                                     max_iterations=500, within_limits=False)
    except QpwipeValueError:
        return None
    lim = robot.limits
    beyond = np.maximum(lim.q_min - q, q - lim.q_max)
    j = int(np.argmax(beyond))
    if beyond[j] <= 0.0:
        return None
    return (f"joint {j + 1} would be at {q[j]:.4f} rad, outside the {robot.name}'s limits "
            f"[{lim.q_min[j]:.4f}, {lim.q_max[j]:.4f}] rad")


def _worst(values: NDArray[np.float64], limits: NDArray[np.float64]) -> tuple[int, int, float]:
    """``(sample, joint, ratio)`` of the largest ``|value| / limit``."""
    ratio = np.abs(values) / limits[None, :]
    k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    return int(k), int(j), float(ratio[k, j])


_TOO = {"task.lap_duration_s": "short", "task.wipe_force_n": "high",
        "task.approach_acceleration_m_s2": "high"}


def _value_of(scenario: Scenario, key: str) -> object:
    section, name = key.split(".")
    return getattr(getattr(scenario, section), name)


def check_planned_motion(scenario: Scenario, robot: RobotModel) -> list[tuple[str, str]]:
    """Problems of the planned motions on ``robot`` (empty when all fit), each as ``(key,
    message)`` with the key that sets the motion (see the module docstring)."""
    limits = robot.limits
    dq_limit = VELOCITY_SHARE * np.asarray(limits.dq_max, dtype=float)
    tau_limit = TORQUE_SHARE * np.asarray(limits.tau_max, dtype=float)
    problems: list[tuple[str, str]] = []

    def add(key: str, text: str) -> None:
        if any(known == key for known, _ in problems):
            problems.append((key, text))
            return
        too = _TOO.get(key, "fast")
        problems.append((key, f"{_value_of(scenario, key)} is too {too}: {text}"))

    q = robot.q_home.copy()
    for motion in plan_motions(scenario, robot):
        try:
            joints = joint_profile(motion, robot, q)
        except QpwipeValueError as exc:
            key = "task.radius_m" if motion.name == "circle" else "task.circle_center"
            problems.append((key, f"{_value_of(scenario, key)}: {exc}"))
            return problems  # the motions after it start where it could not go
        q = joints.q[-1]
        margin = np.minimum(joints.q - limits.q_min, limits.q_max - joints.q)
        k_q, j_q = (int(i) for i in np.unravel_index(int(np.argmin(margin)), margin.shape))
        if margin[k_q, j_q] < POSITION_MARGIN_RAD:
            k, j = k_q, j_q
            key = "task.radius_m" if motion.name == "circle" else "task.circle_center"
            problems.append((key, (
                f"{_value_of(scenario, key)}: the planned {motion.name} takes joint {j + 1} to "
                f"{joints.q[k, j]:.4f} rad {motion.t[k]:.3f} s into it (tool at "
                f"{np.round(motion.p[k], 4).tolist()} m), within {POSITION_MARGIN_RAD} rad of "
                f"the {robot.name}'s limits [{limits.q_min[j]:.4f}, {limits.q_max[j]:.4f}] rad")))
        k, j, ratio = _worst(joints.dq, dq_limit)
        if ratio > 1.0:
            hint = ""
            if motion.speed_key == "task.lap_duration_s":
                hint = (f"; a lap of at least {scenario.task.lap_duration_s * ratio:.2f} s "
                        "keeps every joint within it")
            add(motion.speed_key,
                f"the planned {motion.name} needs joint {j + 1} at {abs(joints.dq[k, j]):.2f} "
                f"rad/s {motion.t[k]:.3f} s into it (limit {limits.dq_max[j]} rad/s, "
                f"{VELOCITY_SHARE:.0%} of it allowed){hint}")
        without_gravity = joints.tau - joints.gravity
        k1, j1, ratio1 = _worst(joints.tau, tau_limit)
        k2, j2, ratio2 = _worst(without_gravity, tau_limit)
        if max(ratio1, ratio2) > 1.0:
            total = ratio1 >= ratio2
            k, j = (k1, j1) if total else (k2, j2)
            values = joints.tau if total else without_gravity
            static = joints.tau_static if total else joints.tau_static - joints.gravity
            at_rest = abs(static[k, j]) > tau_limit[j]
            key = "task.wipe_force_n" if (at_rest and motion.name == "circle") else (
                motion.effort_key)
            what = "torque" if total else "torque above gravity"
            add(key,
                f"the planned {motion.name} needs a {what} of {values[k, j]:.1f} N m at joint "
                f"{j + 1} {motion.t[k]:.3f} s into it (limit {limits.tau_max[j]} N m, "
                f"{TORQUE_SHARE:.0%} of it allowed)")
    return problems


__all__ = [
    "MAX_SAMPLES",
    "POSITION_MARGIN_RAD",
    "TORQUE_SHARE",
    "VELOCITY_SHARE",
    "JointProfile",
    "PlannedMotion",
    "check_planned_motion",
    "joint_profile",
    "plan_motions",
]
