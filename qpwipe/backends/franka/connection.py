"""Before pylibfranka connects: is a Franka control interface answering at that address?

pylibfranka's ``Robot(address)`` blocks in C++ with the GIL held, and libfranka's TCP receive
has no timeout: a peer that accepts the TCP connection and never answers (a wrong address, a
hung controller, another service on port 1337) blocks the process for ever, and neither a
Python thread nor a signal handler can run meanwhile, so Ctrl-C is ignored (a worker thread
cannot be abandoned either: it keeps the GIL, checked with pylibfranka 0.21.3). So
:func:`probe_robot` does the first steps of libfranka's handshake itself, in Python, every
socket operation with a timeout (a Ctrl-C interrupts its waits): the TCP connection to port
1337, the Connect request with libfranka's protocol version and a UDP port, the Connect
response, then the first robot state on that UDP port. It closes both sockets and pylibfranka
connects afresh, now to a peer known to answer. The robot sees one short session that ends
after Connect, as after a client that stopped at once.

:func:`default_sigint_while` covers what the probe cannot: while pylibfranka blocks before any
motion runs (its own connect, ``read_once``), a Ctrl-C ends the process at once (the default
action of SIGINT, exit status 130) rather than waiting unseen until the call returns; nothing
moves then, so nothing needs stopping.
"""

from __future__ import annotations

import contextlib
import signal
import socket
import threading
import time
from collections.abc import Iterator

from qpwipe.backends.franka.protocol.enums import COMMAND_PORT, PROTOCOL_VERSION, ConnectStatus
from qpwipe.backends.franka.protocol.messages import (
    CONNECT_RESPONSE,
    HEADER,
    HEADER_SIZE,
    encode_connect_request,
)
from qpwipe.errors import BackendError

_CONNECT_COMMAND_ID = 0
_UDP_BUFFER = 4096


def _remaining(deadline: float) -> float:
    return max(deadline - time.monotonic(), 1e-3)


def _receive_exactly(sock: socket.socket, size: int, deadline: float) -> bytes:
    """``size`` bytes from ``sock`` by ``deadline`` (:func:`time.monotonic`); raises
    ``TimeoutError`` when they do not come, ``ConnectionError`` when the peer closes."""
    data = bytearray()
    while len(data) < size:
        if time.monotonic() >= deadline:
            raise TimeoutError
        sock.settimeout(_remaining(deadline))
        chunk = sock.recv(size - len(data))
        if not chunk:
            raise ConnectionError("the peer closed the connection")
        data += chunk
    return bytes(data)


def probe_robot(host: str, timeout_s: float, port: int = COMMAND_PORT) -> None:
    """Check that ``host`` answers libfranka's handshake within ``timeout_s`` [s] in all.

    Raises:
        BackendError: the step that failed, named: no TCP connection, connection refused,
            no answer to Connect (the peer accepted TCP and stayed silent), a refused Connect
            (another protocol version), or no robot state over UDP. Every message starts
            with ``cannot connect to the Franka robot at <host>``.
    """
    where = f"cannot connect to the Franka robot at {host}"
    deadline = time.monotonic() + timeout_s
    try:
        tcp = socket.create_connection((host, port), timeout=timeout_s)
    except TimeoutError:
        raise BackendError(
            f"{where}: no answer to the TCP connection to port {port} within {timeout_s:g} s "
            "([run] connect_timeout_s); is the robot on, FCI enabled in Desk, the address "
            "right and the control PC on Control's LAN port?"
        ) from None
    except ConnectionRefusedError:
        raise BackendError(
            f"{where}: the TCP connection to port {port} was refused: nothing listens there "
            "(FCI not enabled in Desk? the robot stub not started?)"
        ) from None
    except OSError as exc:
        raise BackendError(f"{where}: cannot open the TCP connection to port {port}: {exc}"
                           ) from exc
    udp = socket.socket(tcp.family, socket.SOCK_DGRAM)
    try:
        udp.bind(("", 0))
        udp_port = int(udp.getsockname()[1])
        tcp.settimeout(_remaining(deadline))
        tcp.sendall(encode_connect_request(_CONNECT_COMMAND_ID, udp_port))
        try:
            header = _receive_exactly(tcp, HEADER_SIZE, deadline)
            _, _, size = HEADER.unpack(header)
            payload = _receive_exactly(tcp, max(size - HEADER_SIZE, 0), deadline)
        except TimeoutError:
            raise BackendError(
                f"{where}: the peer accepted the TCP connection on port {port} but did not "
                f"answer libfranka's Connect request within {timeout_s:g} s ([run] "
                "connect_timeout_s): it is not a Franka control interface, or it hangs"
            ) from None
        except ConnectionError as exc:
            raise BackendError(
                f"{where}: the peer ended the connection during libfranka's Connect "
                f"request ({exc}): another client may be connected to it"
            ) from exc
        if len(payload) < CONNECT_RESPONSE.size:
            raise BackendError(f"{where}: a Connect response of {len(payload)} bytes; "
                               "this is not libfranka's protocol")
        status, version = CONNECT_RESPONSE.unpack_from(payload)
        if status != ConnectStatus.SUCCESS:
            raise BackendError(
                f"{where}: the robot refused the Connect (status {status}): it speaks "
                f"libfranka protocol version {version}, this pylibfranka {PROTOCOL_VERSION}; "
                "use the libfranka version that matches the robot's system version"
            )
        try:
            udp.settimeout(_remaining(deadline))
            udp.recvfrom(_UDP_BUFFER)
        except TimeoutError:
            raise BackendError(
                f"{where}: it answered the Connect but sent no robot state to UDP port "
                f"{udp_port} within {timeout_s:g} s: is UDP from the robot blocked (a "
                "firewall on this computer)?"
            ) from None
    except OSError as exc:
        raise BackendError(f"{where}: the handshake failed: {exc}") from exc
    finally:
        udp.close()
        with contextlib.suppress(OSError):
            tcp.close()


@contextlib.contextmanager
def default_sigint_while(what: str) -> Iterator[None]:
    """Give SIGINT its default action (end the process) for the duration, when it has
    Python's (a ``KeyboardInterrupt``) and this is the main thread; otherwise change
    nothing. For calls that block in C++ with the GIL held before anything moves
    (``what`` says which, for the reader)."""
    if (threading.current_thread() is not threading.main_thread()
            or signal.getsignal(signal.SIGINT) is not signal.default_int_handler):
        yield
        return
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


__all__ = ["default_sigint_while", "probe_robot"]
