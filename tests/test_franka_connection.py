"""The robot connection: a peer that accepts TCP and stays silent is a clear error within the
connect timeout, Ctrl-C and SIGTERM end ``qpwipe wipe`` with 130 and 143 while it connects
and while it runs, and a real handshake (the stub's) passes the check. Rows of issue 17.

The silent peer is a loopback TCP server in this process that accepts and never answers;
every wait is bounded.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from qpwipe.apps.stub_process import free_loopback_host
from qpwipe.backends.franka.connection import probe_robot
from qpwipe.backends.franka.protocol.enums import COMMAND_PORT
from qpwipe.backends.franka.stub import RobotStub, StubConfig, pinocchio_plant_factory
from qpwipe.errors import BackendError

pytest.importorskip("pylibfranka")


class SilentPeer:
    """Accepts TCP connections on ``host``:1337 and never sends a byte."""

    def __init__(self) -> None:
        self.host = free_loopback_host()
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind((self.host, COMMAND_PORT))
        self.listener.listen(4)
        self.listener.settimeout(0.1)
        self.accepted = threading.Event()
        self._stop = threading.Event()
        self._connections: list[socket.socket] = []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                connection, _ = self.listener.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self._connections.append(connection)  # held open, silent
            self.accepted.set()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for connection in self._connections:
            connection.close()
        self.listener.close()


@pytest.fixture
def silent_peer() -> Iterator[SilentPeer]:
    peer = SilentPeer()
    try:
        yield peer
    finally:
        peer.close()


@pytest.mark.slow
def test_a_silent_peer_is_a_clear_error_within_the_timeout(silent_peer: SilentPeer) -> None:
    """Row "--robot-ip of a peer that accepts TCP but never answers: hangs for ever": the
    backend's handshake check gives up after connect_timeout_s, saying what happened."""
    from qpwipe.backends.franka.backend import FrankaBackend

    t0 = time.monotonic()
    with pytest.raises(BackendError, match=r"accepted the TCP connection on port 1337 but did "
                       r"not answer libfranka's Connect request within 0\.5 s"):
        FrankaBackend(silent_peer.host, connect_timeout_s=0.5)
    assert 0.4 < time.monotonic() - t0 < 3.0
    assert silent_peer.accepted.is_set()


def test_nothing_listening_is_a_refused_connection() -> None:
    host = free_loopback_host()
    with pytest.raises(BackendError, match=f"Franka robot at {host}: the TCP connection to "
                       "port 1337 was refused"):
        probe_robot(host, 1.0)


def test_the_stubs_handshake_passes_and_frees_the_stub_for_the_client() -> None:
    """Against a real libfranka-protocol peer (the stub, in a thread) the check completes
    Connect and sees a state; the stub counts one session, and the next client connects."""
    config = StubConfig(plant="pinocchio")
    with RobotStub("127.0.0.1", 0, plant_factory=pinocchio_plant_factory(),
                   config=config) as stub:
        host, port = stub.tcp_address
        probe_robot(host, 2.0, port=port)
        deadline = time.monotonic() + 2.0
        while stub.stats.client_disconnects < 1 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stub.stats.sessions == 1 and stub.stats.client_disconnects == 1
        probe_robot(host, 2.0, port=port)  # a second client is served
        assert stub.stats.connections_refused == 0 and stub.stats.handshake_timeouts == 0


def _start_wipe(tmp_path: Path, *args: str, config: str = "") -> subprocess.Popen[str]:
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(config)
    # Ctrl-C as at a terminal: a child of a shell's background job inherits SIGINT ignored
    child = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
             "from qpwipe.cli import main; raise SystemExit(main())")
    return subprocess.Popen(
        [sys.executable, "-c", child, "wipe",
         "--config", str(scenario), "--out", str(tmp_path / "out"), "--no-figures", *args],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )


def _finish(proc: subprocess.Popen[str], timeout: float = 20.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, err


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_while_connecting_ends_the_command(tmp_path: Path, silent_peer: SilentPeer,
                                                    signum: int, status: int) -> None:
    """Row "--robot-ip of a peer that accepts TCP but never answers: ... Ctrl-C is ignored
    (only SIGTERM ends it)": while the handshake waits (a long timeout), Ctrl-C ends the
    command with 130 and SIGTERM with 143, promptly."""
    proc = _start_wipe(tmp_path, "--backend", "franka", "--robot-ip", silent_peer.host,
                       config="[run]\nconnect_timeout_s = 60.0\n")
    try:
        assert silent_peer.accepted.wait(60.0), "qpwipe wipe never connected"
        time.sleep(0.2)
        sent = time.monotonic()
        proc.send_signal(signum)
        code, _, err = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == status, err
    assert time.monotonic() - sent < 10.0
    assert ("interrupted" if signum == signal.SIGINT else "terminated") in err


@pytest.mark.slow
def test_the_connect_timeout_refuses_the_run_with_the_reason(tmp_path: Path,
                                                            silent_peer: SilentPeer) -> None:
    proc = _start_wipe(tmp_path, "--backend", "franka", "--robot-ip", silent_peer.host,
                       config="[run]\nconnect_timeout_s = 0.5\n")
    code, _, err = _finish(proc, timeout=60.0)
    assert code == 2, err  # refused before anything moved
    assert "did not answer libfranka's Connect request within 0.5 s" in err


@pytest.mark.slow
@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_during_the_run_is_its_own_exit_status(tmp_path: Path, signum: int,
                                                       status: int) -> None:
    """Row "Ctrl-C during qpwipe wipe: exit status 1, the same as a task fault": the loop
    stops the arm with the hold, the files of what ran are written, and the status is 130
    (SIGINT) or 143 (SIGTERM)."""
    import json

    proc = _start_wipe(tmp_path, "--realtime")
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60.0
        for line in proc.stdout:
            if "phase APPROACH" in line or time.monotonic() > deadline:
                break
        time.sleep(0.5)
        proc.send_signal(signum)
        code, _, err = _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert code == status, err
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert metrics["interrupted"] == f"stopped by signal {int(signum)}"
    assert not metrics["completed"] and metrics["cycles"] > 100


@pytest.mark.slow
def test_ctrl_c_while_waiting_for_a_state(tmp_path: Path) -> None:
    """Ctrl-C while pylibfranka waits for a state that does not come (the stub frozen with
    SIGSTOP mid-motion): pylibfranka holds the GIL until its 1 s UDP timeout, then the run
    ends with 130, the signal's status, not the robot error's 1."""
    import os

    from qpwipe.apps.stub_process import StubProcess

    with StubProcess(StubConfig(plant="pinocchio", lost_command_limit=200)) as stub:
        proc = _start_wipe(tmp_path, "--backend", "franka", "--robot-ip", stub.host,
                           config="[run]\nmax_duration_s = 20.0\n")
        try:
            assert proc.stdout is not None
            deadline = time.monotonic() + 60.0
            for line in proc.stdout:
                if "phase APPROACH" in line or time.monotonic() > deadline:
                    break
            time.sleep(0.3)
            os.kill(stub.pid, signal.SIGSTOP)
            try:
                time.sleep(0.2)
                sent = time.monotonic()
                proc.send_signal(signal.SIGINT)
                code, _, err = _finish(proc)
                took = time.monotonic() - sent
            finally:
                os.kill(stub.pid, signal.SIGCONT)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert code == 130, err
    assert took < 10.0
    assert "UDP receive: Timeout" in err
