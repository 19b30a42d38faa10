"""A Franka arm (or the robot stub) driven through pylibfranka's torque control.

The robot paces the loop: :meth:`FrankaBackend.read` blocks in pylibfranka's ``readOnce()``
until the robot's next state (every 1 ms), and :meth:`FrankaBackend.write` answers it with
``writeOnce(Torques)``. The robot adds its own gravity compensation, so the backend sends
``TorqueCommand.tau_without_gravity`` (the controller model's gravity already subtracted).

A torque motion (``start_torque_control()``) starts lazily on the first :meth:`read`; once it
runs, the robot expects one command per state: more than 20 missing in a row stop it with
``communication_constraints_violation``, surfaced here as
:class:`~qpwipe.errors.CommunicationError`. Every other libfranka error is a
:class:`~qpwipe.errors.BackendError`; both name the cycle (count of reads) they happened at.
After a reflex, :meth:`FrankaBackend.recover` runs libfranka's automatic error recovery and the
next :meth:`read` starts a new motion.

Connecting: pylibfranka's ``Robot()`` blocks in C++ with the GIL held and never times out on a
peer that accepts TCP and stays silent, so the backend first checks the handshake in Python
with socket timeouts (:func:`~qpwipe.backends.franka.connection.probe_robot`,
``connect_timeout_s``), and while pylibfranka then blocks before a motion a Ctrl-C ends the
process (:func:`~qpwipe.backends.franka.connection.default_sigint_while`).

Before anything moves the backend checks that the robot is the one it was told (the model's
robot, the FR3 by default): on connecting, the robot's own dynamics model against qpwipe's
(:mod:`qpwipe.backends.franka.model_check`), and, on connecting and before each motion, its
configuration against the model's joint position limits.

What was lost is counted: :attr:`FrankaBackend.missed_states` (states never answered, from
``readOnce``'s durations) and the robot's own ``control_command_success_rate`` over every
motion state but a motion's first (:attr:`FrankaBackend.success_rate_min`,
:attr:`FrankaBackend.success_rate_mean`).

pylibfranka is imported when a backend is built (``pip install qpwipe[franka]``).
"""

from __future__ import annotations

import logging
from types import ModuleType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from qpwipe.backends.base import Backend, TorqueConvention
from qpwipe.backends.franka.connection import default_sigint_while, probe_robot
from qpwipe.backends.franka.model_check import (
    ModelCheck,
    check_inside_limits,
    check_robot_model,
    require_robot_model,
)
from qpwipe.errors import (
    BackendError,
    CommunicationError,
    QpwipeError,
    QpwipeValueError,
    TorqueLimitError,
)
from qpwipe.robot.limits import JointLimits
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import N_JOINTS, RobotState, TorqueCommand

LOGGER = logging.getLogger(__name__)

Realtime = Literal["ignore", "enforce"]


def import_pylibfranka() -> ModuleType:
    """Import pylibfranka, or raise :class:`~qpwipe.errors.BackendError` saying how to install
    it."""
    try:
        import pylibfranka
    except ImportError as exc:
        raise BackendError(
            "FrankaBackend needs pylibfranka (libfranka's Python bindings), which is not "
            f"importable ({exc}); install it with `pip install qpwipe[franka]`"
        ) from exc
    return pylibfranka


class FrankaBackend(Backend):
    """Torque control of a Franka arm through pylibfranka.

    Args:
        robot_ip: Address of the robot (or of a robot stub; libfranka connects to its TCP
            port 1337).
        realtime: ``"enforce"`` makes libfranka require a real-time kernel and scheduling
            (``RealtimeConfig.kEnforce``); ``"ignore"`` runs anywhere (``kIgnore``).
        model: The controller's robot model: the robot the arm must be (its dynamics model is
            compared with the robot's own on connecting), and the joint limits the arm must be
            inside before a motion starts and that :meth:`write` checks (the FR3 with the
            default pad, ``RobotModel()``, when omitted).
        check_limits: Refuse (raise :class:`~qpwipe.errors.QpwipeValueError`, nothing sent;
            :class:`~qpwipe.errors.TorqueLimitError` for a torque beyond ``tau_max``)
            a torque beyond ``tau_max`` or changing faster than ``dtau_max`` between cycles:
            the robot would stop with ``tau_J_range_violation`` /
            ``controller_torque_discontinuity`` (pylibfranka's ``writeOnce`` neither limits
            nor filters). The first command of a motion is compared with zero.
        reset_tolerance_rad: :meth:`reset` accepts a requested ``q`` within this distance
            [rad] (largest joint difference) of the measured one.
        check_model: Compare the robot's own dynamics model (``Robot.load_model()``) with the
            model's robot on connecting and refuse (:class:`~qpwipe.errors.BackendError`) a
            robot that is another one. Turn it off only for a robot whose model qpwipe does not
            know and whose dynamics you have checked otherwise.
        connect_timeout_s: The handshake check before pylibfranka connects must complete
            within this time [s] (:func:`~qpwipe.backends.franka.connection.probe_robot`).
        probe: Check the handshake first (True); False hands the address to pylibfranka
            directly, which then blocks for ever on a silent peer.

    Raises:
        BackendError: the robot cannot be reached (no answer to libfranka's handshake within
            ``connect_timeout_s``), is not the model's robot, or reports a configuration
            outside the model's joint position limits.

    Attributes:
        torque_convention: ``WITHOUT_GRAVITY``: the robot adds ``g(q)`` itself.
        paces_itself: True: :meth:`read` blocks until the robot's next state.
        period_s: 1 ms.
    """

    torque_convention = TorqueConvention.WITHOUT_GRAVITY
    paces_itself = True
    period_s = 1e-3

    def __init__(
        self,
        robot_ip: str,
        realtime: Realtime = "ignore",
        model: RobotModel | None = None,
        check_limits: bool = True,
        reset_tolerance_rad: float = 0.05,
        check_model: bool = True,
        connect_timeout_s: float = 3.0,
        probe: bool = True,
    ) -> None:
        if realtime not in ("ignore", "enforce"):
            raise QpwipeValueError(f"realtime must be 'ignore' or 'enforce', got {realtime!r}")
        if not reset_tolerance_rad > 0.0:
            raise QpwipeValueError(f"reset_tolerance_rad must be > 0, got {reset_tolerance_rad}")
        if not (isinstance(connect_timeout_s, int | float) and connect_timeout_s > 0.0
                and np.isfinite(connect_timeout_s)):
            raise QpwipeValueError(f"connect_timeout_s must be > 0 [s], got {connect_timeout_s!r}")
        self._franka = import_pylibfranka()
        self.robot_ip = robot_ip
        self.realtime: Realtime = realtime
        self.model = model if model is not None else RobotModel()
        self.limits: JointLimits = self.model.limits
        self.model_check: ModelCheck | None = None
        self.check_limits = bool(check_limits)
        self.reset_tolerance_rad = float(reset_tolerance_rad)
        self._tau_J = np.zeros(N_JOINTS)  # the state's tau_J, kept typed as an array
        self._state = RobotState(tau_J=self._tau_J)
        self._control: Any = None
        self._robot: Any = None
        self._closed = False
        self._cycle = 0
        self._motion_reads = 0
        self._missed = 0
        self._last_tau = np.zeros(N_JOINTS)
        self._dtau_step = np.asarray(self.limits.dtau_max, dtype=float) * self.period_s
        self._last_franka_state: Any = None
        self._rate_min = 1.0
        self._rate_sum = 0.0
        self._rate_count = 0
        self.connect_timeout_s = float(connect_timeout_s)
        config = self._franka.RealtimeConfig
        realtime_config = config.kEnforce if realtime == "enforce" else config.kIgnore
        if probe:
            probe_robot(robot_ip, self.connect_timeout_s)
        try:
            with default_sigint_while("pylibfranka connects"):
                self._robot = self._franka.Robot(robot_ip, realtime_config)
        except Exception as exc:
            hint = ""
            if isinstance(exc, self._franka.RealtimeException):
                hint = " (realtime='enforce' needs a real-time kernel; use realtime='ignore')"
            raise BackendError(
                f"cannot connect to the Franka robot at {robot_ip}: {exc}{hint}"
            ) from exc
        self._check_robot(check_model)

    # ---------------------------------------------------------------- information

    @property
    def cycle(self) -> int:
        """Number of states read so far (the index reported in errors)."""
        return self._cycle

    @property
    def missed_states(self) -> int:
        """States the robot sent that this backend never read (late reads), over all motions."""
        return self._missed

    @property
    def success_rate_min(self) -> float | None:
        """The lowest ``control_command_success_rate`` the robot reported (the share of the
        last 100 commands it received in time, in [0, 1]) over every motion state but a
        motion's first; None before any."""
        return self._rate_min if self._rate_count else None

    @property
    def success_rate_mean(self) -> float | None:
        """The mean of the robot's ``control_command_success_rate`` over the same states as
        :attr:`success_rate_min`; None before any."""
        return self._rate_sum / self._rate_count if self._rate_count else None

    @property
    def success_rate_samples(self) -> int:
        """How many states :attr:`success_rate_mean` averages."""
        return self._rate_count

    @property
    def motion_running(self) -> bool:
        """True while a torque motion started by :meth:`read` runs."""
        return self._control is not None

    @property
    def robot(self) -> Any:
        """The underlying ``pylibfranka.Robot`` (for setters such as ``set_collision_behavior``
        while no motion runs)."""
        self._check_open()
        return self._robot

    @property
    def last_franka_state(self) -> Any:
        """The last ``pylibfranka.RobotState`` read (all of libfranka's fields), or None."""
        return self._last_franka_state

    # ---------------------------------------------------------------- Backend

    def read(self) -> RobotState:
        """Block until the robot's next state and return it (the backend's ``RobotState``,
        overwritten next call): ``t`` = robot time [s], ``q`` [rad], ``dq`` [rad/s],
        ``f_ext`` = ``O_F_ext_hat_K`` (base frame, at the stiffness frame, [N, N m], Franka's
        sign), ``tau_J`` measured joint torques [N m]. Starts the torque motion on the first
        call.

        Raises:
            CommunicationError: the robot stopped the motion because commands did not arrive
                in time.
            BackendError: any other failure (reflex, lost connection, ...).
        """
        self._check_open()
        if self._control is None:
            self._start_motion()
        try:
            franka_state, duration = self._control.readOnce()
        except Exception as exc:
            raise self._motion_error(exc, "reading the robot state") from exc
        self._cycle += 1
        self._motion_reads += 1
        self._copy_state(franka_state)
        if self._motion_reads > 1:
            elapsed_ms = round(duration.to_sec() * 1000.0)
            if elapsed_ms > 1:
                self._missed += elapsed_ms - 1
            # the first state of a motion reports the rate before any command of it
            rate = float(franka_state.control_command_success_rate)
            self._rate_sum += rate
            self._rate_count += 1
            if rate < self._rate_min:
                self._rate_min = rate
        return self._state

    def write(self, command: TorqueCommand) -> None:
        """Send ``command.tau_without_gravity`` [N m] as the answer to the last state read.

        Raises:
            QpwipeValueError: non-finite torque, or (``check_limits``) beyond the robot's
                torque or torque-rate limits; nothing is sent.
            BackendError / CommunicationError: libfranka refused or the motion had stopped.
        """
        self._check_open()
        if self._control is None:
            raise BackendError(
                f"FrankaBackend.write at cycle {self._cycle}: no motion is running; call read() "
                "first (it starts torque control and returns the state to answer)"
            )
        tau = np.asarray(command.tau_without_gravity, dtype=float)
        if tau.shape != (N_JOINTS,) or not np.all(np.isfinite(tau)):
            raise QpwipeValueError(
                f"FrankaBackend.write at cycle {self._cycle}: tau_without_gravity must be 7 "
                f"finite torques [N m], got {tau.tolist()}"
            )
        if self.check_limits:
            self._check_torque(tau)
        torques = self._franka.Torques(tau.tolist())
        try:
            self._control.writeOnce(torques)
        except Exception as exc:
            raise self._motion_error(exc, "sending the torque command") from exc
        np.copyto(self._last_tau, tau)

    def finish(self) -> None:
        """End the running motion: the last torque again with ``motion_finished = True``;
        libfranka repeats it on each new state until the robot reports the motion over and
        confirms it (a few ms). Fine after a :meth:`read` or after a :meth:`write` (the first
        copy then answers an already answered state and is ignored by the robot). Does nothing
        when no motion runs."""
        if self._control is None:
            return
        final = self._franka.Torques(self._last_tau.tolist())
        final.motion_finished = True
        try:
            self._control.writeOnce(final)
        except Exception as exc:
            raise self._motion_error(exc, "finishing the motion") from exc
        self._control = None

    def reset(self, q: NDArray[np.float64] | None = None) -> RobotState:
        """Return the current state; a real arm cannot be moved here.

        Without a running motion the state comes from ``Robot.read_once()`` and no motion is
        started (the first :meth:`read` starts it, so the control loop can begin without the
        robot counting missed commands); during a motion it is the next state (like
        :meth:`read`).

        Raises:
            QpwipeValueError: ``q`` is given and farther than ``reset_tolerance_rad`` from the
                measured configuration (moving to a start configuration is the controller's
                job).
        """
        self._check_open()
        state = self.read() if self._control is not None else self._read_once()
        if q is not None:
            target = np.asarray(q, dtype=float)
            if target.shape != (N_JOINTS,) or not np.all(np.isfinite(target)):
                raise QpwipeValueError(f"reset: q must be 7 finite joint positions [rad], got {q}")
            distance = np.abs(target - state.q)
            if float(distance.max()) > self.reset_tolerance_rad:
                joint = int(np.argmax(distance))
                raise QpwipeValueError(
                    f"reset: the real robot cannot be teleported to q={target.round(4).tolist()}: "
                    f"joint {joint + 1} is {distance[joint]:.3f} rad away from the measured "
                    f"q={state.q.round(4).tolist()} (tolerance {self.reset_tolerance_rad} rad); "
                    "move the arm to the start configuration with a controller first"
                )
        return state

    def peek(self) -> RobotState | None:
        """The robot's current state without starting a motion (``Robot.read_once()``); None
        during a motion, whose states only :meth:`read` may take (one per command).

        Raises:
            BackendError: the state cannot be read.
        """
        self._check_open()
        return None if self._control is not None else self._read_once()

    def _read_once(self) -> RobotState:
        try:
            with default_sigint_while("pylibfranka waits for a state"):
                franka_state = self._robot.read_once()
        except Exception as exc:
            raise BackendError(
                f"Franka robot {self.robot_ip}: cannot read the state: {exc}"
            ) from exc
        self._copy_state(franka_state)
        return self._state

    def recover(self) -> None:
        """Run libfranka's automatic error recovery (clears a reflex such as
        communication_constraints_violation); the next :meth:`read` starts a new motion."""
        self._check_open()
        self._control = None
        try:
            self._robot.automatic_error_recovery()
        except Exception as exc:
            raise BackendError(
                f"Franka robot {self.robot_ip}: automatic error recovery failed: {exc}"
            ) from exc

    def close(self) -> None:
        """Finish a running motion and disconnect; safe to call twice."""
        if self._closed:
            return
        self._closed = True
        try:
            if self._control is not None:
                self.finish()
        except QpwipeError as exc:
            LOGGER.warning("FrankaBackend.close: the motion did not finish cleanly: %s", exc)
        finally:
            self._control = None
            self._robot = None

    # ---------------------------------------------------------------- internals

    def _check_open(self) -> None:
        if self._closed:
            raise BackendError(f"FrankaBackend({self.robot_ip!r}) is closed")

    def _check_robot(self, check_model: bool) -> None:
        """The robot is the model's and inside its limits, or raise (and disconnect)."""
        try:
            state = self._read_once()
            if check_model:
                try:
                    franka_model = self._robot.load_model()
                except Exception as exc:
                    raise BackendError(
                        f"Franka robot {self.robot_ip}: cannot load its dynamics model to check "
                        f"that it is a {self.model.name!r}: {exc}"
                    ) from exc
                self.model_check = check_robot_model(
                    self.model, self._last_franka_state, franka_model
                )
                del franka_model  # it holds the connection open; a refusal must not keep it
                require_robot_model(self.model_check, self.robot_ip)
            check_inside_limits(self.limits, state.q, self.robot_ip)
        except BaseException:
            self._closed = True
            self._robot = None
            raise

    def _start_motion(self) -> None:
        check_inside_limits(self.limits, self._read_once().q, self.robot_ip)
        try:
            self._control = self._robot.start_torque_control()
        except Exception as exc:
            raise BackendError(
                f"Franka robot {self.robot_ip}: cannot start torque control at cycle "
                f"{self._cycle}: {exc} (after a reflex, call recover() first)"
            ) from exc
        self._motion_reads = 0
        self._last_tau[:] = 0.0

    def _check_torque(self, tau: NDArray[np.float64]) -> None:
        over = np.abs(tau) > self.limits.tau_max
        if over.any():
            j = int(np.argmax(over))
            raise TorqueLimitError(
                f"FrankaBackend.write at cycle {self._cycle}: joint {j + 1}: |tau[{j}]| = "
                f"{abs(tau[j]):.3f} N m exceeds tau_max = {self.limits.tau_max[j]:.3f} N m (the "
                "robot would stop with tau_J_range_violation); nothing sent"
            )
        step = np.abs(tau - self._last_tau)
        if np.any(step > self._dtau_step * (1 + 1e-9)):
            j = int(np.argmax(step - self._dtau_step))
            raise QpwipeValueError(
                f"FrankaBackend.write at cycle {self._cycle}: tau[{j}] changes by "
                f"{step[j]:.3f} N m in one cycle, above dtau_max * 1 ms = "
                f"{self._dtau_step[j]:.3f} N m (the robot would stop with "
                "controller_torque_discontinuity); nothing sent"
            )

    def _copy_state(self, franka_state: Any) -> None:
        self._last_franka_state = franka_state
        state = self._state
        state.t = float(franka_state.time.to_sec())
        state.q[:] = franka_state.q
        state.dq[:] = franka_state.dq
        state.f_ext[:] = franka_state.O_F_ext_hat_K
        self._tau_J[:] = franka_state.tau_J

    def _motion_error(self, exc: Exception, during: str) -> BackendError:
        """Translate a libfranka exception; the motion is over either way."""
        self._control = None  # libfranka's active control is unusable after an exception
        text = " ".join(str(exc).split())
        where = (
            f"Franka robot {self.robot_ip}: motion stopped at cycle {self._cycle} "
            f"(states read so far) while {during}"
        )
        if isinstance(exc, (ValueError, TypeError)):
            return BackendError(f"{where}: libfranka refused the input: {text}")
        if "communication_constraints_violation" in text:
            return CommunicationError(
                f"{where}: torque commands did not reach the robot in time "
                f"(communication_constraints_violation: too many 1 ms cycles without a command); "
                f"call recover() before the next motion. libfranka: {text}"
            )
        if "reflex" in text:
            return BackendError(
                f"{where}: the robot stopped with a reflex; call recover() "
                f"before the next motion. libfranka: {text}"
            )
        return BackendError(f"{where}: {type(exc).__name__}: {text}")


__all__ = ["FrankaBackend", "Realtime", "import_pylibfranka"]
