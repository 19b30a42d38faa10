"""Functional checks of the fixed-rate loop (loose timing bounds: machines are shared and noisy)."""

from __future__ import annotations

import gc
import json
import math
import os
import signal
import threading
import time

import numpy as np
import pytest
from numpy.typing import NDArray

from qpwipe.backends.base import Backend, TorqueConvention, splits_write
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.backends.mujoco.config import SceneConfig
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.errors import BackendError, QpwipeValueError
from qpwipe.realtime.config import LatePolicy, LoopConfig, Pacing
from qpwipe.realtime.hygiene import CPU_AFFINITY, SCHED_FIFO, RealtimeConfig
from qpwipe.realtime.loop import ControlLoop
from qpwipe.realtime.report import LoopReport, StopReason, merge_reports, report_from
from qpwipe.robot.model import RobotModel
from qpwipe.robot.state import RobotState, TorqueCommand

MS = 1_000_000  # ns


class GravityPD:
    """Gravity compensation plus a joint PD towards the start pose (a TorqueController).

    ``slow`` maps a cycle index to seconds to sleep in ``step`` (an artificially slow cycle);
    ``fail_at`` makes ``step`` raise at that cycle index.
    """

    def __init__(
        self,
        model: RobotModel,
        slow: dict[int, float] | None = None,
        fail_at: int | None = None,
    ) -> None:
        self.model = model
        self.command = TorqueCommand()
        self.q_ref = model.q_home.copy()
        self.kp = 50.0
        # 1 N m s/rad on joint 7: a damper held over a 1 ms cycle is stable while kd T / M_jj < 2,
        # and the FR3's bare wrist (M_77 = 0.0019 kg m^2 in a plant without rotor inertia) allows
        # at most 3.8 N m s/rad there (the Panda's, 0.0067 kg m^2, 13).
        self.kd = np.array([5.0, 5.0, 5.0, 5.0, 5.0, 5.0, 1.0])
        self.slow = slow or {}
        self.fail_at = fail_at
        self.steps = 0
        self.holds = 0
        self.calls: list[str] = []

    def step(self, state: RobotState) -> NDArray[np.float64]:
        index = self.steps
        self.steps += 1
        self.calls.append("step")
        if index == self.fail_at:
            raise RuntimeError(f"controller failed at cycle {index}")
        delay = self.slow.get(index)
        if delay:
            time.sleep(delay)
        g = self.model.gravity(state.q)
        self.command.set_total(g + self.kp * (self.q_ref - state.q) - self.kd * state.dq, g)
        self.command.safe = False
        return self.command.tau_total

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        self.holds += 1
        self.calls.append("hold")
        g = self.model.gravity(state.q)
        self.command.set_total(g - self.kd * state.dq, g)
        self.command.safe = True
        return self.command.tau_total


class RecordingSim(PinocchioBackend):
    """The Pinocchio plant, recording what it was sent and whether ``finish`` was called."""

    def __init__(self, model: RobotModel) -> None:
        super().__init__(model, joint_damping=1.0, substeps=1)
        self.writes = 0
        self.last_safe: bool | None = None
        self.last_tau = np.zeros(7)
        self.finished = 0

    def write(self, command: TorqueCommand) -> None:
        super().write(command)
        self.writes += 1
        self.last_safe = command.safe
        np.copyto(self.last_tau, command.tau_total)

    def finish(self) -> None:
        self.finished += 1


class FakeRobot(Backend):
    """A self-paced backend like a robot: a state every 1 ms on its own absolute clock.

    ``read`` sleeps until the next tick; when the caller is late it returns the newest state at
    once and drops the older ones (as libfranka does). It checks the robot's protocol: one write
    per state read. ``fail`` names a method (``"read"`` or ``"write"``) that raises once at cycle
    ``fail_at``.
    """

    torque_convention = TorqueConvention.WITHOUT_GRAVITY
    paces_itself = True

    def __init__(self, fail: str | None = None, fail_at: int = -1) -> None:
        self.period_s = 1e-3
        self._period_ns = 1_000_000
        self._state = RobotState()
        self._origin = time.perf_counter_ns()
        self._tick = -1
        self.reads = 0
        self.writes = 0
        self.unanswered = False
        self.protocol_errors = 0
        self.lost_states = 0
        self.safe_writes: list[int] = []  # tick of each safe command
        self.last_safe: bool | None = None
        self.finished = 0
        self.fail = fail
        self.fail_at = fail_at

    def read(self) -> RobotState:
        if self.fail == "read" and self.reads == self.fail_at:
            self.fail = None
            raise BackendError("fake robot: read timed out")
        if self.unanswered:
            self.protocol_errors += 1
        now = time.perf_counter_ns()
        latest = (now - self._origin) // self._period_ns
        if latest > self._tick:
            self.lost_states += latest - self._tick - 1 if self._tick >= 0 else 0
            self._tick = latest
        else:
            self._tick += 1
            deadline = self._origin + self._tick * self._period_ns
            remaining = deadline - time.perf_counter_ns()
            if remaining > 100_000:
                time.sleep((remaining - 100_000) * 1e-9)
            while time.perf_counter_ns() < deadline:
                pass
        self._state.t = self._tick * self.period_s
        self.reads += 1
        self.unanswered = True
        return self._state

    def write(self, command: TorqueCommand) -> None:
        if self.fail == "write" and self.writes == self.fail_at:
            self.fail = None
            raise BackendError("fake robot: command rejected")
        if not self.unanswered:
            self.protocol_errors += 1
        self.unanswered = False
        self.writes += 1
        self.last_safe = command.safe
        if command.safe:
            self.safe_writes.append(self._tick)

    def reset(self, q: NDArray[np.float64] | None = None) -> RobotState:
        return self._state

    def finish(self) -> None:
        self.finished += 1

    def close(self) -> None:
        pass


class Trivial:
    """A controller that does nothing (for the fake robot)."""

    def __init__(self, fail_at: int | None = None, slow: dict[int, float] | None = None) -> None:
        self.command = TorqueCommand()
        self.steps = 0
        self.calls: list[str] = []
        self.fail_at = fail_at
        self.slow = slow or {}

    def step(self, state: RobotState) -> NDArray[np.float64]:
        index = self.steps
        self.steps += 1
        self.calls.append("step")
        if index == self.fail_at:
            raise RuntimeError("trivial controller failed")
        delay = self.slow.get(index)
        if delay:
            time.sleep(delay)
        self.command.safe = False
        return self.command.tau_total

    def hold(self, state: RobotState) -> NDArray[np.float64]:
        self.calls.append("hold")
        self.command.safe = True
        return self.command.tau_total


@pytest.fixture(scope="module")
def model() -> RobotModel:
    return RobotModel()


@pytest.fixture()
def sim(model: RobotModel) -> RecordingSim:
    return RecordingSim(model)


FREE = LoopConfig(realtime=False)


def assert_consistent(report: LoopReport) -> None:
    """Every array has one entry per recorded cycle and the parts add up to the total."""
    n = report.recorded
    for name in ("start_ns", "read_ns", "compute_ns", "write_ns", "hook_ns", "plant_ns",
                 "total_ns"):
        assert getattr(report, name).shape == (n,), name
    for name in ("work_ns", "period_ns", "lateness_ns", "missed"):
        assert getattr(report, name).shape == (n,), name
    parts = (report.read_ns + report.compute_ns + report.write_ns + report.hook_ns
             + report.plant_ns)
    assert np.all(parts <= report.total_ns)
    assert np.all(report.read_ns >= 0) and np.all(report.hook_ns >= 0)
    assert np.all(report.plant_ns >= 0)
    assert np.all(np.diff(report.start_ns) > 0)
    assert int(report.missed.sum()) <= report.misses
    json.dumps(report.summary(), allow_nan=False)


class SplitRecordingSim(PinocchioBackend):
    """The Pinocchio plant with its write's halves recorded (the loop's split path)."""

    def __init__(self, model: RobotModel) -> None:
        super().__init__(model, joint_damping=1.0, substeps=1)
        self.calls: list[str] = []

    def submit(self, command: TorqueCommand) -> None:
        super().submit(command)
        self.calls.append("submit")

    def advance(self) -> None:
        super().advance()
        self.calls.append("advance")


class OnlyWrite(Backend):
    """A backend that implements only the abstract interface: its write is not split."""

    torque_convention = TorqueConvention.TOTAL
    paces_itself = False

    def read(self) -> RobotState:
        return RobotState()

    def write(self, command: TorqueCommand) -> None:
        pass

    def reset(self, q: NDArray[np.float64] | None = None) -> RobotState:
        return RobotState()

    def close(self) -> None:
        pass


def test_which_backends_split_their_write(model: RobotModel, sim: RecordingSim) -> None:
    with MujocoBackend(SceneConfig(robot_meshes=False)) as mujoco_backend:
        assert splits_write(mujoco_backend)
    assert splits_write(PinocchioBackend(model))
    assert splits_write(SplitRecordingSim(model))
    assert not splits_write(sim)  # overrides write only: its write is what gets called
    assert not splits_write(OnlyWrite())  # Backend's submit is its write

    class CountingWrite:
        """A mixin that records writes."""

        writes = 0

        def write(self, command: TorqueCommand) -> None:
            type(self).writes += 1
            super().write(command)  # type: ignore[misc]

    class Mixed(CountingWrite, PinocchioBackend):
        pass

    # the mixin's write comes first in the MRO but does not define submit: not split
    assert not splits_write(Mixed(model))
    patched = PinocchioBackend(model)
    patched.write = lambda command: None  # type: ignore[method-assign]
    assert not splits_write(patched)  # replaced on the object: that write is called


def test_the_loop_times_a_simulators_step_apart(model: RobotModel) -> None:
    """The split path: submit in the work, then the hook on the state the command answers,
    then the plant's step, once per cycle; the same motion as write would give."""
    sim = SplitRecordingSim(model)
    sim.reset(model.q_home + 0.05)
    hook_times: list[float] = []

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        hook_times.append(state.t)

    report = ControlLoop(GravityPD(model), sim, FREE, on_cycle=on_cycle).run(max_cycles=300)
    assert sim.calls == ["submit", "advance"] * 300 + ["submit", "advance"] * report.hold_cycles
    # the hook of cycle k sees the state at k ms, the one the command of cycle k answers
    np.testing.assert_allclose(hook_times, np.arange(300) * 1e-3, atol=1e-12)
    assert_consistent(report)
    assert np.array_equal(report.work_ns, report.compute_ns + report.write_ns)
    assert np.all(report.plant_ns > 0)
    assert report.plant_timed and report.summary()["plant_timed"] is True
    assert report.summary()["plant_us"]["max"] > 0.0
    # the same motion as a hand-written read, step, write loop
    reference = PinocchioBackend(model, joint_damping=1.0, substeps=1)
    state = reference.reset(model.q_home + 0.05)
    controller = GravityPD(model)
    for _ in range(300):
        controller.step(state)
        reference.write(controller.command)
    np.testing.assert_allclose(sim.read().q, state.q, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(sim.read().dq, state.dq, rtol=0.0, atol=1e-12)


def test_the_pinocchio_plants_halves(model: RobotModel) -> None:
    plant = PinocchioBackend(model)
    state = plant.reset()
    with pytest.raises(BackendError, match="no command submitted"):
        plant.advance()
    command = TorqueCommand()
    command.set_total(model.gravity(state.q), model.gravity(state.q))
    bad = TorqueCommand()
    bad.tau_total[3] = float("nan")
    plant.submit(command)
    with pytest.raises(QpwipeValueError, match="tau_total"):
        plant.submit(bad)  # refused; the good command stays the one taken
    assert state.t == 0.0
    plant.advance()
    assert state.t == pytest.approx(1e-3)
    np.testing.assert_array_equal(state.tau_J, command.tau_total)
    with pytest.raises(BackendError, match="no command submitted"):
        plant.advance()
    plant.submit(command)
    plant.reset()  # drops the command taken
    with pytest.raises(BackendError, match="no command submitted"):
        plant.advance()


class FailingAdvanceSim(SplitRecordingSim):
    """The split plant whose step raises once, at its ``fail_at``-th call."""

    def __init__(self, model: RobotModel, fail_at: int) -> None:
        super().__init__(model)
        self.fail_at = fail_at
        self.advances = 0
        self.finished = 0

    def advance(self) -> None:
        self.advances += 1
        if self.advances == self.fail_at:
            self.calls.append("advance failed")
            raise BackendError("plant step failed")
        super().advance()

    def finish(self) -> None:
        self.finished += 1


@pytest.mark.parametrize("where", ["hook", "should_stop", "advance"])
def test_an_error_after_the_submit_on_the_split_path(model: RobotModel, where: str) -> None:
    """An error after the command was handed over but before the simulator's step (the hook,
    the stop check) or in the step: the hold replaces the pending command and is stepped once,
    then finish; the report says where it stopped."""
    sim = FailingAdvanceSim(model, fail_at=6 if where == "advance" else -1)
    controller = GravityPD(model)

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        if where == "hook" and index == 5:
            raise RuntimeError("hook failed")

    cycles = [0]

    def should_stop() -> bool:
        cycles[0] += 1
        if where == "should_stop" and cycles[0] == 6:
            raise RuntimeError("stop check failed")
        return False

    loop = ControlLoop(controller, sim, FREE, on_cycle=on_cycle)
    with pytest.raises((RuntimeError, BackendError)) as info:
        loop.run(max_cycles=50, should_stop=should_stop)
    report = report_from(info.value)
    assert report is not None and report.exception_cycle == 5 and report.cycles == 5
    failed_step = ["advance failed"] if where == "advance" else []
    # five whole cycles, the sixth's command taken but never stepped, then the hold stepped
    assert sim.calls == ["submit", "advance"] * 5 + ["submit"] + failed_step + [
        "submit", "advance"]
    assert controller.calls[-1] == "hold" and controller.holds == 1
    assert report.hold_cycles == 1 and report.finished and sim.finished == 1
    assert sim.read().t == pytest.approx(6e-3)  # five cycles and the hold: six steps


@pytest.mark.slow
def test_timing_records_add_up(model: RobotModel, sim: RecordingSim) -> None:
    seen = np.full(2000, -1, dtype=np.int64)

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        seen[index] = index
        for _ in range(20):  # some work, so the hook time is visible
            pass

    report = ControlLoop(GravityPD(model), sim, FREE, on_cycle=on_cycle).run(max_cycles=2000)
    assert report.cycles == report.recorded == 2000
    assert report.stop_reason is StopReason.MAX_CYCLES
    assert report.pacing is Pacing.FREE
    assert np.array_equal(seen, np.arange(2000))
    assert_consistent(report)
    assert np.all(report.hook_ns > 0)
    assert report.period_ns[0] == 0 and np.all(report.period_ns[1:] > 0)
    assert np.array_equal(report.work_ns, report.compute_ns + report.write_ns)
    assert report.finished and sim.finished == 1
    assert sim.writes == 2000 and sim.last_safe is False
    assert not report.plant_timed  # RecordingSim overrides write only
    summary = report.summary(skip_first=10)
    for block in ("compute_us", "total_us"):
        assert set(summary[block]) == {"p50", "p90", "p99", "p99.9", "mean", "max"}
        assert 0 < summary[block]["p50"] <= summary[block]["p99"] <= summary[block]["max"]
    assert set(summary["period_us"]) >= {"p50", "p99", "max"}
    assert set(summary["jitter_us"]) == {"std", "max_abs"}
    assert summary["summarised"] == 1990 and summary["stop_reason"] == "max_cycles"
    assert 0.0 <= summary["miss_fraction"] <= 1.0


@pytest.mark.slow
def test_paced_schedule_does_not_drift(model: RobotModel, sim: RecordingSim) -> None:
    """10 000 cycles paced at 1 kHz: the mean period is the nominal one (the only 10 s test)."""
    config = LoopConfig(rate_hz=1000.0, late_policy=LatePolicy.CATCH_UP)
    report = ControlLoop(GravityPD(model), sim, config).run(max_cycles=10_000)
    assert report.cycles == 10_000 and report.pacing is Pacing.SCHEDULE
    assert_consistent(report)
    mean_period_ms = report.elapsed_ns / report.cycles / MS
    assert mean_period_ms == pytest.approx(1.0, rel=0.01)
    assert report.summary()["mean_period_us"] == pytest.approx(1000.0, rel=0.01)
    # never early: each cycle starts at or after its tick of the absolute schedule
    assert np.all(report.start_ns >= np.arange(10_000) * MS)
    assert np.median(report.period_ns[1:]) == pytest.approx(MS, rel=0.05)
    assert report.skipped_ticks == 0


@pytest.mark.slow
@pytest.mark.parametrize("chunk_s", [None, 20e-6, 300e-6])
def test_chunked_sleeps_keep_the_schedule(
    model: RobotModel, sim: RecordingSim, chunk_s: float | None
) -> None:
    """However the wait is slept (one sleep, or pieces of 20 or 300 µs), each cycle starts at
    or after its tick and the mean period is the nominal one."""
    config = LoopConfig(rate_hz=1000.0, sleep_chunk_s=chunk_s)
    report = ControlLoop(GravityPD(model), sim, config).run(max_cycles=2000)
    assert_consistent(report)
    assert np.all(report.start_ns >= np.arange(2000) * MS)
    # 2 % of 2 s: a host stall of up to 40 ms just before the last cycle still passes
    assert report.elapsed_ns / report.cycles / MS == pytest.approx(1.0, rel=0.02)


@pytest.mark.slow
def test_slow_cycles_are_missed(model: RobotModel, sim: RecordingSim) -> None:
    slow = {i: 2e-3 for i in range(50, 400, 100)}
    config = LoopConfig(rate_hz=1000.0)
    report = ControlLoop(GravityPD(model, slow=slow), sim, config).run(max_cycles=400)
    assert_consistent(report)
    assert report.missed[list(slow)].all()
    assert report.misses >= len(slow)
    assert np.all(report.work_ns[list(slow)] > 2 * MS)
    assert np.all(report.lateness_ns[list(slow)] > 0)
    assert report.summary()["misses"] == report.misses


def test_long_slow_stretch_breaks_the_twenty_cycle_rule(
    model: RobotModel, sim: RecordingSim
) -> None:
    slow = {i: 1.5e-3 for i in range(40, 65)}  # 25 consecutive slow cycles
    report = ControlLoop(GravityPD(model, slow=slow), sim, FREE).run(max_cycles=120)
    assert report.missed[40:65].all()
    assert report.longest_miss_run >= 25
    assert report.summary()["longest_miss_run"] >= 20


@pytest.mark.slow
@pytest.mark.parametrize("policy", [LatePolicy.CATCH_UP, LatePolicy.SKIP])
def test_late_policies(model: RobotModel, sim: RecordingSim, policy: LatePolicy) -> None:
    """A 3.2 ms stall at cycle 50: CATCH_UP runs ticks 51-53 late, SKIP drops them."""
    config = LoopConfig(rate_hz=1000.0, late_policy=policy)
    controller = GravityPD(model, slow={50: 3.2e-3})
    report = ControlLoop(controller, sim, config).run(max_cycles=150)
    assert report.cycles == 150
    assert_consistent(report)
    assert report.longest_miss_run >= 3
    ticks = np.arange(150) * MS
    if policy is LatePolicy.CATCH_UP:
        assert report.skipped_ticks == 0
        assert report.late_cycles >= 2  # 51 and 52 start more than 1 ms late
        assert report.missed[51]  # started more than a period after its tick
        assert np.all(report.start_ns >= ticks)  # the absolute schedule is kept
        assert report.start_ns[52] - ticks[52] > MS  # run back to back, without waiting
    else:
        assert report.skipped_ticks >= 3
        assert np.all(report.start_ns[51:] >= ticks[51:] + 3 * MS)  # re-anchored on the grid
        assert report.start_ns[51] - report.start_ns[50] >= 3 * MS
        summary = report.summary()
        assert summary["skipped_ticks"] == report.skipped_ticks
        assert summary["late_policy"] == "skip"


@pytest.mark.slow
def test_duration_and_should_stop(model: RobotModel, sim: RecordingSim) -> None:
    report = ControlLoop(GravityPD(model), sim, LoopConfig()).run(duration_s=0.05)
    assert report.stop_reason is StopReason.DURATION
    assert report.cycles == 50  # ticks 0..49 ms start before the 50 ms limit

    count = [0]

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        count[0] = index + 1

    loop = ControlLoop(GravityPD(model), sim, FREE, on_cycle=on_cycle)
    report = loop.run(max_cycles=1000, should_stop=lambda: count[0] >= 10)
    assert report.stop_reason is StopReason.SHOULD_STOP and report.cycles == 10
    assert report.hold_cycles == 0 and sim.finished == 2

    report = ControlLoop(GravityPD(model), sim, FREE).run(duration_s=0.02)
    assert report.stop_reason is StopReason.DURATION
    assert report.elapsed_ns >= 20 * MS


def test_finish_at_end_can_be_turned_off(model: RobotModel, sim: RecordingSim) -> None:
    config = LoopConfig(realtime=False, finish_at_end=False)
    report = ControlLoop(GravityPD(model), sim, config).run(max_cycles=5)
    assert not report.finished and sim.finished == 0


def test_ring_buffer_keeps_the_latest_cycles(model: RobotModel, sim: RecordingSim) -> None:
    count = [0]

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        count[0] = index + 1

    config = LoopConfig(realtime=False, capacity=100)
    loop = ControlLoop(GravityPD(model), sim, config, on_cycle=on_cycle)
    report = loop.run(should_stop=lambda: count[0] >= 250)
    assert report.cycles == 250 and report.recorded == 100 and report.first_cycle == 150
    assert_consistent(report)
    assert np.all(report.period_ns > 0)  # cycle 0, without a period, was overwritten
    assert report.summary()["recorded"] == 100


@pytest.mark.slow
@pytest.mark.parametrize("chunk_s", [100e-6, None])
def test_self_paced_backend_sets_the_rate(chunk_s: float | None) -> None:
    """With chunked sleeps the loop waits for the robot's next state in short sleeps before
    blocking in read; without, read blocks for the whole wait. Either way the robot's clock
    sets the rate and every state is answered but those a stall made the robot drop."""
    robot = FakeRobot()
    # a 2.5 ms stall at cycle 100: the robot drops the states it produced meanwhile
    controller = Trivial(slow={100: 2.5e-3})
    loop = ControlLoop(controller, robot, LoopConfig(sleep_chunk_s=chunk_s))
    assert loop.pacing is Pacing.BACKEND
    report = loop.run(max_cycles=300)
    assert report.cycles == 300 and robot.protocol_errors == 0
    assert_consistent(report)
    assert np.median(report.period_ns[1:]) == pytest.approx(MS, rel=0.1)
    assert report.period_ns[101] >= 2 * MS
    assert report.missed[100]
    assert report.skipped_ticks == robot.lost_states >= 1
    assert report.longest_miss_run >= 2  # lost states are ticks without a command
    assert np.array_equal(report.lateness_ns, report.work_ns - report.budget_ns)
    assert robot.finished == 1


def _send_after(delay_s: float, signum: int) -> threading.Timer:
    timer = threading.Timer(delay_s, os.kill, args=(os.getpid(), signum))
    timer.daemon = True
    timer.start()
    return timer


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_with_safe_commands(signum: int) -> None:
    robot = FakeRobot()
    controller = Trivial()
    previous = signal.getsignal(signum)
    config = LoopConfig(hold_cycles=3)
    timer = _send_after(0.2, signum)
    try:
        report = ControlLoop(controller, robot, config).run(max_cycles=5000)  # <= 5 s
    except KeyboardInterrupt:  # the handler was not installed: fail, don't abort the session
        pytest.fail("SIGINT escaped the loop")
    finally:
        timer.cancel()
    assert report.stop_reason is StopReason.SIGNAL and report.stop_signal == signum
    assert 0 < report.cycles < 5000
    assert controller.calls[-3:] == ["hold"] * 3 and "hold" not in controller.calls[:-3]
    assert robot.last_safe is True and len(robot.safe_writes) == 3
    assert len(set(robot.safe_writes)) == 3  # one hold command per robot cycle: still paced
    assert robot.finished == 1 and report.finished and robot.protocol_errors == 0
    assert report.hold_cycles == 3
    assert report.recorded == report.cycles
    assert_consistent(report)
    assert signal.getsignal(signum) is previous


def test_sigint_on_the_simulator(model: RobotModel, sim: RecordingSim) -> None:
    controller = GravityPD(model)
    timer = _send_after(0.1, signal.SIGINT)
    try:
        report = ControlLoop(controller, sim, LoopConfig()).run(max_cycles=5000)
    except KeyboardInterrupt:
        pytest.fail("SIGINT escaped the loop")
    finally:
        timer.cancel()
    assert report.stop_reason is StopReason.SIGNAL
    assert controller.calls[-1] == "hold" and controller.holds == 1
    assert sim.last_safe is True and sim.finished == 1
    g = model.gravity(sim.read().q)
    assert np.all(np.isfinite(sim.last_tau)) and np.linalg.norm(sim.last_tau - g) < 5.0


def test_request_stop_from_a_hook(model: RobotModel, sim: RecordingSim) -> None:
    holder: list[ControlLoop] = []

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        if index == 19:
            holder[0].request_stop()

    loop = ControlLoop(GravityPD(model), sim, FREE, on_cycle=on_cycle)
    holder.append(loop)
    report = loop.run(max_cycles=100)
    assert report.stop_reason is StopReason.REQUESTED and report.cycles == 20
    assert report.stop_signal is None and report.hold_cycles == 1 and sim.last_safe is True


def test_controller_error_stops_safely_and_keeps_the_report(
    model: RobotModel, sim: RecordingSim
) -> None:
    gc_enabled, frozen = gc.isenabled(), gc.get_freeze_count()
    sigint_handler = signal.getsignal(signal.SIGINT)
    controller = GravityPD(model, fail_at=30)
    with pytest.raises(RuntimeError, match="cycle 30") as caught:
        ControlLoop(controller, sim, FREE).run(max_cycles=100)
    report = report_from(caught.value)
    assert report is not None and report is caught.value.loop_report  # type: ignore[attr-defined]
    assert report.stop_reason is StopReason.EXCEPTION and report.cycles == 30
    assert report.exception_type == "RuntimeError" and report.exception_cycle == 30
    assert "cycle 30" in (report.exception_message or "")
    assert_consistent(report)
    assert controller.calls[-1] == "hold" and sim.last_safe is True and sim.writes == 31
    assert sim.finished == 1 and report.finished and report.hold_cycles == 1
    assert gc.isenabled() == gc_enabled and gc.get_freeze_count() == frozen
    assert signal.getsignal(signal.SIGINT) is sigint_handler
    assert any("loop_report" in note for note in caught.value.__notes__)


@pytest.mark.parametrize(
    ("where", "fail_at", "hold_sent"),
    [("read", 10, False), ("write", 10, True), ("step", 10, True), ("hook", 10, True)],
)
def test_failures_on_the_robot(where: str, fail_at: int, hold_sent: bool) -> None:
    """Whatever fails, the robot gets at most one command per state and the motion is ended."""
    robot = FakeRobot(fail=where if where in ("read", "write") else None, fail_at=fail_at)
    controller = Trivial(fail_at=fail_at if where == "step" else None)

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        if where == "hook" and index == fail_at:
            raise ValueError("logger buffer full")

    loop = ControlLoop(controller, robot, LoopConfig(), on_cycle=on_cycle)
    with pytest.raises((BackendError, RuntimeError, ValueError)) as caught:
        loop.run(max_cycles=100)
    report = report_from(caught.value)
    assert report is not None and report.stop_reason is StopReason.EXCEPTION
    assert report.cycles == fail_at  # the interrupted cycle is not recorded
    assert robot.finished == 1 and robot.protocol_errors == 0
    assert (controller.calls[-1] == "hold") is hold_sent
    assert robot.last_safe is hold_sent
    assert report.hold_cycles == int(hold_sent)


def test_hygiene_applied_in_the_loop_and_restored(model: RobotModel, sim: RecordingSim) -> None:
    before_affinity = os.sched_getaffinity(0)
    before_policy = os.sched_getscheduler(0)
    inside: dict[str, object] = {}

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        if index == 0:
            inside["gc"] = gc.isenabled()
            inside["frozen"] = gc.get_freeze_count()
            inside["cpus"] = os.sched_getaffinity(0)
            inside["policy"] = os.sched_getscheduler(0)

    cpu = min(before_affinity)
    hygiene = RealtimeConfig(cpus={cpu}, fifo_priority=10)
    config = LoopConfig(realtime=False, hygiene=hygiene)
    report = ControlLoop(GravityPD(model), sim, config, on_cycle=on_cycle).run(max_cycles=50)
    assert inside["gc"] is False and isinstance(inside["frozen"], int) and inside["frozen"] > 0
    status = report.realtime
    if CPU_AFFINITY in status.applied:
        assert inside["cpus"] == {cpu}
    else:
        assert status.refused[CPU_AFFINITY]
    if SCHED_FIFO in status.applied:
        assert inside["policy"] == os.SCHED_FIFO
    else:
        assert status.refused[SCHED_FIFO]
    assert os.sched_getaffinity(0) == before_affinity
    assert os.sched_getscheduler(0) == before_policy
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert not status.restore_errors and not status.active
    assert json.loads(json.dumps(report.summary()))["realtime"]["applied"]


def test_hygiene_restored_when_the_loop_raises(model: RobotModel, sim: RecordingSim) -> None:
    before_affinity = os.sched_getaffinity(0)
    before_policy = os.sched_getscheduler(0)
    hygiene = RealtimeConfig(cpus={min(before_affinity)}, fifo_priority=10)
    config = LoopConfig(realtime=False, hygiene=hygiene)
    with pytest.raises(RuntimeError):
        ControlLoop(GravityPD(model, fail_at=5), sim, config).run(max_cycles=50)
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert os.sched_getaffinity(0) == before_affinity
    assert os.sched_getscheduler(0) == before_policy


def test_hygiene_can_be_switched_off(model: RobotModel, sim: RecordingSim) -> None:
    inside: list[bool] = []

    def on_cycle(index: int, state: RobotState, command: TorqueCommand) -> None:
        if index == 0:
            inside.append(gc.isenabled())

    config = LoopConfig(realtime=False, hygiene=RealtimeConfig.off())
    report = ControlLoop(GravityPD(model), sim, config, on_cycle=on_cycle).run(max_cycles=5)
    assert inside == [True] and not report.realtime.applied


def test_no_signal_handlers_outside_the_main_thread(model: RobotModel, sim: RecordingSim) -> None:
    reports: list[LoopReport] = []
    errors: list[BaseException] = []

    def target() -> None:
        try:
            reports.append(ControlLoop(GravityPD(model), sim, FREE).run(max_cycles=20))
        except BaseException as exc:
            errors.append(exc)

    thread = threading.Thread(target=target)
    thread.start()
    thread.join(timeout=10)
    assert not errors and reports and reports[0].cycles == 20


def test_bad_arguments_are_rejected(model: RobotModel, sim: RecordingSim) -> None:
    for kwargs in (
        {"rate_hz": 0.0},
        {"spin_margin_s": -1e-3},
        {"sleep_chunk_s": 0.0},
        {"sleep_chunk_s": -1e-4},
        {"budget_s": 0.0},
        {"hold_cycles": -1},
        {"capacity": 0},
        {"late_policy": "skip"},
        {"warm_up_steps": -1},
        {"warm_up_steps": 1.5},
        {"late_wake_spin_s": -1.0},
        {"late_wake_spin_s": 0.0},
        {"late_wake_spin_s": float("nan")},
        {"late_wake_spin_max_s": 0.0},
        {"late_wake_spin_s": 3.0, "late_wake_spin_max_s": 2.0},
    ):
        with pytest.raises(QpwipeValueError):
            LoopConfig(**kwargs)
    loop = ControlLoop(GravityPD(model), sim, FREE)
    with pytest.raises(QpwipeValueError, match="max_cycles"):
        loop.run(max_cycles=0)
    with pytest.raises(QpwipeValueError, match="duration_s"):
        loop.run(duration_s=-1.0)
    with pytest.raises(QpwipeValueError, match="step"):
        ControlLoop(object(), sim)  # type: ignore[arg-type]


@pytest.mark.slow
def test_merge_reports_joins_runs(model: RobotModel, sim: RecordingSim) -> None:
    slow = {i: 1.5e-3 for i in range(100, 104)}
    a = ControlLoop(GravityPD(model, slow=slow), sim, FREE).run(max_cycles=300)
    b = ControlLoop(GravityPD(model), sim, FREE).run(max_cycles=200)
    merged = merge_reports([a, b], skip_first=50)
    assert merged.cycles == 500 and merged.recorded == 250 + 150
    assert merged.misses == a.misses + b.misses >= 4
    assert merged.longest_miss_run == max(a.longest_miss_run, b.longest_miss_run) >= 4
    np.testing.assert_array_equal(merged.compute_ns[:250], a.compute_ns[50:])
    np.testing.assert_array_equal(merged.compute_ns[250:], b.compute_ns[50:])
    # starts run on across the runs
    assert np.all(np.diff(merged.start_ns) > 0)
    assert merged.elapsed_ns == a.elapsed_ns + b.elapsed_ns
    assert merged.summary()["summarised"] == 400
    with pytest.raises(QpwipeValueError, match="at least one"):
        merge_reports([])
    other = ControlLoop(GravityPD(model), sim, LoopConfig(realtime=False, rate_hz=500.0)
                        ).run(max_cycles=10)
    with pytest.raises(QpwipeValueError, match="periods"):
        merge_reports([a, other])


class WarmedPD(GravityPD):
    """GravityPD with a ``warm_up`` that records its calls."""

    def __init__(self, model: RobotModel) -> None:
        super().__init__(model)
        self.warm_ups: list[tuple[float, NDArray[np.float64], int, int]] = []

    def warm_up(self, state: RobotState, steps: int) -> None:
        self.warm_ups.append((state.t, state.q.copy(), steps, self.steps))
        time.sleep(1e-4)


@pytest.mark.slow
def test_warm_up_runs_once_before_the_first_tick(model: RobotModel, sim: RecordingSim) -> None:
    start_q = sim.read().q.copy()
    ctrl = WarmedPD(model)
    report = ControlLoop(ctrl, sim, FREE).run(max_cycles=20)
    assert len(ctrl.warm_ups) == 1
    t, q, steps, steps_before = ctrl.warm_ups[0]
    assert (t, steps, steps_before) == (0.0, LoopConfig().warm_up_steps, 0)
    np.testing.assert_array_equal(q, start_q)  # the backend's state, peeked without a write
    assert sim.writes == 20 and ctrl.steps == 20
    assert report.warm_up_ns >= 100_000 and report.summary()["warm_up_us"] >= 100.0

    off = WarmedPD(model)
    report = ControlLoop(off, sim, LoopConfig(realtime=False, warm_up_steps=0)).run(max_cycles=5)
    assert off.warm_ups == [] and report.warm_up_ns == 0


def test_no_warm_up_on_a_backend_that_cannot_peek() -> None:
    robot = FakeRobot()
    assert robot.peek() is None  # a self-paced backend without its own peek()
    ctrl = WarmedPD(RobotModel())
    report = ControlLoop(ctrl, robot, LoopConfig()).run(max_cycles=20)
    assert ctrl.warm_ups == [] and report.warm_up_ns == 0 and report.cycles == 20


def test_wait_modes_name_the_bad_one() -> None:
    from qpwipe.realtime.config import WAIT_MODES, wait_settings

    for mode in WAIT_MODES:
        LoopConfig(**wait_settings(mode))  # each is a valid config
    assert wait_settings("spin", rate_hz=500.0)["spin_margin_s"] == 2e-3  # the whole period
    assert WAIT_MODES[0] == "adaptive" and LoopConfig() == LoopConfig(**wait_settings("adaptive"))
    with pytest.raises(QpwipeValueError, match=r"wait mode must be one of .*'nap'"):
        wait_settings("nap")


class LateSleeper:
    """Stands in for the loop's ``sleep_until``: returns at once (the loop then spins to its tick),
    as the real one would say, except on the calls numbered in ``late``, where it returns
    ``late_by_ns`` after the deadline it was given: later than the loop's spin margin, a wake-up
    past the tick, as when the host takes a sleeping vCPU away. (Only a host stall of over
    200 µs between an on-time return and the loop's next clock read, a window of about 0.1 µs
    a call, could add a late wake of its own.)"""

    def __init__(self, late: set[int], late_by_ns: int) -> None:
        self.late = late
        self.late_by_ns = late_by_ns
        self.deadlines: list[int] = []
        self.returned: dict[int, int] = {}
        """When each late call returned [ns, perf_counter]: the wake the loop reads."""

    def __call__(self, deadline_ns: int, chunk_ns: int) -> bool:
        call = len(self.deadlines)
        self.deadlines.append(deadline_ns)
        if call in self.late:
            while time.perf_counter_ns() < deadline_ns + self.late_by_ns:
                pass
            self.returned[call] = time.perf_counter_ns()
            return True
        return time.perf_counter_ns() < deadline_ns


@pytest.mark.slow
@pytest.mark.parametrize("spin_s", [0.05, None])
def test_a_late_wake_spins_the_next_waits(
    model: RobotModel, sim: RecordingSim, monkeypatch: pytest.MonkeyPatch, spin_s: float | None
) -> None:
    """Three sleeps wake 300 µs past their ticks. With ``late_wake_spin_s`` 50 ms (at most
    70 ms) the first spins the waits of the next 50 ms (no sleep called), the second, soon
    after, 70 ms (doubled to 100, capped), the third, after more than 70 ms of sleeping
    (90 ms), 50 ms again;
    in between the loop sleeps. Without, it sleeps on. Either way each late wake is counted."""
    import qpwipe.realtime.loop as loop_module

    margin_ns = round(LoopConfig().spin_margin_s * 1e9)
    late_calls = [100, 110, 200]
    sleeper = LateSleeper(set(late_calls), late_by_ns=margin_ns + 300_000)
    monkeypatch.setattr(loop_module, "sleep_until", sleeper)
    config = LoopConfig(late_wake_spin_s=spin_s, late_wake_spin_max_s=0.07)
    report = ControlLoop(GravityPD(model), sim, config).run(max_cycles=500)
    assert_consistent(report)
    assert report.late_wakes == 3
    assert report.start_ns[100] - 100 * MS >= 300_000  # the first late wake's cycle
    # every wait but the spun ones called sleep_until once, for its own tick's deadline
    assert len(sleeper.deadlines) == 500 - report.spun_waits
    gaps = np.diff(sleeper.deadlines)
    assert np.all(gaps % MS == 0)
    spun = gaps // MS - 1  # the ticks between two calls were spun
    if spin_s is None:
        assert report.spun_waits == 0 and np.all(spun == 0)
    else:
        # each stretch spins the ticks before its wake plus 50 (70) ms: 50 (70) ticks after a
        # wake 0.3 ms late (uncapped, the second would be 100), more only when the host
        # stalled the loop at the wake, by as many ticks as the wake came later (the stretch
        # lengths follow the loop's rule from the wakes the sleeper measured)
        spin_until, next_ns = -math.inf, 50 * MS
        for call, ticks in zip(late_calls, (50, 70, 50), strict=True):
            woke, tick = sleeper.returned[call], sleeper.deadlines[call] + margin_ns
            if woke - spin_until > 70 * MS:
                next_ns = 50 * MS
            stretch_ns, spin_until = next_ns, woke + next_ns
            next_ns = min(2 * next_ns, 70 * MS)
            expected = math.ceil((woke - tick + stretch_ns) / MS) - 1
            assert ticks <= spun[call] <= expected + 1, (call, spun[call], expected)
            assert expected <= ticks + 1 or woke - tick > 1 * MS  # late only through a stall
        assert np.all(np.delete(spun, late_calls) == 0)
        assert report.spun_waits == spun.sum()
    summary = report.summary()
    assert (summary["late_wakes"], summary["spun_waits"]) == (3, report.spun_waits)
    merged = merge_reports([report, report])
    assert (merged.late_wakes, merged.spun_waits) == (6, 2 * report.spun_waits)


@pytest.mark.slow
def test_a_cycle_that_overran_is_no_late_wake(
    model: RobotModel, sim: RecordingSim, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A 3 ms controller stall makes the next cycles late, but no sleep woke late (their
    deadlines had passed, nothing slept): the loop keeps sleeping."""
    import qpwipe.realtime.loop as loop_module

    sleeper = LateSleeper(set(), late_by_ns=0)
    monkeypatch.setattr(loop_module, "sleep_until", sleeper)
    report = ControlLoop(GravityPD(model, slow={50: 3e-3}), sim, LoopConfig()).run(max_cycles=150)
    assert report.late_cycles >= 2 and report.missed[51]
    assert report.late_wakes == report.spun_waits == 0
    assert len(sleeper.deadlines) == 150


@pytest.mark.slow
def test_a_robots_waits_are_not_adaptive(monkeypatch: pytest.MonkeyPatch) -> None:
    """The adaptive waits are the loop's own schedule's: with a robot, even a sleep before
    every state that wakes late is no late wake, and the loop keeps sleeping before each."""
    import qpwipe.realtime.loop as loop_module

    assert LoopConfig().late_wake_spin_s is not None
    sleeper = LateSleeper(set(range(200)), late_by_ns=round(LoopConfig().spin_margin_s * 1e9)
                          + 300_000)
    monkeypatch.setattr(loop_module, "sleep_until", sleeper)
    robot = FakeRobot()
    report = ControlLoop(Trivial(), robot, LoopConfig()).run(max_cycles=100)
    assert report.cycles == 100 and robot.protocol_errors == 0
    assert report.late_wakes == report.spun_waits == 0
    assert len(sleeper.deadlines) == 99  # before every state but the first
