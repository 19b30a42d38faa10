"""Guards: conditions a behaviour checks on every cycle before it moves, each a
:class:`~qpwipe.behaviours.base.Guard` whose ``check(state)`` returns a fault reason or None.

* :class:`LimitGuard`: a joint beyond its position or velocity limit.
* :class:`VelocityGuard`: a joint's velocity within a margin of its limit.
* :class:`ForceLimitGuard`: a measured pressing force above the controller's ``max_force_n``.
* :class:`TrackingGuard`: the tool farther from its reference than a bound.
* :class:`MissingForceGuard`: the reference pushed past the told board and past the pad
  while no force is measured (a broken force reading, or an obstacle the reading misses).

:func:`task_guards` builds the set a contact task runs, from its
:class:`~qpwipe.behaviours.config.WipingConfig` (the ``guard_*`` keys of a scenario's
``[task]``) and its sink (the controller's ``max_force_n``, the reference and the tracking
error).

Each check is a few float operations: on the state's arrays, one compiled call (numba's
dispatch is most of its cost); on the sink's arrays, which the controller writes in place,
Python floats read through memoryviews made once. Nothing is allocated but the floats, and
the reason string only on the cycle that faults. A reason names the guard, the value
and the bound. The tracking error the guards read is the sink's, of the last step: the state
of the previous cycle against the reference of that cycle (1 ms old), zero before the first
step. Base frame, m, s, N, rad.
"""

from __future__ import annotations

import math

import numpy as np

from qpwipe._compiled import R1, F, I, compiled
from qpwipe.behaviours.base import Guard
from qpwipe.behaviours.board import Board
from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.sinks import ReferenceSink
from qpwipe.robot.limits import JointLimits
from qpwipe.robot.state import RobotState
from qpwipe.robot.state_check import LIMIT_POSITION, LIMIT_VELOCITY, limit_breach

__all__ = [
    "ForceLimitGuard", "LimitGuard", "MissingForceGuard", "TrackingGuard", "VelocityGuard",
    "task_guards",
]


@compiled(F(R1, R1))
def pressing_force_n(f_ext: np.ndarray, normal: np.ndarray) -> float:  # pragma: no cover
    """The force [N] with which the tool presses along ``-normal``: ``-normal . f_ext[:3]``
    (``f_ext`` the measured wrench, base frame, robot-on-environment sign); NaN for arrays
    too short (the controller's state check names a bad ``f_ext``)."""
    if f_ext.shape[0] < 3 or normal.shape[0] < 3:
        return math.nan
    return -(normal[0] * f_ext[0] + normal[1] * f_ext[1] + normal[2] * f_ext[2])


@compiled(I(R1, R1))
def velocity_beyond(dq: np.ndarray, bound: np.ndarray) -> int:  # pragma: no cover - compiled
    """The index of the first joint with ``|dq| > bound`` [rad/s], or -1 (also for a ``dq``
    not of the bound's size: the controller's state check names that)."""
    if dq.shape[0] != bound.shape[0]:
        return -1
    for i in range(dq.shape[0]):
        if abs(dq[i]) > bound[i]:
            return i
    return -1


class LimitGuard:
    """A joint beyond its position or velocity limit (``limits``) is a fault.

    A state the compiled check cannot read (wrong dtype or shape) passes here: the
    controller's state check rejects it, naming the field.
    """

    def __init__(self, limits: JointLimits) -> None:
        self.limits = limits

    def check(self, state: RobotState) -> str | None:
        lim = self.limits
        try:
            code = limit_breach(state.q, state.dq, lim.q_min, lim.q_max, lim.dq_max)
        except TypeError:
            return None
        if code == LIMIT_POSITION:
            j = int(np.argmax(np.maximum(state.q - lim.q_max, lim.q_min - state.q)))
            return f"limit breach: joint {j + 1} position {state.q[j]:.4f} rad beyond its limit"
        if code == LIMIT_VELOCITY:
            j = int(np.argmax(np.abs(state.dq) - lim.dq_max))
            return (f"limit breach: joint {j + 1} velocity {state.dq[j]:.4f} rad/s beyond its "
                    "limit")
        return None


class VelocityGuard:
    """A joint faster than ``(1 - margin)`` times its velocity limit is a fault.

    The QP keeps ``|dq|`` within ``(1 - velocity_margin) dq_max`` (0.95 by default) on its
    own; this guard sits between that bound and the limit, where only a controller that has
    lost the arm (or a law without velocity bounds, as the impedance baseline) gets. One cycle
    at the joint acceleration limits (``ddq_max * 1 ms``) changes a joint's velocity by at
    most 0.8 % of its limit (Panda; 0.4 % on the FR3), so a margin of a few percent is not
    jumped over in one cycle. The
    fault comes before the limit; the safe hold after it, rate-limited from the last command,
    releases the QP's braking, so a fast arm can still coast past a limit then
    (``tests/test_guards.py``: 122 % on the FR3's joint 2, 36 ms after the fault).

    Args:
        limits: The joint limits (``dq_max`` [rad/s]).
        margin: Fraction of each limit kept below it, in [0, 1).
    """

    def __init__(self, limits: JointLimits, margin: float) -> None:
        self.limits = limits
        self.margin = float(margin)
        self.bound = np.ascontiguousarray(limits.dq_max * (1.0 - self.margin))
        """The velocity [rad/s] of each joint beyond which the guard faults."""

    def check(self, state: RobotState) -> str | None:
        try:
            j = velocity_beyond(state.dq, self.bound)
        except TypeError:
            return None
        if j < 0:
            return None
        return (f"velocity guard: joint {j + 1} at {state.dq[j]:+.4f} rad/s, beyond "
                f"{self.bound[j]:.4f} rad/s ({100 * (1 - self.margin):.0f} % of its "
                f"{self.limits.dq_max[j]} rad/s limit; task.guard_velocity_margin = "
                f"{self.margin})")


class ForceLimitGuard:
    """A measured pressing force (along ``-normal``, from the state's ``f_ext``) above
    ``max_force_n`` is a fault, in every phase: in contact, the controller never asks for
    more than ``max_force_n`` (the QP's force bound), so more comes from something it does
    not control (a board higher than told met by a position move, a bad threshold)."""

    def __init__(self, normal: np.ndarray, max_force_n: float) -> None:
        self.normal = np.ascontiguousarray(normal, dtype=np.float64)
        self.max_force_n = float(max_force_n)

    def check(self, state: RobotState) -> str | None:
        try:
            force = pressing_force_n(state.f_ext, self.normal)
        except TypeError:
            return None
        if not force > self.max_force_n:  # NaN included: the state check names it
            return None
        return (f"force guard: measured pressing force {force:.1f} N above the controller's "
                f"max_force_n {self.max_force_n:.1f} N")


class TrackingGuard:
    """The tool farther than ``bound_m`` from its position reference is a fault.

    ``error`` is the sink's tracking error ``p_ref - p`` [m] of the last step (its first three
    entries are read): an array the controller writes in place, read here through a
    memoryview made once (three floats, no numpy call).
    """

    def __init__(self, error: np.ndarray, bound_m: float) -> None:
        self.error = error
        self.bound_m = float(bound_m)
        self._error = error.data
        self._bound2 = self.bound_m * self.bound_m

    def check(self, state: RobotState) -> str | None:
        e = self._error
        x, y, z = e[0], e[1], e[2]
        if x * x + y * y + z * z <= self._bound2:
            return None
        return (f"tracking guard: tool position error {math.sqrt(x * x + y * y + z * z) * 1e3:.1f}"
                f" mm beyond the {self.bound_m * 1e3:.1f} mm bound (task.guard_tracking_error_m)")


class MissingForceGuard:
    """A force that does not appear where it must: the position reference more than
    ``depth_m`` past the *told* board and more than ``depth_m`` ahead of the tool along the
    normal (something holds the tool back where the board is said to be) while the measured
    pressing force is below ``force_floor_n``: a broken force reading, or an obstacle the
    reading does not see.

    Both conditions matter. A board lower than told lets the tool follow its reference past
    the told surface (the tool lags it by under 0.1 mm in the default run), so the descent
    goes on looking for it; a board where told, read as no force, stops the tool while its
    reference goes on, so the pressing force grows with the gap until the guard ends it. The
    gap is how far the tool lags its reference, so the force it stands for depends on the
    controller more than on the board: 13.6 N at 0.5 mm in the MuJoCo scene with the QP's
    default gains, 10.1 N on a board 9 times softer (``contact_solref = [0.6, 0.25]``).

    Args:
        reference: The sink's position reference [m] (an array written in place).
        error: The sink's tracking error ``p_ref - p`` [m] of the last step (first three
            entries read).
        board: The board as told to the behaviour (its surface point and normal).
        depth_m: The bound on both depths [m].
        force_floor_n: A pressing force below this counts as none [N] (the contact
            threshold).
    """

    def __init__(self, reference: np.ndarray, error: np.ndarray, board: Board, depth_m: float,
                 force_floor_n: float) -> None:
        self.reference = reference
        self.error = error
        self.depth_m = float(depth_m)
        self.force_floor_n = float(force_floor_n)
        # read per cycle as Python floats: memoryviews of the sink's arrays, made once
        self._reference = reference.data
        self._error = error.data
        self.set_board(board)

    def set_board(self, board: Board) -> None:
        """Measure the depth past ``board`` from now on (a board whose pose was probed, say)."""
        self.surface_point = np.ascontiguousarray(board.point, dtype=np.float64)
        self.normal = np.ascontiguousarray(board.normal, dtype=np.float64)
        self._normal = tuple(float(v) for v in self.normal)
        self._board_offset_m = float(self.surface_point @ self.normal)

    def check(self, state: RobotState) -> str | None:
        # the reference's depth first: above the board (most cycles) it is the only read
        n0, n1, n2 = self._normal
        r = self._reference
        past_board = self._board_offset_m - (n0 * r[0] + n1 * r[1] + n2 * r[2])
        if past_board <= self.depth_m:
            return None
        e = self._error
        past_tool = -(n0 * e[0] + n1 * e[1] + n2 * e[2])
        if past_tool <= self.depth_m:
            return None
        try:
            force = pressing_force_n(state.f_ext, self.normal)
        except TypeError:
            return None
        if not force < self.force_floor_n:  # NaN included: the state check names it
            return None
        depth = min(past_board, past_tool)
        return (f"missing-force guard: the reference is {depth * 1e3:.2f} mm past the told "
                f"board and the tool, beyond the {self.depth_m * 1e3:.2f} mm bound "
                f"(task.guard_missing_force_depth_m), with {force + 0.0:.2f} N measured, below "
                f"the {self.force_floor_n} N contact threshold")


def task_guards(sink: ReferenceSink, board: Board, config: WipingConfig) -> tuple[Guard, ...]:
    """The guards of a contact task on ``board`` (as told) driven through ``sink``, from the
    ``guard_*`` settings of ``config``, in the order they are checked: the joint limits, the
    velocity margin, the force bound (the sink's ``max_force_n``), then, when the sink's
    controller tracks its reference (its ``tracks_reference``: the QP, not the impedance
    baseline, which lags an equilibrium by design), the tracking error and the missing force
    (below ``contact_threshold_n``)."""
    limits = sink.robot.limits
    guards: list[Guard] = [
        LimitGuard(limits),
        VelocityGuard(limits, config.guard_velocity_margin),
        ForceLimitGuard(board.normal, sink.max_force_n),
    ]
    if sink.tracks_reference:
        guards.append(TrackingGuard(sink.tracking_error, config.guard_tracking_error_m))
        guards.append(MissingForceGuard(sink.reference.p, sink.tracking_error, board,
                                        config.guard_missing_force_depth_m,
                                        config.contact_threshold_n))
    return tuple(guards)
