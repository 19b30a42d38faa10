"""The robot stub itself, :class:`RobotStub`: its collaborators wired together and driven by one
1 ms loop thread; and :func:`serve`, which runs one until told to stop.

The collaborators, each with its own state: the TCP
:class:`~qpwipe.backends.franka.stub.session.CommandChannel` (one client's session), the
:class:`~qpwipe.backends.franka.stub.udp.UdpChannel` (states out, commands in), the
:class:`~qpwipe.backends.franka.stub.requests.StubRequests` they serve, the
:class:`~qpwipe.backends.franka.stub.motion.TorqueMotion` state machine, the
:class:`~qpwipe.backends.franka.stub.arm.Arm` (plant and idle hold), the
:class:`~qpwipe.backends.franka.stub.settings.RobotSettings`, the
:class:`~qpwipe.backends.franka.stub.state_encoder.RobotStateEncoder` and the
:class:`~qpwipe.backends.franka.stub.schedule.TickSchedule`.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable
from types import TracebackType

import numpy as np

from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.backends.franka.protocol.enums import COMMAND_PORT, PROTOCOL_VERSION, Command, RobotMode
from qpwipe.backends.franka.protocol.messages import encode_response
from qpwipe.backends.franka.protocol.robot_state import RobotStateMessage
from qpwipe.backends.franka.stub.arm import Arm
from qpwipe.backends.franka.stub.config import StubConfig
from qpwipe.backends.franka.stub.description import end_effector_inertia, franka_urdf
from qpwipe.backends.franka.stub.log import DeferredLog
from qpwipe.backends.franka.stub.motion import TorqueMotion
from qpwipe.backends.franka.stub.plants import PlantFactory, configured_plant_factory
from qpwipe.backends.franka.stub.requests import StubRequests
from qpwipe.backends.franka.stub.schedule import TickSchedule
from qpwipe.backends.franka.stub.session import CommandChannel
from qpwipe.backends.franka.stub.settings import RobotSettings
from qpwipe.backends.franka.stub.state_encoder import RobotStateEncoder
from qpwipe.backends.franka.stub.stats import StubStats
from qpwipe.backends.franka.stub.timing import PERIOD_NS
from qpwipe.backends.franka.stub.udp import UdpChannel
from qpwipe.errors import QpwipeValueError
from qpwipe.robot.model import RobotModel

EXIT_ADDRESS_IN_USE = 3
"""Exit status of :func:`qpwipe.cli.stub.main` when the address is taken (another stub on it)."""


class RobotStub:
    """The robot stub, run by a thread of this process.

    Args:
        host: Address to bind (loopback by default; libfranka connects to port 1337 of the
            address it is given, so parallel stubs use 127.0.0.2, 127.0.0.3, ...).
        port: TCP port (1337 for libfranka; 0 picks a free one for raw-socket clients). The UDP
            socket binds the same number when free.
        plant_factory: Builds the plant (see
            :data:`~qpwipe.backends.franka.stub.plants.PlantFactory`); by default the one
            ``config.plant`` names.
        config: :class:`~qpwipe.backends.franka.stub.config.StubConfig`.
        model: The robot's own model (gravity compensation, kinematics, URDF); a
            :class:`~qpwipe.robot.model.RobotModel` of ``config.robot`` when omitted (a model
            given must be of that robot).

    ``start()`` binds the sockets (raising :class:`OSError`, e.g. ``EADDRINUSE``), builds the
    plant, and starts the 1 ms loop; ``stop()`` ends it and resets a connected client.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = COMMAND_PORT,
        plant_factory: PlantFactory | None = None,
        config: StubConfig | None = None,
        model: RobotModel | None = None,
    ) -> None:
        self.config = config if config is not None else StubConfig()
        self.host = host
        self.port = int(port)
        self._plant_factory = plant_factory
        self.model = model if model is not None else RobotModel(robot=self.config.robot)
        if self.model.name != self.config.robot:
            raise QpwipeValueError(
                f"RobotStub: the model is a {self.model.name!r} but config.robot is "
                f"{self.config.robot!r}"
            )
        self.urdf = franka_urdf(self.model)
        self.ee = end_effector_inertia(self.model, self.urdf)
        self.stats = StubStats()
        self._log = DeferredLog()
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._ready = threading.Event()
        self._failure: BaseException | None = None

        self._settings = RobotSettings(self.model.pad.offset_m)
        self._arm = Arm(self.model, self.stats)
        self._motion = TorqueMotion(
            self.config.lost_command_limit, self.model.limits, self._arm, self.stats, self._log
        )
        requests = StubRequests(
            self._motion, self._settings, self.urdf.encode(), self.stats, self._log
        )
        self._tcp = CommandChannel(self.config, self.stats, self._log, requests)
        self._udp = UdpChannel(self.stats, self._log)
        self._encoder = RobotStateEncoder(self.model, self.ee, self.config.force_reading)
        self._schedule = TickSchedule(
            self.config.spin_us, self.config.sleep_chunk_us, self.stats, self._log
        )
        self._message_id = 0
        self._prepared = False

    # ---------------------------------------------------------------- public API

    @property
    def plant(self) -> Backend:
        """The plant (built by :meth:`start`); do not step it while the stub runs."""
        plant = self._arm.plant
        if plant is None:
            raise RuntimeError("RobotStub.plant: call start() first")
        return plant

    @property
    def tcp_address(self) -> tuple[str, int]:
        """``(host, port)`` of the TCP command channel (after :meth:`start`)."""
        address = self._tcp.address
        if address is None:
            raise RuntimeError("RobotStub.tcp_address: call start() first")
        return address

    @property
    def udp_address(self) -> tuple[str, int]:
        """``(host, port)`` the RobotStates are sent from (after :meth:`start`)."""
        address = self._udp.address
        if address is None:
            raise RuntimeError("RobotStub.udp_address: call start() first")
        return address

    @property
    def robot_mode(self) -> RobotMode:
        """The robot mode reported in the states."""
        return self._motion.mode

    @property
    def at_rest(self) -> bool:
        """True when no motion runs and the arm has settled (the plant is frozen)."""
        return not self._motion.moving and not self._arm.settling

    @property
    def running(self) -> bool:
        """True while the loop thread runs."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def failure(self) -> BaseException | None:
        """The exception that stopped the loop thread, if one did."""
        return self._failure

    def current_errors(self) -> list[str]:
        """Names of the error flags currently set."""
        return self._motion.error_names()

    def last_state(self) -> RobotStateMessage | None:
        """A decoded copy of the last RobotState sent (None before the first)."""
        data = self._udp.last_state
        return None if data is None else RobotStateMessage.decode(data)

    def start(self) -> RobotStub:
        """Bind, build the plant and start the loop thread; returns ``self``."""
        if self._thread is not None:
            raise RuntimeError("RobotStub.start: already started")
        self._bind()
        try:
            factory = self._plant_factory or configured_plant_factory(self.config)
            plant = factory(self.model)
            if plant.torque_convention is not TorqueConvention.TOTAL:
                raise QpwipeValueError(
                    f"stub plant {type(plant).__name__} must use TorqueConvention.TOTAL "
                    "(the stub adds gravity itself)"
                )
            q0 = self.model.q_home if self.config.q_start is None else self.config.q_start
            self._arm.attach(plant, np.array(q0, dtype=float))  # holding the arm: tau_J = g(q)
            self._encoder.reset(self._arm)
        except BaseException:
            self._close_sockets()
            raise
        self._stop.clear()
        self._log.start()
        self._thread = threading.Thread(target=self._run, name="qpwipe-stub", daemon=True)
        self._thread.start()
        self._ready.wait(timeout=5.0)
        self._log.log(
            logging.INFO,
            "stub: serving libfranka protocol %d on tcp %s:%d, udp %s:%d (plant %s)",
            PROTOCOL_VERSION,
            *self.tcp_address,
            *self.udp_address,
            type(plant).__name__,
        )
        return self

    def stop(self, timeout: float = 5.0) -> None:
        """Stop the loop, reset a connected client, close the sockets and the plant."""
        thread = self._thread
        if thread is None:
            return
        self._stop.set()
        thread.join(timeout=timeout)
        self._thread = None
        self._close_sockets()
        plant = self._arm.plant
        if plant is not None:
            with contextlib.suppress(Exception):
                plant.close()
        self._log.stop()

    def __enter__(self) -> RobotStub:
        if self._thread is None:
            self.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    # ---------------------------------------------------------------- sockets

    def _bind(self) -> None:
        self._tcp.listen(self.host, self.port)
        tcp_address = self._tcp.address
        try:
            self._udp.bind(self.host, tcp_address[1] if tcp_address is not None else 0)
        except OSError:
            self._tcp.close()
            raise

    def _close_sockets(self) -> None:
        self._tcp.close()
        self._udp.close()

    # ---------------------------------------------------------------- loop

    def _run(self) -> None:
        """The 1 ms loop. Each tick ``k`` (due at ``T_k`` on an absolute schedule):

        1. sleep until ``T_k - spin_us`` (in pieces of ``sleep_chunk_us``), then spin on
           ``perf_counter_ns``, reading commands as they arrive (a ``select`` wait wakes up
           late more often than ``sleep`` here);
        2. *prepare* state ``k`` (serve TCP, apply the command that answered state ``k - 1``
           or reuse the last torque, step the plant, encode) as soon as that command arrives,
           or at ``T_k`` if it has not;
        3. at ``T_k`` send state ``k``, then the TCP responses queued while preparing it (so
           a Move's ``kMotionStarted`` follows the first ``kMove`` state).
        """
        schedule = self._schedule
        schedule.restart()
        self._ready.set()
        try:
            while not self._stop.is_set():
                self._prepared = False
                try:
                    schedule.sleep()
                    while schedule.before_tick():
                        if not self._prepared:
                            self._receive_commands()
                    schedule.begin_tick()
                    self._receive_commands()
                    if not self._prepared:
                        self._prepare()
                    self._udp.send_state(
                        self._encoder.buffer, self._message_id, self._tcp.udp_target
                    )
                    self._tcp.flush()
                except Exception as exc:  # keep serving: drop the client, log, go on
                    self.stats.internal_errors += 1
                    self._log.log(
                        logging.ERROR,
                        "stub: internal error, client dropped: %r",
                        exc,
                        key="internal",
                    )
                    self._tcp.drop_client("internal error")
                    self._motion.halt()
                schedule.advance()
        except BaseException as exc:  # pragma: no cover - last resort
            self._failure = exc
            self._log.log(logging.CRITICAL, "stub: loop died: %r", exc)
        finally:
            self._tcp.reset_client()

    def _receive_commands(self) -> None:
        """Read the UDP socket; prepare the next state early once its command is in."""
        self._udp.receive(self._tcp.udp_target, self._motion.moving)
        if self._udp.has_command and not self._prepared:
            self._prepare()

    def _prepare(self) -> None:
        """Serve TCP, advance the motion by one cycle and encode the next state."""
        self._prepared = True
        self._tcp.service(time.perf_counter_ns())
        # A missing command only counts against the client if the state it answers went out at
        # least half a period before this tick was due; not when the stub is catching up after
        # a stall of its own (then states go out back to back).
        excused = self._schedule.due_ns - self._udp.sent_perf_ns < PERIOD_NS // 2
        self._message_id += 1
        motion = self._motion
        ended = motion.advance(self._udp.take_command(), self._message_id, excused)
        if ended is not None:  # the Move's response
            self._tcp.respond(encode_response(Command.MOVE, motion.motion_id, ended))
        self._encoder.encode(self._message_id, self._arm, motion, self._settings)


def serve(
    host: str = "127.0.0.1",
    port: int = COMMAND_PORT,
    config: StubConfig | None = None,
    plant_factory: PlantFactory | None = None,
    stop_event: threading.Event | None = None,
    on_ready: Callable[[RobotStub], None] | None = None,
) -> StubStats:
    """Run a stub until ``stop_event`` is set (or its loop dies); return its final counters.

    Raises:
        OSError: the address cannot be bound (``errno.EADDRINUSE`` when another stub has it).
    """
    stop = stop_event if stop_event is not None else threading.Event()
    stub = RobotStub(host, port, plant_factory=plant_factory, config=config)
    stub.start()
    try:
        if on_ready is not None:
            on_ready(stub)
        while not stop.wait(0.1):
            if not stub.running:
                break
    finally:
        stub.stop()
    return stub.stats.snapshot()


__all__ = ["EXIT_ADDRESS_IN_USE", "RobotStub", "serve"]
