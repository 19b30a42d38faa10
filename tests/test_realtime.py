"""The real-time section applies what it may, says what it refused, and always restores."""

from __future__ import annotations

import gc
import json
import logging
import os
import time

import pytest

from qpwipe.clock import NO_CHUNK_NS, sleep_until
from qpwipe.errors import QpwipeValueError
from qpwipe.realtime import hygiene as realtime
from qpwipe.realtime.hygiene import (
    CPU_AFFINITY,
    GC_DISABLE,
    GC_FREEZE,
    LOCK_MEMORY,
    SCHED_FIFO,
    RealtimeConfig,
    RealtimeError,
    realtime_section,
)


def locked_kb() -> int:
    with open("/proc/self/status", encoding="ascii") as status:
        for line in status:
            if line.startswith("VmLck:"):
                return int(line.split()[1])
    raise AssertionError("no VmLck line")


def test_gc_frozen_and_disabled_then_restored() -> None:
    assert gc.isenabled() and gc.get_freeze_count() == 0
    with realtime_section() as status:
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
        assert status.active and set(status.applied) == {GC_FREEZE, GC_DISABLE}
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert not status.active and set(status.restored) == {GC_FREEZE, GC_DISABLE}
    json.dumps(status.as_dict())


def test_gc_restored_when_the_section_raises() -> None:
    with pytest.raises(ZeroDivisionError), realtime_section():
        assert not gc.isenabled()
        _ = 1 / 0
    assert gc.isenabled() and gc.get_freeze_count() == 0


def test_gc_already_disabled_stays_disabled() -> None:
    gc.disable()
    try:
        with realtime_section(RealtimeConfig(freeze_gc=False)) as status:
            assert not gc.isenabled()
        assert not gc.isenabled()
        assert "already" in status.applied[GC_DISABLE]
    finally:
        gc.enable()


def test_a_callers_freeze_is_kept() -> None:
    gc.freeze()
    frozen = gc.get_freeze_count()
    try:
        with realtime_section() as status:
            assert GC_FREEZE in status.refused
        assert gc.get_freeze_count() >= frozen  # the caller's objects are still frozen
    finally:
        gc.unfreeze()


def test_switches_off_each_measure() -> None:
    with realtime_section(RealtimeConfig(disable_gc=False, freeze_gc=True)) as status:
        assert gc.isenabled() and gc.get_freeze_count() > 0
    assert set(status.applied) == {GC_FREEZE}
    with realtime_section(RealtimeConfig.off()) as status:
        assert gc.isenabled() and gc.get_freeze_count() == 0
    assert not status.applied and not status.refused


def test_affinity_applied_and_restored() -> None:
    before = os.sched_getaffinity(0)
    cpu = max(before)
    with realtime_section(RealtimeConfig(cpus=[cpu])) as status:
        if CPU_AFFINITY in status.applied:
            assert os.sched_getaffinity(0) == {cpu}
        else:
            assert status.refused[CPU_AFFINITY]
    assert os.sched_getaffinity(0) == before


def test_affinity_restored_when_the_section_raises() -> None:
    before = os.sched_getaffinity(0)
    with pytest.raises(RuntimeError), realtime_section(RealtimeConfig(cpus={min(before)})):
        raise RuntimeError("boom")
    assert os.sched_getaffinity(0) == before


def test_an_impossible_cpu_is_refused_and_the_section_runs(
    caplog: pytest.LogCaptureFixture,
) -> None:
    before = os.sched_getaffinity(0)
    ran = False
    with (
        caplog.at_level(logging.WARNING, logger="qpwipe.realtime.hygiene"),
        realtime_section(RealtimeConfig(cpus={4095})) as status,
    ):
        ran = True
        assert os.sched_getaffinity(0) == before
    assert ran and "4095" in status.refused[CPU_AFFINITY]
    assert "cpu_affinity refused" in caplog.text
    assert os.sched_getaffinity(0) == before


def test_fifo_applied_and_restored() -> None:
    policy, priority = os.sched_getscheduler(0), os.sched_getparam(0).sched_priority
    with realtime_section(RealtimeConfig(fifo_priority=5)) as status:
        if SCHED_FIFO in status.applied:
            assert os.sched_getscheduler(0) == os.SCHED_FIFO
            assert os.sched_getparam(0).sched_priority == 5
        else:  # not root and no CAP_SYS_NICE: refused, the section still ran
            assert "sched_setscheduler" in status.refused[SCHED_FIFO]
    assert os.sched_getscheduler(0) == policy
    assert os.sched_getparam(0).sched_priority == priority


def test_fifo_refused_without_permission(
    monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    with (
        caplog.at_level(logging.WARNING, logger="qpwipe.realtime.hygiene"),
        realtime_section(RealtimeConfig(fifo_priority=50)) as status,
    ):
        assert not gc.isenabled()  # the other measures still apply
    assert "Operation not permitted" in status.refused[SCHED_FIFO]
    assert "CAP_SYS_NICE" in status.refused[SCHED_FIFO]
    assert "sched_fifo refused" in caplog.text
    assert gc.isenabled()


def test_strict_raises_after_restoring(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args: object) -> None:
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setaffinity", refuse)
    before = os.sched_getaffinity(0)
    entered = False
    with (
        pytest.raises(RealtimeError, match="cpu_affinity") as caught,
        realtime_section(RealtimeConfig(cpus={0}, strict=True)),
    ):
        entered = True
    assert not entered
    assert CPU_AFFINITY in caught.value.status.refused
    assert gc.isenabled() and gc.get_freeze_count() == 0
    assert os.sched_getaffinity(0) == before


def test_missing_platform_support_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delattr(realtime.os, "sched_setaffinity")
    monkeypatch.delattr(realtime.os, "sched_setscheduler")
    with realtime_section(RealtimeConfig(cpus={0}, fifo_priority=10)) as status:
        pass
    assert "not available" in status.refused[CPU_AFFINITY]
    assert "not available" in status.refused[SCHED_FIFO]


@pytest.mark.slow
def test_lock_memory_applied_and_restored() -> None:
    if locked_kb() > 0:
        pytest.skip("memory already locked in this process")
    with realtime_section(RealtimeConfig(lock_memory=True)) as status:
        if LOCK_MEMORY in status.applied:
            assert locked_kb() > 0
        else:
            assert status.refused[LOCK_MEMORY]
    assert locked_kb() == 0
    assert not status.restore_errors


def test_a_failing_restore_is_recorded_and_the_rest_restored(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    before = os.sched_getaffinity(0)
    real = os.sched_setaffinity
    calls: list[object] = []

    def set_once(pid: int, cpus: object) -> None:
        calls.append(cpus)
        if len(calls) > 1:
            raise OSError(22, "Invalid argument")
        real(pid, cpus)  # type: ignore[arg-type]

    monkeypatch.setattr(realtime.os, "sched_setaffinity", set_once)
    with realtime_section(RealtimeConfig(cpus={min(before)})) as status:
        pass
    monkeypatch.undo()
    os.sched_setaffinity(0, before)
    assert CPU_AFFINITY in status.restore_errors
    assert gc.isenabled() and gc.get_freeze_count() == 0


@pytest.mark.parametrize(
    "kwargs",
    [{"cpus": []}, {"cpus": [-1]}, {"cpus": 3}, {"fifo_priority": 0}, {"fifo_priority": 1.5}],
)
def test_bad_config_is_rejected(kwargs: dict[str, object]) -> None:
    with pytest.raises(QpwipeValueError):
        RealtimeConfig(**kwargs)  # type: ignore[arg-type]


def test_cpus_are_normalised() -> None:
    assert RealtimeConfig(cpus=[1, 0, 1]).cpus == frozenset({0, 1})


@pytest.mark.parametrize("chunk_ns", [NO_CHUNK_NS, 50_000])
def test_sleep_until_says_whether_it_slept(chunk_ns: int) -> None:
    """It sleeps to a deadline ahead (never returning before it) and says so; a deadline that
    has passed returns False at once."""
    start = time.perf_counter_ns()
    assert sleep_until(start + 300_000, chunk_ns) is True
    assert time.perf_counter_ns() >= start + 300_000
    assert sleep_until(time.perf_counter_ns() - 1, chunk_ns) is False
