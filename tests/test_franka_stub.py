"""The robot stub: protocol behaviour with raw sockets, and the official client against it.

Raw-socket tests run the stub in a thread of this process (Pinocchio plant, any free port on
127.0.0.1). pylibfranka holds the GIL while it blocks, so its tests run the stub in its own
process (:class:`StubProcess`, a free 127.x.y.z address, port 1337) and read the stub's counters
over SIGUSR1. Every socket has a timeout; a watchdog ends the run if pylibfranka ever hangs.
"""

from __future__ import annotations

import errno
import faulthandler
import gc
import json
import select
import socket
import subprocess
import sys
import textwrap
import time
import xml.etree.ElementTree as ET
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import pytest

from qpwipe.apps.stub_process import StubProcess, free_loopback_host
from qpwipe.backends.franka import protocol as fp
from qpwipe.backends.franka.stub import RobotStub, StubConfig, pinocchio_plant_factory
from qpwipe.cli.stub import main
from qpwipe.errors import ConfigError
from qpwipe.robot.model import RobotModel

try:
    import pylibfranka
except ImportError:  # pragma: no cover - pylibfranka is a test dependency on x86_64 Linux
    pylibfranka = None  # type: ignore[assignment]

needs_pylibfranka = pytest.mark.skipif(pylibfranka is None, reason="pylibfranka not installed")

Q_START = (0.1, -0.7, 0.1, -2.2, -0.1, 1.7, 1.0)


def wait_for(predicate: Callable[[], bool], timeout: float = 2.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what or predicate}")
        time.sleep(0.002)


class RawClient:
    """A libfranka-like client on raw sockets (every operation bounded by ``timeout``)."""

    def __init__(self, address: tuple[str, int], timeout: float = 2.0) -> None:
        self.tcp = socket.create_connection(address, timeout=timeout)
        self.udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.udp.bind(("127.0.0.1", 0))
        self.udp.settimeout(timeout)
        self.udp_port = self.udp.getsockname()[1]
        self.server_udp: tuple[str, int] | None = None
        self._next_id = 0
        self._responses: dict[int, tuple[fp.CommandHeader, bytes]] = {}
        self._rx = bytearray(4096)

    # TCP
    def send(self, command: int, payload: bytes = b"") -> int:
        cid = self._next_id
        self._next_id += 1
        self.tcp.sendall(fp.encode_message(command, cid, payload))
        return cid

    def _recv_exact(self, n: int) -> bytes:
        data = b""
        while len(data) < n:
            chunk = self.tcp.recv(n - len(data))
            if not chunk:
                raise ConnectionError("the stub closed the connection")
            data += chunk
        return data

    def response(self, cid: int) -> tuple[fp.CommandHeader, bytes]:
        while cid not in self._responses:
            header = fp.CommandHeader.decode(self._recv_exact(12))
            self._responses[header.command_id] = (header, self._recv_exact(header.size - 12))
        return self._responses.pop(cid)

    def request(self, command: int, payload: bytes = b"") -> tuple[int, bytes]:
        header, body = self.response(self.send(command, payload))
        assert header.command == command
        return body[0], body[1:]

    def connect(self, version: int = fp.PROTOCOL_VERSION) -> tuple[int, int]:
        payload = fp.CONNECT_REQUEST.pack(version, self.udp_port)
        header, body = self.response(self.send(fp.Command.CONNECT, payload))
        assert header.size == 15
        status, server_version = fp.CONNECT_RESPONSE.unpack(body)
        return int(status), int(server_version)

    def start_motion(self) -> int:
        cid = self.send(fp.Command.MOVE, fp.MoveRequest().encode_payload())
        _, body = self.response(cid)
        assert body[0] == fp.MoveStatus.MOTION_STARTED
        return cid

    def closed_by_peer(self, timeout: float = 2.0) -> bool:
        self.tcp.settimeout(timeout)
        try:
            while True:
                if not self.tcp.recv(4096):
                    return True
        except (ConnectionResetError, BrokenPipeError):
            return True
        except TimeoutError:
            return False

    # UDP
    def state(self, newest: bool = True) -> fp.RobotStateMessage:
        size, addr = self.udp.recvfrom_into(self._rx)
        if newest:  # like libfranka: keep the newest of what is queued
            self.udp.setblocking(False)
            try:
                while True:
                    size, addr = self.udp.recvfrom_into(self._rx)
            except BlockingIOError:
                pass
            finally:
                self.udp.settimeout(2.0)
        assert size == fp.ROBOT_STATE_SIZE
        self.server_udp = addr
        return fp.RobotStateMessage.decode(bytes(self._rx[:size]))

    def flush(self) -> None:
        """Drop the queued states (the socket holds only ~90 of them: older ones stay, newer
        ones are dropped when it is full)."""
        self.udp.setblocking(False)
        try:
            while True:
                self.udp.recvfrom_into(self._rx)
        except BlockingIOError:
            pass
        finally:
            self.udp.settimeout(2.0)

    def command(self, message_id: int, tau: object = (0.0,) * 7, finished: bool = False) -> None:
        assert self.server_udp is not None
        data = fp.encode_torque_command(message_id, tau, finished)  # type: ignore[arg-type]
        self.udp.sendto(data, self.server_udp)

    def answer(self, cycles: int, tau: object = (0.0,) * 7) -> list[fp.RobotStateMessage]:
        states = []
        for _ in range(cycles):
            state = self.state()
            states.append(state)
            self.command(state.message_id, tau)
        return states

    def finish(self, move_cid: int) -> int:
        """Like libfranka: answer each state with ``torque_command_finished`` until the robot
        leaves the motion (one copy may arrive late), then read the Move response."""
        for _ in range(1000):
            state = self.state()
            if state.robot_mode != fp.RobotMode.MOVE:
                break
            self.command(state.message_id, (0.0,) * 7, finished=True)
        _, body = self.response(move_cid)
        return body[0]

    def close(self) -> None:
        self.tcp.close()
        self.udp.close()


@pytest.fixture
def stub(request: pytest.FixtureRequest) -> Iterator[RobotStub]:
    """An in-process stub. The raw clients of these tests share the GIL with its thread, so a
    scheduling stall of this process costs both; tests that check something else than the
    lost-command rule allow 2000 lost commands in a row instead of 20 (parametrize indirectly
    with ``"strict"`` for the robot's rule)."""
    strict = getattr(request, "param", None) == "strict"
    config = StubConfig(
        plant="pinocchio",
        q_start=Q_START,
        handshake_timeout_s=0.5,
        message_timeout_s=0.3,
        lost_command_limit=20 if strict else 2000,
    )
    robot_stub = RobotStub("127.0.0.1", 0, plant_factory=pinocchio_plant_factory(), config=config)
    with robot_stub:
        yield robot_stub
    assert robot_stub.failure is None


@pytest.fixture
def client(stub: RobotStub) -> Iterator[RawClient]:
    raw = RawClient(stub.tcp_address)
    assert raw.connect() == (fp.ConnectStatus.SUCCESS, fp.PROTOCOL_VERSION)
    yield raw
    raw.close()


# ------------------------------------------------------------------------------ session


def test_states_flow_after_connect_and_match_the_plant(stub: RobotStub, client: RawClient) -> None:
    states = [client.state(newest=False) for _ in range(50)]
    ids = [s.message_id for s in states]
    assert np.all(np.diff(ids) == 1), "the stub sends one state per tick, ids +1 each"
    assert client.server_udp == stub.udp_address
    last = states[-1]
    assert last.robot_mode == fp.RobotMode.IDLE
    assert last.motion_generator_mode == fp.MotionGeneratorMode.IDLE
    assert last.controller_mode == fp.ControllerMode.JOINT_IMPEDANCE
    assert not any(last.errors)
    plant_q = stub.plant.read().q
    np.testing.assert_allclose(last.q, plant_q.astype(np.float32), rtol=0, atol=0)
    np.testing.assert_allclose(last.q, Q_START, atol=1e-6)
    np.testing.assert_array_equal(last.dq, 0.0)
    # The robot holds the arm: measured torque = gravity, commanded torque 0.
    np.testing.assert_allclose(last.tau_J, stub.model.gravity(plant_q), atol=1e-4)
    np.testing.assert_array_equal(last.tau_J_d, 0.0)
    # Poses: EE = K = the tool frame by default; column-major.
    tool = stub.model.tool_pose(plant_q).homogeneous
    np.testing.assert_allclose(last.O_T_EE.reshape(4, 4, order="F"), tool, atol=1e-6)
    F_T_EE = last.F_T_EE.reshape(4, 4, order="F")
    np.testing.assert_allclose(F_T_EE[:3, 3], [0, 0, stub.model.pad.offset_m], atol=1e-7)
    np.testing.assert_allclose(last.EE_T_K, np.eye(4).ravel(), atol=0)
    assert last.m_ee[0] == pytest.approx(0.73 + 0.03 + stub.model.pad.mass_kg, abs=1e-5)
    assert last.elbow[0] == pytest.approx(Q_START[2], abs=1e-6) and last.elbow[1] == -1.0


def test_wrong_protocol_version_is_refused(stub: RobotStub) -> None:
    old = RawClient(stub.tcp_address)
    assert old.connect(version=9) == (fp.ConnectStatus.INCOMPATIBLE_LIBRARY_VERSION, 10)
    assert old.closed_by_peer()
    old.close()
    assert stub.stats.version_mismatches == 1
    good = RawClient(stub.tcp_address)
    assert good.connect() == (fp.ConnectStatus.SUCCESS, 10)
    assert good.state().robot_mode == fp.RobotMode.IDLE
    good.close()


def test_robot_model_urdf_is_what_libfranka_needs(stub: RobotStub, client: RawClient) -> None:
    status, urdf = client.request(fp.Command.GET_ROBOT_MODEL)
    assert status == 0
    root = ET.fromstring(urdf.decode())
    assert root.tag == "robot" and not root.get("name", "").startswith("tmr")
    joints = {j.get("name"): j for j in root.iter("joint")}
    for i in range(1, 8):
        joint = joints[f"joint{i}"]
        limit = joint.find("limit")
        pbvl = joint.find("position_based_velocity_limits")
        assert limit is not None and pbvl is not None
        for attr in ("velocity", "upper", "lower"):
            float(limit.get(attr, "x"))
        for attr in ("velocity_offset", "deceleration_limit"):
            float(pbvl.get(attr, "x"))
    # No other joint name contains "jointN" (libfranka matches substrings).
    assert sorted(str(name) for name in joints) == [f"joint{i}" for i in range(1, 9)]
    assert "link8" in {link.get("name") for link in root.iter("link")}
    # The arm URDF plus the end effector of the state has the stub's gravity.
    arm = pin.buildModelFromXML(urdf.decode())
    state = client.state()
    inertia = pin.Inertia(
        float(state.m_ee[0]),
        state.F_x_Cee.astype(float),
        state.I_ee.reshape(3, 3, order="F").astype(float),
    )
    flange = arm.frames[arm.getFrameId("link8")].placement
    j7 = arm.getJointId("joint7")
    arm.inertias[j7] = arm.inertias[j7] + flange.act(inertia)
    data = arm.createData()
    for q in np.random.default_rng(1).uniform(-1.5, 1.5, size=(5, 7)):
        expected = stub.model.gravity(q)
        np.testing.assert_allclose(pin.computeGeneralizedGravity(arm, data, q), expected, atol=1e-4)


def test_setters_are_parsed_validated_and_answered(stub: RobotStub, client: RawClient) -> None:
    ok = fp.SetterStatus.SUCCESS
    bad = fp.SetterStatus.INVALID_ARGUMENT_REJECTED
    collision = fp.SET_COLLISION_BEHAVIOR_REQUEST.pack(*([20.0] * 28 + [30.0] * 24))
    assert client.request(fp.Command.SET_COLLISION_BEHAVIOR, collision)[0] == ok
    impedance = fp.SET_JOINT_IMPEDANCE_REQUEST.pack(*[3000.0] * 7)
    assert client.request(fp.Command.SET_JOINT_IMPEDANCE, impedance)[0] == ok
    cartesian = fp.SET_CARTESIAN_IMPEDANCE_REQUEST.pack(*[3000.0] * 3, *[300.0] * 3)
    assert client.request(fp.Command.SET_CARTESIAN_IMPEDANCE, cartesian)[0] == ok
    guiding = fp.SET_GUIDING_MODE_REQUEST.pack(*[True] * 6, False)
    assert client.request(fp.Command.SET_GUIDING_MODE, guiding)[0] == ok
    NE_T_EE = np.eye(4)
    NE_T_EE[:3, 3] = [0.0, 0.0, 0.05]
    payload = fp.SET_NE_TO_EE_REQUEST.pack(*NE_T_EE.ravel(order="F"))
    assert client.request(fp.Command.SET_NE_TO_EE, payload)[0] == ok
    EE_T_K = np.eye(4)
    EE_T_K[:3, 3] = [0.01, 0.0, 0.0]
    payload = fp.SET_EE_TO_K_REQUEST.pack(*EE_T_K.ravel(order="F"))
    assert client.request(fp.Command.SET_EE_TO_K, payload)[0] == ok
    load = fp.SET_LOAD_REQUEST.pack(0.5, 0.0, 0.0, 0.05, *np.eye(3).ravel() * 1e-3)
    assert client.request(fp.Command.SET_LOAD, load)[0] == ok
    wait_for(lambda: client.state().m_load[0] == 0.5, what="the load in the state")
    state = client.state()
    np.testing.assert_allclose(state.NE_T_EE.reshape(4, 4, order="F"), NE_T_EE, atol=1e-7)
    np.testing.assert_allclose(state.EE_T_K.reshape(4, 4, order="F"), EE_T_K, atol=1e-7)
    tool = stub.model.tool_pose(stub.plant.read().q).homogeneous
    np.testing.assert_allclose(state.O_T_EE.reshape(4, 4, order="F"), tool @ NE_T_EE, atol=1e-6)
    # Invalid values are answered kInvalidArgumentRejected, the session goes on.
    nan = fp.SET_JOINT_IMPEDANCE_REQUEST.pack(*[float("nan")] * 7)
    assert client.request(fp.Command.SET_JOINT_IMPEDANCE, nan)[0] == bad
    sheared = np.eye(4)
    sheared[0, 1] = 0.5
    payload = fp.SET_EE_TO_K_REQUEST.pack(*sheared.ravel(order="F"))
    assert client.request(fp.Command.SET_EE_TO_K, payload)[0] == bad
    negative = fp.SET_LOAD_REQUEST.pack(-1.0, *[0.0] * 12)
    assert client.request(fp.Command.SET_LOAD, negative)[0] == bad
    assert stub.stats.invalid_arguments == 3
    assert client.state().robot_mode == fp.RobotMode.IDLE


# ------------------------------------------------------------------------------ bad input


def _header(command: int, cid: int, size: int) -> bytes:
    return fp.HEADER.pack(command, cid, size)


MALFORMED = {
    "unknown command": (_header(99, 0, 12), "tcp_unknown_commands"),
    "size below the header": (_header(fp.Command.CONNECT, 0, 4), "tcp_bad_sizes"),
    "size of another command": (_header(fp.Command.CONNECT, 0, 125) + b"\0" * 113, "tcp_bad_sizes"),
    "huge size": (_header(fp.Command.GET_ROBOT_MODEL, 0, 2**31), "tcp_bad_sizes"),
    "request before Connect": (
        fp.encode_message(fp.Command.MOVE, 0, fp.MoveRequest().encode_payload()),
        "tcp_out_of_order",
    ),
    "random bytes": (bytes(np.random.default_rng(3).integers(0, 256, 4000, dtype=np.uint8)), ""),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_tcp_closes_that_connection_only(stub: RobotStub, case: str) -> None:
    data, counter = MALFORMED[case]
    rogue = RawClient(stub.tcp_address)
    rogue.tcp.sendall(data)
    assert rogue.closed_by_peer(), "the stub must close a connection that breaks the protocol"
    rogue.close()
    if counter:
        assert getattr(stub.stats, counter) == 1
    good = RawClient(stub.tcp_address)
    assert good.connect() == (0, 10)
    good.answer(5)
    good.close()


@pytest.mark.slow
def test_truncated_messages_are_dropped(stub: RobotStub) -> None:
    # The connection stays open with half a message: closed after message_timeout_s.
    rogue = RawClient(stub.tcp_address)
    rogue.tcp.sendall(fp.encode_connect_request(0, rogue.udp_port)[:14])
    assert rogue.closed_by_peer(timeout=3.0)
    rogue.close()
    # The client closes inside a message.
    rogue = RawClient(stub.tcp_address)
    assert rogue.connect() == (0, 10)
    rogue.tcp.sendall(fp.encode_message(fp.Command.SET_LOAD, 1, b"\0" * 104)[:50])
    rogue.close()
    wait_for(lambda: stub.stats.tcp_truncated == 2, what="two truncated messages counted")
    good = RawClient(stub.tcp_address)
    assert good.connect() == (0, 10)
    good.close()


@pytest.mark.slow
def test_silent_connection_is_closed_after_the_handshake_timeout(stub: RobotStub) -> None:
    silent = RawClient(stub.tcp_address)
    assert silent.closed_by_peer(timeout=3.0)
    silent.close()
    assert stub.stats.handshake_timeouts == 1


def test_second_concurrent_client_is_refused(stub: RobotStub, client: RawClient) -> None:
    first = client.state(newest=False).message_id
    try:
        second = RawClient(stub.tcp_address)
    except ConnectionResetError:
        pass  # reset so fast that connect() itself reports it
    else:
        assert second.closed_by_peer(), "a second client is reset at once"
        second.close()
    ids = [client.state(newest=False).message_id for _ in range(20)]
    assert ids[0] > first and np.all(np.diff(ids) == 1)
    assert stub.stats.connections_refused == 1
    assert client.request(fp.Command.AUTOMATIC_ERROR_RECOVERY)[0] == 0


# ------------------------------------------------------------------------------ motions


@pytest.mark.slow
def test_torque_motion_starts_and_finishes(stub: RobotStub, client: RawClient) -> None:
    cid = client.send(fp.Command.MOVE, fp.MoveRequest().encode_payload())
    _, body = client.response(cid)
    assert body[0] == fp.MoveStatus.MOTION_STARTED
    # kMotionStarted follows the first kMove state: it is already in our UDP queue.
    first = client.state()
    assert first.robot_mode == fp.RobotMode.MOVE
    assert first.motion_generator_mode == fp.MotionGeneratorMode.NONE
    assert first.controller_mode == fp.ControllerMode.EXTERNAL_CONTROLLER
    client.command(first.message_id)
    states = client.answer(300)
    assert all(s.robot_mode == fp.RobotMode.MOVE for s in states)
    assert 0.0 < states[-1].control_command_success_rate <= 1.0
    # A setter, a second Move and error recovery are not possible during a motion.
    status, _ = client.request(fp.Command.SET_JOINT_IMPEDANCE, b"\0" * 56)
    assert status == fp.SetterStatus.COMMAND_NOT_POSSIBLE_REJECTED
    status, _ = client.request(fp.Command.MOVE, fp.MoveRequest().encode_payload())
    assert status == fp.MoveStatus.COMMAND_NOT_POSSIBLE_REJECTED
    assert client.finish(cid) == fp.MoveStatus.SUCCESS
    after = client.state()
    assert after.robot_mode == fp.RobotMode.IDLE
    assert after.motion_generator_mode == fp.MotionGeneratorMode.IDLE
    assert stub.stats.motions_finished == 1 and stub.stats.motions_aborted == 0
    assert stub.stats.commands_in_time >= 150  # of 300 answers (a loaded machine loses some)


def test_only_torque_control_is_served(stub: RobotStub, client: RawClient) -> None:
    position = fp.MoveRequest(
        controller_mode=fp.MoveControllerMode.JOINT_IMPEDANCE,
        motion_generator_mode=fp.MoveMotionGeneratorMode.JOINT_POSITION,
    )
    status, _ = client.request(fp.Command.MOVE, position.encode_payload())
    assert status == fp.MoveStatus.COMMAND_NOT_POSSIBLE_REJECTED
    invalid = fp.MoveRequest(controller_mode=7)
    status, _ = client.request(fp.Command.MOVE, invalid.encode_payload())
    assert status == fp.MoveStatus.INVALID_ARGUMENT_REJECTED
    assert client.state().robot_mode == fp.RobotMode.IDLE


@pytest.mark.slow
def test_stub_adds_gravity_to_the_commanded_torque(stub: RobotStub, client: RawClient) -> None:
    cid = client.start_motion()
    held = client.answer(200)
    np.testing.assert_allclose(held[-1].q, Q_START, atol=1e-5)  # zero above gravity: still
    np.testing.assert_allclose(
        held[-1].tau_J, stub.model.gravity(held[-1].q.astype(float)), atol=1e-3
    )
    # 0.2 N m above gravity on joint 7: it accelerates, gravity still compensated.
    tau = np.zeros(7)
    tau[6] = 0.2
    pushed = client.answer(100, tau)
    assert all(s.robot_mode == fp.RobotMode.MOVE for s in pushed)
    last = pushed[-1]
    assert last.dq[6] > 0.1
    assert last.q[6] > Q_START[6] + 0.005
    np.testing.assert_allclose(last.tau_J_d, tau, atol=1e-6)
    # tau_J = tau_J_d + g(q) at the q of the state before (1 ms earlier: q - dq dt).
    q_before = last.q.astype(float) - 1e-3 * last.dq.astype(float)
    np.testing.assert_allclose(last.tau_J - last.tau_J_d, stub.model.gravity(q_before), atol=2e-3)
    assert client.finish(cid) == fp.MoveStatus.SUCCESS
    ended = client.state()
    # Idle: zero torque above gravity; the arm settles where the motion ended, then is frozen.
    wait_for(lambda: stub.at_rest, timeout=3.0, what="the arm to settle")
    client.flush()
    first, second = client.state(newest=False), client.state(newest=False)
    assert first.robot_mode == second.robot_mode == fp.RobotMode.IDLE
    np.testing.assert_array_equal(first.tau_J_d, 0.0)
    np.testing.assert_array_equal(first.q, second.q)  # frozen
    assert np.abs(first.dq).max() < 1e-4
    np.testing.assert_allclose(first.q, ended.q, atol=0.02)
    np.testing.assert_allclose(first.tau_J, stub.model.gravity(first.q.astype(float)), atol=1e-2)


@pytest.mark.slow
def test_garbage_udp_is_ignored_and_counted(stub: RobotStub, client: RawClient) -> None:
    cid = client.start_motion()
    foreign = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    foreign.bind(("127.0.0.1", 0))
    injected = {"wrong_size": 0, "foreign": 0, "stale": 0, "future": 0, "duplicate": 0}
    applied = []
    assert client.server_udp is None or client.server_udp == stub.udp_address
    for i in range(600):
        state = client.state()
        applied.append(state.tau_J_d.copy())
        mid = state.message_id
        client.command(mid)
        if i % 10 == 5:
            assert client.server_udp is not None
            for size in (0, 370, 372, 1377):
                client.udp.sendto(b"\1" * size, client.server_udp)
                injected["wrong_size"] += 1
            foreign.sendto(fp.encode_torque_command(mid, [0.05] * 7), client.server_udp)
            injected["foreign"] += 1
            client.command(mid - 5, [0.05] * 7)
            injected["stale"] += 1
            client.command(mid + 100, [0.05] * 7)
            injected["future"] += 1
            client.command(mid, [0.05] * 7)
            injected["duplicate"] += 1
    foreign.close()
    assert client.finish(cid) == fp.MoveStatus.SUCCESS
    stats = stub.stats
    assert stats.udp_wrong_size == injected["wrong_size"]
    assert stats.udp_foreign == injected["foreign"]
    assert stats.udp_stale >= injected["stale"]
    assert stats.udp_future == injected["future"]
    # A duplicate counts as such unless the original was late (then it is stale).
    assert stats.udp_duplicate + stats.udp_stale >= injected["duplicate"] + injected["stale"]
    assert stats.motions_aborted == 0 and stats.motions_finished == 1
    assert np.all(np.array(applied) == 0.0), "no ignored datagram moved the arm"
    assert stats.commands_in_time >= 0.5 * 600  # timing: loose (a loaded machine loses some)
    assert stats.internal_errors == 0


@pytest.mark.parametrize("stub", ["strict"], indirect=True)
def test_silent_client_raises_communication_violation_until_recovery(
    stub: RobotStub, client: RawClient
) -> None:
    cid = client.start_motion()
    client.answer(50)
    # Go silent: after 20 lost commands the motion ends with kReflexAborted.
    _, body = client.response(cid)
    assert body[0] == fp.MoveStatus.REFLEX_ABORTED
    state = client.state()
    assert state.robot_mode == fp.RobotMode.REFLEX
    assert state.motion_generator_mode == fp.MotionGeneratorMode.IDLE
    assert state.controller_mode != fp.ControllerMode.EXTERNAL_CONTROLLER
    assert fp.error_names(state.errors) == ["communication_constraints_violation"]
    assert fp.error_names(state.reflex_reason) == ["communication_constraints_violation"]
    assert stub.stats.communication_violations == 1
    assert stub.stats.max_lost_in_a_row >= 20
    # No new motion in reflex; StopMove still succeeds (libfranka sends it from a destructor).
    status, _ = client.request(fp.Command.MOVE, fp.MoveRequest().encode_payload())
    assert status == fp.MoveStatus.COMMAND_NOT_POSSIBLE_REJECTED
    assert client.request(fp.Command.STOP_MOVE)[0] == fp.StopMoveStatus.SUCCESS
    assert client.request(fp.Command.AUTOMATIC_ERROR_RECOVERY)[0] == 0
    state = client.state()
    assert state.robot_mode == fp.RobotMode.IDLE and not any(state.errors)
    # A new motion works (kept short: this stub has the robot's 20 ms rule).
    cid = client.start_motion()
    assert client.answer(3)[-1].robot_mode == fp.RobotMode.MOVE
    assert client.finish(cid) == fp.MoveStatus.SUCCESS


def test_torque_rate_violation_ends_the_motion(stub: RobotStub, client: RawClient) -> None:
    cid = client.start_motion()
    client.answer(20)
    # +-5 N m every cycle: 10 N m per ms whenever two commands arrive in a row (a jump after
    # n lost commands is judged over the n + 1 ms since the last one received).
    for i in range(200):
        state = client.state()
        if state.robot_mode != fp.RobotMode.MOVE:
            break
        tau = np.zeros(7)
        tau[1] = 5.0 if i % 2 == 0 else -5.0
        client.command(state.message_id, tau)
    _, body = client.response(cid)
    assert body[0] == fp.MoveStatus.REFLEX_ABORTED
    state = client.state()
    assert state.robot_mode == fp.RobotMode.REFLEX
    assert fp.error_names(state.errors) == ["controller_torque_discontinuity"]
    assert state.errors[fp.Error.CONTROLLER_TORQUE_DISCONTINUITY]
    assert np.abs(state.tau_J_d[1]) <= 5.0  # the violating torque was not applied
    assert stub.stats.torque_rate_violations == 1
    assert client.request(fp.Command.AUTOMATIC_ERROR_RECOVERY)[0] == 0


def test_torque_range_violation_ends_the_motion(stub: RobotStub, client: RawClient) -> None:
    cid = client.start_motion()
    tau = np.zeros(7)
    reason = None
    for _ in range(40):  # ramp joint 5 at 0.9 N m per cycle past its 12 N m limit
        state = client.state()
        if state.robot_mode != fp.RobotMode.MOVE:
            reason = fp.error_names(state.errors)
            break
        tau[4] = min(tau[4] + 0.9, 14.0)
        client.command(state.message_id, tau)
    _, body = client.response(cid)
    assert body[0] == fp.MoveStatus.REFLEX_ABORTED
    if reason is None:
        reason = fp.error_names(client.state().errors)
    assert reason == ["tau_J_range_violation"]
    assert stub.stats.torque_range_violations == 1


def test_client_leaving_mid_motion_stops_it(stub: RobotStub, client: RawClient) -> None:
    client.start_motion()
    client.answer(30)
    client.close()
    wait_for(lambda: stub.stats.disconnects_in_motion == 1, what="the disconnect")
    assert stub.robot_mode == fp.RobotMode.IDLE

    def idle_state_sent() -> bool:
        last = stub.last_state()
        return last is not None and last.robot_mode == fp.RobotMode.IDLE

    wait_for(idle_state_sent, what="an idle state")
    nxt = RawClient(stub.tcp_address)
    assert nxt.connect() == (0, 10)
    assert nxt.state().robot_mode == fp.RobotMode.IDLE
    cid = nxt.start_motion()
    nxt.answer(20)
    assert nxt.finish(cid) == fp.MoveStatus.SUCCESS
    nxt.close()


def test_stop_move_ends_the_motion(stub: RobotStub, client: RawClient) -> None:
    cid = client.start_motion()
    client.answer(10)
    stop = client.send(fp.Command.STOP_MOVE)
    assert client.response(stop)[1][0] == fp.StopMoveStatus.SUCCESS
    assert client.response(cid)[1][0] == fp.MoveStatus.ABORTED
    assert client.state().robot_mode == fp.RobotMode.IDLE
    assert stub.stats.motions_stopped == 1


def test_stopping_the_stub_resets_its_client(stub: RobotStub, client: RawClient) -> None:
    client.state()
    stub.stop()
    assert client.closed_by_peer()
    assert not stub.running


# ------------------------------------------------------------------------------ config, CLI


def test_config_toml_round_trip_and_errors(tmp_path: Path) -> None:
    config = StubConfig(plant="pinocchio", q_start=Q_START, lost_command_limit=30, spin_us=100,
                        sleep_chunk_us=0)
    path = tmp_path / "stub.toml"
    path.write_text(config.to_toml())
    assert StubConfig.from_toml(path) == config
    path.write_text('plant = "pinocchio"\nspin_us = 50\n')
    assert StubConfig.from_toml(path).spin_us == 50
    with pytest.raises(ConfigError, match="unknown stub config keys"):
        StubConfig.from_mapping({"plnt": "mujoco"})
    with pytest.raises(ConfigError, match="plant"):
        StubConfig(plant="gazebo")
    with pytest.raises(ConfigError, match="q_start"):
        StubConfig(q_start=(0.0,) * 6)
    with pytest.raises(ConfigError, match="sleep_chunk_us"):
        StubConfig(sleep_chunk_us=-1)
    path.write_text("plant = [")
    with pytest.raises(ConfigError, match="cannot read"):
        StubConfig.from_toml(path)


def test_main_reports_bad_config_and_busy_address(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('plant = "gazebo"\n')
    assert main(["--config", str(bad)]) == 2
    busy = socket.socket()
    busy.bind(("127.0.0.1", 0))
    busy.listen()
    try:
        port = busy.getsockname()[1]
        assert main(["--host", "127.0.0.1", "--port", str(port), "--plant", "pinocchio"]) == 3
    finally:
        busy.close()


@pytest.mark.slow
def test_stub_process_serves_and_stops_cleanly_on_sigterm() -> None:
    with StubProcess(StubConfig(plant="pinocchio")) as proc:
        assert proc.port == fp.COMMAND_PORT and proc.host.startswith("127.")
        raw = RawClient((proc.host, proc.port))
        assert raw.connect() == (0, 10)
        assert raw.state().robot_mode == fp.RobotMode.IDLE
        assert raw.server_udp == (proc.host, proc.udp_port)
        assert proc.stats()["sessions"] == 1
        proc.stop()
        assert raw.closed_by_peer()
        raw.close()
        assert proc.returncode == 0
        assert proc.final_stats is not None and proc.final_stats["sessions"] == 1


def test_free_loopback_host_skips_taken_addresses() -> None:
    host = free_loopback_host()
    taken = socket.socket()
    taken.bind((host, fp.COMMAND_PORT))
    try:
        with pytest.raises(OSError) as info:
            socket.socket().bind((host, fp.COMMAND_PORT))
        assert info.value.errno == errno.EADDRINUSE
        assert free_loopback_host() != host
    finally:
        taken.close()


# ------------------------------------------------------------------------------ pylibfranka


@pytest.fixture
def stub_proc(request: pytest.FixtureRequest) -> Iterator[StubProcess]:
    """A fresh stub process per test (about 0.5 s): a failed test's traceback may keep its
    pylibfranka Robot, hence its connection, alive, and the stub serves one client at a time.

    Tests of other things than the lost-command rule allow 1000 lost commands in a row instead
    of 20, so that load on the shared 2-core machine (a client stalled for 20 ms) does not fail
    them with another reflex; parametrize indirectly with ``"strict"`` for the robot's 20."""
    strict = getattr(request, "param", None) == "strict"
    config = StubConfig(
        plant="pinocchio", q_start=Q_START, lost_command_limit=20 if strict else 1000
    )
    with StubProcess(config) as proc:
        yield proc


@pytest.fixture
def watchdog() -> Iterator[None]:
    """pylibfranka blocks with the GIL held: if it ever hung, end the run with tracebacks."""
    faulthandler.dump_traceback_later(120, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


@pytest.fixture
def robot(stub_proc: StubProcess, watchdog: None) -> Iterator[object]:
    franka_robot = pylibfranka.Robot(stub_proc.host, pylibfranka.RealtimeConfig.kIgnore)
    franka_robot.automatic_error_recovery()
    yield franka_robot
    # Disconnect before the next test: the stub serves one client at a time, and objects
    # such as a loaded Model keep the Robot (its connection) alive.
    del franka_robot
    gc.collect()


@pytest.mark.slow
@needs_pylibfranka
def test_pylibfranka_reads_the_plant_state(robot: Any) -> None:
    state = robot.read_once()
    assert state.robot_mode == pylibfranka.RobotMode.Idle
    np.testing.assert_allclose(state.q, Q_START, atol=1e-6)
    np.testing.assert_array_equal(state.dq, 0.0)
    later = robot.read_once()
    assert later.time.to_sec() > state.time.to_sec()
    model = RobotModel()
    q = np.array(state.q)
    # libfranka's own model (our URDF + m_ee/F_x_Cee) agrees with the stub's gravity.
    franka_model = robot.load_model()
    np.testing.assert_allclose(franka_model.gravity(state), model.gravity(q), atol=1e-4)
    O_T_EE = np.array(state.O_T_EE).reshape(4, 4, order="F")
    np.testing.assert_allclose(O_T_EE, model.tool_pose(q).homogeneous, atol=1e-6)
    assert not state.current_errors


@pytest.mark.slow
@needs_pylibfranka
def test_pylibfranka_two_second_torque_loop_finishes(
    robot: Any, stub_proc: StubProcess, record_property: Callable[[str, object], None]
) -> None:
    before = stub_proc.stats()
    stiffness = np.array([40.0, 40.0, 40.0, 40.0, 15.0, 15.0, 5.0])
    damping = np.array([5.0, 5.0, 5.0, 5.0, 1.5, 1.5, 0.5])
    q0 = np.array(Q_START)
    control = robot.start_torque_control()
    times = []
    tau_prev = np.zeros(7)
    for i in range(2000):
        state, _ = control.readOnce()
        times.append(round(state.time.to_sec() * 1000))
        tau = stiffness * (q0 - np.array(state.q)) - damping * np.array(state.dq)
        tau = np.clip(tau, tau_prev - 0.5, tau_prev + 0.5)
        tau_prev = tau
        command = pylibfranka.Torques(tau.tolist())
        command.motion_finished = i == 1999
        control.writeOnce(command)
    del control
    after = robot.read_once()
    assert after.robot_mode == pylibfranka.RobotMode.Idle
    np.testing.assert_allclose(after.q, Q_START, atol=1e-3)
    stats = stub_proc.stats()
    assert stats["motions_finished"] == before["motions_finished"] + 1
    assert stats["motions_aborted"] == before["motions_aborted"]
    in_time = stats["commands_in_time"] - before["commands_in_time"]
    lost = stats["commands_lost"] - before["commands_lost"]
    gaps = int(np.sum(np.diff(times) - 1))
    record_property("success_rate", in_time / max(in_time + lost, 1))
    record_property("client_missed_states", gaps)
    # Sanity bounds only (the rates are recorded): on a quiet machine 99.5-99.95 % in time and
    # 0-1 missed states per 2000; other jobs on the shared 2 cores cost up to half of them.
    assert in_time >= 0.1 * 2000
    assert gaps <= 0.5 * 2000


@pytest.mark.slow
@needs_pylibfranka
def test_pylibfranka_second_client_is_refused(robot: Any, stub_proc: StubProcess) -> None:
    refused = stub_proc.stats()["connections_refused"]
    t0 = time.monotonic()
    with pytest.raises(pylibfranka.NetworkException):
        pylibfranka.Robot(stub_proc.host, pylibfranka.RealtimeConfig.kIgnore)
    assert time.monotonic() - t0 < 2.5
    assert stub_proc.stats()["connections_refused"] == refused + 1
    assert robot.read_once().robot_mode == pylibfranka.RobotMode.Idle


@pytest.mark.slow
@needs_pylibfranka
@pytest.mark.parametrize("stub_proc", ["strict"], indirect=True)
def test_pylibfranka_silence_raises_and_recovery_restores(
    robot: Any, stub_proc: StubProcess
) -> None:
    control = robot.start_torque_control()
    for _ in range(100):
        control.readOnce()
        control.writeOnce(pylibfranka.Torques([0.0] * 7))
    time.sleep(0.030)  # 30 ms without commands
    # The stub raised the error during the silence (reading on, still silent, only covers a
    # stub that was itself stalled meanwhile).
    t0 = time.monotonic()
    with pytest.raises(pylibfranka.ControlException, match="communication_constraints_violation"):
        while time.monotonic() - t0 < 0.5:
            control.readOnce()
    del control
    state = robot.read_once()
    assert state.robot_mode == pylibfranka.RobotMode.Reflex
    assert state.current_errors.communication_constraints_violation
    assert state.last_motion_errors.communication_constraints_violation
    with pytest.raises((pylibfranka.ControlException, pylibfranka.CommandException)):
        robot.start_torque_control()
    robot.automatic_error_recovery()
    state = robot.read_once()
    assert state.robot_mode == pylibfranka.RobotMode.Idle and not state.current_errors
    control = robot.start_torque_control()  # kept short: this stub has the robot's 20 ms rule
    for i in range(10):
        control.readOnce()
        command = pylibfranka.Torques([0.0] * 7)
        command.motion_finished = i == 9
        control.writeOnce(command)
    assert robot.read_once().robot_mode == pylibfranka.RobotMode.Idle
    assert stub_proc.stats()["communication_violations"] == 1


@pytest.mark.slow
@needs_pylibfranka
def test_pylibfranka_torque_rate_violation(robot: Any, stub_proc: StubProcess) -> None:
    control = robot.start_torque_control()
    for _ in range(20):
        control.readOnce()
        control.writeOnce(pylibfranka.Torques([0.0] * 7))
    # +-5 N m every cycle (a single jump would be legal after enough lost commands).
    with pytest.raises(pylibfranka.ControlException, match="controller_torque_discontinuity"):
        for i in range(200):
            control.readOnce()
            tau = 5.0 if i % 2 == 0 else -5.0
            control.writeOnce(pylibfranka.Torques([0.0, tau, 0.0, 0.0, 0.0, 0.0, 0.0]))
    del control
    state = robot.read_once()
    assert state.robot_mode == pylibfranka.RobotMode.Reflex
    assert state.last_motion_errors.controller_torque_discontinuity
    robot.automatic_error_recovery()


NOISE_SCRIPT = textwrap.dedent(
    """
    import json, socket, sys, time
    host, udp_port, tcp_port = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
    start, seconds, window = float(sys.argv[4]), float(sys.argv[5]), float(sys.argv[6])
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", 0))
    sent = {"udp": 0, "tcp": 0}
    next_udp = next_tcp = start
    while (now := time.monotonic()) < start + seconds:
        if int((now - start) / window) % 2 == 0:  # quiet window
            time.sleep(0.001)
            continue
        if now >= next_udp:
            for size in (1, 371, 1377, 2000):
                udp.sendto(bytes(size), (host, udp_port))
                sent["udp"] += 1
            next_udp = now + 0.01
        if now >= next_tcp:
            sent["tcp"] += 1
            try:
                rogue = socket.create_connection((host, tcp_port), timeout=1.0)
                rogue.sendall(bytes([255]) * 64)
                rogue.close()
            except (ConnectionResetError, BrokenPipeError):
                pass  # refused so fast that connect() or send() saw the reset
            next_tcp = now + 0.05
        time.sleep(0.001)
    print(json.dumps(sent), flush=True)
    """
)


@pytest.mark.slow
@needs_pylibfranka
def test_pylibfranka_session_survives_network_noise(
    robot: Any, stub_proc: StubProcess, record_property: Callable[[str, object], None]
) -> None:
    before = stub_proc.stats()
    window = 0.1
    start = time.monotonic() + 0.5
    injector = subprocess.Popen(
        [
            sys.executable,
            "-c",
            NOISE_SCRIPT,
            stub_proc.host,
            str(stub_proc.udp_port),
            str(stub_proc.port),
            repr(start),
            "2.0",
            repr(window),
        ],
        stdout=subprocess.PIPE,
    )
    try:
        control = robot.start_torque_control()
        # The noise comes from another process, in windows of 100 ms alternating with quiet
        # ones: load on the shared machine hits both alike, so they can be compared.
        times, noisy = [], []
        while time.monotonic() < start:
            control.readOnce()
            control.writeOnce(pylibfranka.Torques([0.0] * 7))
        for i in range(2000):
            state, _ = control.readOnce()
            times.append(round(state.time.to_sec() * 1000))
            noisy.append(int((time.monotonic() - start) / window) % 2 == 1)
            command = pylibfranka.Torques([0.0] * 7)
            command.motion_finished = i == 1999
            control.writeOnce(command)
        del control
        out, _ = injector.communicate(timeout=10)
    finally:
        if injector.poll() is None:
            injector.kill()
            injector.communicate(timeout=10)
    sent = json.loads(out)
    stats = stub_proc.stats()
    assert sent["udp"] > 100 and sent["tcp"] > 10
    assert stats["udp_foreign"] - before["udp_foreign"] == sent["udp"]
    assert stats["connections_refused"] - before["connections_refused"] == sent["tcp"]
    assert stats["motions_finished"] == before["motions_finished"] + 1
    assert stats["motions_aborted"] == before["motions_aborted"]
    # The stub sent every state while serving the noise (deterministic; the counters are read
    # while the loop runs, so one may be a tick ahead), and did not fail.
    sent_states = stats["states_sent"] - before["states_sent"]
    assert abs(sent_states - (stats["ticks"] - before["ticks"])) <= 1
    assert stats["internal_errors"] == 0
    # At the client, the noise costs no states beyond what load costs in the quiet windows
    # (observed 0 / 0 on a quiet machine).
    missed = np.diff(times) - 1
    in_noise = np.array(noisy[1:])
    missed_noisy = int(missed[in_noise].sum())
    missed_quiet = int(missed[~in_noise].sum())
    record_property("missed_states_noisy_quiet", (missed_noisy, missed_quiet))
    assert missed_noisy <= 2 * missed_quiet + 10, (missed_noisy, missed_quiet)
    assert robot.read_once().robot_mode == pylibfranka.RobotMode.Idle


CLIENT_SCRIPT = textwrap.dedent(
    """
    import sys, pylibfranka
    robot = pylibfranka.Robot(sys.argv[1], pylibfranka.RealtimeConfig.kIgnore)
    control = robot.start_torque_control()
    for i in range(100000):
        control.readOnce()
        control.writeOnce(pylibfranka.Torques([0.0] * 7))
        if i == 100:
            print("RUNNING", flush=True)
    """
)


@pytest.mark.slow
@needs_pylibfranka
def test_client_process_killed_mid_motion(stub_proc: StubProcess, watchdog: None) -> None:
    before = stub_proc.stats()
    child = subprocess.Popen(
        [sys.executable, "-c", CLIENT_SCRIPT, stub_proc.host],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        assert child.stdout is not None and child.stderr is not None
        line = child.stdout.readline().strip()
        if line != b"RUNNING":
            child.wait(timeout=10)
            raise AssertionError(f"client did not start: {child.stderr.read().decode()[-2000:]}")
        child.kill()
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)
        for pipe in (child.stdout, child.stderr):
            if pipe is not None:
                pipe.close()
    wait_for(
        lambda: stub_proc.stats()["disconnects_in_motion"] == before["disconnects_in_motion"] + 1,
        timeout=5.0,
        what="the stub to notice the dead client",
    )
    robot = pylibfranka.Robot(stub_proc.host, pylibfranka.RealtimeConfig.kIgnore)
    assert robot.read_once().robot_mode == pylibfranka.RobotMode.Idle
    control = robot.start_torque_control()
    for i in range(100):
        control.readOnce()
        command = pylibfranka.Torques([0.0] * 7)
        command.motion_finished = i == 99
        control.writeOnce(command)
    del control, robot


@pytest.mark.slow
@needs_pylibfranka
@pytest.mark.parametrize("robot_name", ["fr3", "panda"])
def test_pylibfranka_model_of_the_served_robot_is_qpwipes(robot_name: str, watchdog: None) -> None:
    """The same robot end to end: libfranka's ``Robot.load_model()`` on what ``qpwipe stub
    --robot ROBOT`` serves (its URDF, its end effector in the state) gives the gravity and the
    mass matrix of qpwipe's controller model of ROBOT at random configurations."""
    ours = RobotModel(robot=robot_name)
    other = RobotModel(robot="panda" if robot_name == "fr3" else "fr3")
    config = StubConfig(robot=robot_name, plant="pinocchio", lost_command_limit=1000)
    with StubProcess(config) as proc:
        franka_robot = pylibfranka.Robot(proc.host, pylibfranka.RealtimeConfig.kIgnore)
        try:
            state = franka_robot.read_once()
            franka_model = franka_robot.load_model()
            rng = np.random.default_rng(16)
            worst_g = worst_M = 0.0
            nearest_other = np.inf
            for _ in range(25):
                q = rng.uniform(ours.limits.q_min + 0.05, ours.limits.q_max - 0.05)
                state.q = q.tolist()
                q32 = np.array(state.q)  # what libfranka evaluates at (the state's q as given)
                g = np.array(franka_model.gravity(state))
                M = np.array(franka_model.mass(state)).reshape(7, 7)
                worst_g = max(worst_g, float(np.abs(g - ours.gravity(q32)).max()))
                worst_M = max(worst_M, float(np.abs(M - ours.mass_matrix(q32)).max()))
                nearest_other = min(nearest_other,
                                    float(np.abs(M - other.mass_matrix(q32)).max()))
        finally:
            del franka_robot
            gc.collect()
    # float32 on the wire (the end effector's mass, centre and inertia) bounds the agreement
    assert worst_g < 1e-5, f"{robot_name}: gravity differs by {worst_g:.3g} N m"
    assert worst_M < 1e-6, f"{robot_name}: mass matrix differs by {worst_M:.3g} kg m^2"
    # and the check can tell: the other robot is far off everywhere
    assert nearest_other > 1e-3, nearest_other


def _source_link1_mass() -> float:
    """The Panda's link 1 mass [kg] as example-robot-data's file gives it."""
    path = RobotModel(robot="panda").urdf_path
    mass = ET.parse(path).getroot().find("link[@name='panda_link1']/inertial/mass")
    assert mass is not None
    return float(mass.get("value", "nan"))


@pytest.mark.parametrize(
    ("name", "joint6_lower", "link1_mass"),
    [("fr3", 0.5445, 2.9274653454), ("panda", -0.0175, None)],  # FR3: Franka's table
)
def test_served_urdf_is_the_chosen_robots(
    name: str, joint6_lower: float, link1_mass: float | None
) -> None:
    config = StubConfig(robot=name, plant="pinocchio")
    stub = RobotStub("127.0.0.1", 0, plant_factory=pinocchio_plant_factory(), config=config)
    assert stub.model.name == name
    root = ET.fromstring(stub.urdf)
    assert root.get("name") == name
    limit = root.find("joint[@name='joint6']/limit")
    assert limit is not None and float(limit.get("lower", "nan")) == joint6_lower
    mass = root.find("link[@name='link1']/inertial/mass")
    assert mass is not None
    expected = link1_mass if link1_mass is not None else _source_link1_mass()
    assert float(mass.get("value", "nan")) == expected


def test_stub_robot_choice_is_checked() -> None:
    with pytest.raises(ValueError, match=r"the model is a 'panda' but config\.robot is 'fr3'"):
        RobotStub("127.0.0.1", 0, config=StubConfig(robot="fr3"), model=RobotModel(robot="panda"))
    with pytest.raises(ConfigError, match=r"stub\.robot must be one of \['panda', 'fr3'\]"):
        StubConfig(robot="fer")
    config = StubConfig(robot="panda")
    assert StubConfig.from_mapping({"stub": {"robot": "panda"}}) == config
    assert "robot = \"panda\"" in config.to_toml()
    assert StubConfig().robot == "fr3"


@pytest.mark.slow
def test_stub_command_line_serves_the_robot_it_is_told(tmp_path: Path) -> None:
    """``qpwipe stub --robot panda`` (a real child process) serves the Panda's URDF."""
    host = free_loopback_host()
    code = textwrap.dedent(f"""
        import sys
        from qpwipe.cli.stub import main
        sys.exit(main(["--robot", "panda", "--plant", "pinocchio", "--host", "{host}",
                       "--port", "0"]))
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        ready, _, _ = select.select([proc.stdout], [], [], 60.0)
        assert ready, "qpwipe stub did not print READY within 60 s"
        line = proc.stdout.readline()  # READY {json}
        assert line.startswith("READY "), line
        tcp = json.loads(line.removeprefix("READY "))["tcp"]
        client = RawClient((tcp[0], int(tcp[1])))
        try:
            client.connect()
            status, urdf = client.request(fp.Command.GET_ROBOT_MODEL)
        finally:
            client.close()
        assert status == 0 and ET.fromstring(urdf.decode()).get("name") == "panda"
    finally:
        proc.terminate()
        proc.wait(timeout=10)
