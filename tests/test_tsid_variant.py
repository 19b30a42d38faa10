"""The TSID peer of the step benchmark (``benchmarks/tsid_variant.py``) against qpwipe.

They solve comparable, not identical, problems (the module's docstring says how they differ),
so the checks are on what must agree:

* in free space, with qpwipe's tracking integral off, both formulations are the same weighted
  least squares (6D tracking, posture, joint bounds, torque window): the torques agree to
  :data:`FREE_SPACE_TORQUE_TOL_NM` and the tool accelerations to
  :data:`FREE_SPACE_ACCEL_TOL`, on every cycle where neither torque window is active;
* in contact (a circle wiped on the benchmark's board, TSID with its own torque-rate centre
  as in the benchmark), TSID's torque is finite and meets its torque window on every cycle,
  it is its solution's inverse dynamics with the measured wrench (Pinocchio's ``rnea`` plus
  ``J^T f_ext``, to :data:`DYNAMICS_TOL_NM`), and on every cycle where neither torque window
  is active the tool accelerations on all six axes (the tracked ones, and the normal, damped
  by both) are qpwipe's to :data:`CONTACT_ACCEL_TOL`; the torques differ by design (qpwipe's
  commanded force against the measured wrench);
* the benchmark's JSON carries ``tsid_ratio``.

Skipped, with the reason, where tsid is not importable (it must be built against the installed
Pinocchio: docs/benchmarks.md).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control.controller import Controller, ControllerConfig
from qpwipe.motion import CircularPath, PathTrajectory, TrapezoidalProfile
from qpwipe.robot.model import RobotModel

pytest.importorskip(
    "tsid", reason="tsid is not importable: `make tsid` builds it against the installed "
    "Pinocchio (docs/benchmarks.md, 'TSID as a peer')")

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCHMARKS))
import step_latency  # noqa: E402
from tsid_variant import TsidUnavailable, build_peer  # noqa: E402

FREE_SPACE_TORQUE_TOL_NM = 1e-3
"""Free space: |tau_tsid - tau_qpwipe| [N m]. The problems differ only in their
regularisation (qpwipe: 1e-6 ||x||^2; TSID: none besides its posture task) and in the solvers'
tolerances (proxsuite's eps_abs 1e-8 against eiquadprog's exact active set)."""
FREE_SPACE_ACCEL_TOL = 1e-3
"""Free space: |(J ddq + dJ dq)_tsid - (J ddq + dJ dq)_qpwipe| [m/s^2, rad/s^2]."""
CONTACT_ACCEL_TOL = 1e-3
"""Contact: |(J ddq + dJ dq)_tsid - (J ddq + dJ dq)_qpwipe| [m/s^2, rad/s^2], all six axes;
the force in the torque does not change the accelerations either problem asks for."""
DYNAMICS_TOL_NM = 1e-6
"""|tau_tsid - (rnea(q, dq, ddq_tsid) + J^T f_ext)| [N m]: rounding only."""
WINDOW_TOL_NM = 1e-9
"""How far eiquadprog may leave the torque window [N m] (its active set is exact to rounding)."""


def _peer(robot: RobotModel, rotation: np.ndarray, in_contact: bool, config: ControllerConfig):
    try:
        return build_peer(robot, rotation, in_contact=in_contact, config=config)
    except TsidUnavailable as exc:
        pytest.skip(str(exc))


def _tool_acceleration(robot: RobotModel, q: np.ndarray, dq: np.ndarray, ddq: np.ndarray
                       ) -> np.ndarray:
    """``J ddq + dJ dq`` at the tool, base-frame axes [m/s^2; rad/s^2] (Pinocchio)."""
    model, data = robot.model, robot.model.createData()
    pin.forwardKinematics(model, data, q, dq, ddq)
    pin.updateFramePlacements(model, data)
    acc = pin.getFrameClassicalAcceleration(model, data, robot.tool_frame_id,
                                            pin.LOCAL_WORLD_ALIGNED)
    return np.asarray(acc.vector)


def _window_active(tau: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> bool:
    return bool(np.any(tau <= lower + 1e-6) or np.any(tau >= upper - 1e-6))


def _run_side_by_side(robot: RobotModel, in_contact: bool, cycles: int,
                      share_rate_centre: bool = True):
    """qpwipe drives a Pinocchio plant through ``cycles`` cycles of a circle (on the
    benchmark's board, pressing, or 5 cm above it); TSID answers the same states with the
    same torque-rate centre. Yields per cycle: the state, both torques, TSID's window, both
    tool accelerations and whether a window was active."""
    config = ControllerConfig(ki_pos=0.0)
    rotation = robot.tool_pose(robot.q_home).rotation
    height = 0.0 if in_contact else 0.05
    centre = np.array([0.5, 0.0, step_latency.BOARD_Z + height])
    circle = CircularPath(centre, 0.1)
    touch = circle.position(0.0)
    depth = step_latency.FORCE_N / step_latency.STIFFNESS_N_M if in_contact else 0.0
    q0 = robot.inverse_kinematics(touch - np.array([0.0, 0.0, depth]), rotation)
    reference = PathTrajectory(circle, TrapezoidalProfile(0.0, circle.length, 5.0), t_start=0.2)
    ctrl = Controller(robot, config)
    ctrl.tracking.reference.rotation[:] = rotation
    if in_contact:
        ctrl.enter_contact(np.eye(3), step_latency.FORCE_N)
    peer = _peer(robot, rotation, in_contact, config)
    plant = PinocchioBackend(robot, environment=step_latency.board_wrench if in_contact
                             else None, substeps=4)
    plant.reset(q0)
    p, v, a = np.zeros(3), np.zeros(3), np.zeros(3)
    state = plant.read()
    for _ in range(cycles):
        reference.sample_into(state.t, p, v, a)
        np.copyto(ctrl.tracking.reference.position, p)
        np.copyto(ctrl.tracking.reference.velocity, v)
        np.copyto(ctrl.tracking.reference.acceleration, a)
        peer.set_reference(p, v, a)
        if share_rate_centre:  # the same rate-limit centre as qpwipe's; else TSID's own
            peer.tau_d_prev[:] = ctrl.tau_d_prev
        tau_qp = ctrl.step(state).copy()
        qp_active = _window_active(tau_qp, ctrl.torque_bounds.lower, ctrl.torque_bounds.upper)
        tau_tsid = peer.step(state).copy()
        assert peer.status == 0
        ddq_qp = ctrl.solver.result.x[:7].copy()
        yield dict(
            state=state.copy(), tau_qp=tau_qp, tau_tsid=tau_tsid,
            lower=peer.tau_lower.copy(), upper=peer.tau_upper.copy(),
            acc_qp=_tool_acceleration(robot, state.q, state.dq, ddq_qp),
            acc_tsid=_tool_acceleration(robot, state.q, state.dq, peer.accelerations()),
            ddq_tsid=peer.accelerations().copy(),
            active=qp_active or _window_active(tau_tsid, peer.tau_lower, peer.tau_upper),
        )
        plant.write(ctrl.command)
        state = plant.read()


def test_free_space_torque_and_tool_acceleration_match_qpwipe(robot: RobotModel) -> None:
    compared = 0
    worst_tau = worst_acc = 0.0
    for row in _run_side_by_side(robot, in_contact=False, cycles=400):
        assert np.all(row["tau_tsid"] >= row["lower"] - WINDOW_TOL_NM)
        assert np.all(row["tau_tsid"] <= row["upper"] + WINDOW_TOL_NM)
        if row["active"]:
            continue
        compared += 1
        worst_tau = max(worst_tau, float(np.abs(row["tau_tsid"] - row["tau_qp"]).max()))
        worst_acc = max(worst_acc, float(np.abs(row["acc_tsid"] - row["acc_qp"]).max()))
    assert compared >= 300, f"only {compared} of 400 cycles without an active torque window"
    assert worst_tau <= FREE_SPACE_TORQUE_TOL_NM, f"max |tau difference| {worst_tau:.3g} N m"
    assert worst_acc <= FREE_SPACE_ACCEL_TOL, f"max |acceleration difference| {worst_acc:.3g}"


def test_contact_torque_is_tsids_inverse_dynamics_and_accelerations_match(
        robot: RobotModel) -> None:
    model, data = robot.model, robot.model.createData()
    compared = 0
    worst_acc = worst_dynamics = 0.0
    for k, row in enumerate(_run_side_by_side(robot, in_contact=True, cycles=400,
                                              share_rate_centre=False)):
        tau = row["tau_tsid"]
        assert np.all(np.isfinite(tau)), f"cycle {k}: TSID returned {tau}"
        assert np.all(tau >= row["lower"] - WINDOW_TOL_NM)
        assert np.all(tau <= row["upper"] + WINDOW_TOL_NM)
        state = row["state"]
        J = pin.computeFrameJacobian(model, data, state.q, robot.tool_frame_id,
                                     pin.LOCAL_WORLD_ALIGNED)
        expected = pin.rnea(model, data, state.q, state.dq, row["ddq_tsid"]) + J.T @ state.f_ext
        worst_dynamics = max(worst_dynamics, float(np.abs(tau - expected).max()))
        if row["active"]:
            continue
        compared += 1
        worst_acc = max(worst_acc, float(np.abs(row["acc_tsid"] - row["acc_qp"]).max()))
    assert compared >= 300, f"only {compared} of 400 cycles without an active torque window"
    assert worst_dynamics <= DYNAMICS_TOL_NM, f"max |tau - inverse dynamics| {worst_dynamics:.3g}"
    assert worst_acc <= CONTACT_ACCEL_TOL, f"max |acceleration difference| {worst_acc:.3g}"


@pytest.mark.slow
def test_step_benchmark_json_carries_the_tsid_ratio(tmp_path: Path) -> None:
    out = tmp_path / "step.json"
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / "step_latency.py"), "--cycles", "100", "--block",
         "50", "--warmup", "10", "--warm-cycles", "50", "--json", str(out)],
        capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    results = json.loads(out.read_text())
    assert results["tsid_skipped"] is None
    assert "tsid" in results["variants"]
    assert results["tsid_ratio"] == pytest.approx(
        results["variants"][results["default"]]["p50"] / results["variants"]["tsid"]["p50"])
    assert results["tsid_ratio"] > 0.0
    assert "qpwipe / TSID p50" in done.stdout
