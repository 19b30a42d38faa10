"""The loop-latency benchmark runs end to end and writes its figures (no timing is asserted)."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

from qpwipe.apps.bench import host as bench_host
from qpwipe.apps.bench import runs as bench_runs
from qpwipe.apps.bench.settings import loop_settings
from qpwipe.cli.bench import main
from qpwipe.errors import QpwipeValueError
from qpwipe.realtime.config import LoopConfig


def test_settings_differ_in_what_they_name() -> None:
    from qpwipe.realtime.hygiene import RealtimeConfig

    settings = loop_settings()
    assert list(settings) == ["default", "pieces", "one-sleep", "sleep-100us", "spin",
                              "spin-400us", "gc-on", "mlock", "rt-sched", "off", "host",
                              "host-spin", "host-fixed", "host-fixed-spin", "host-fixed-adaptive"]
    default = settings["default"]
    # "default" is what a LoopConfig() uses: the adaptive waits
    assert default.hygiene == LoopConfig().hygiene == RealtimeConfig()
    assert default.sleep_chunk_s == LoopConfig().sleep_chunk_s is not None
    assert default.spin_margin_s == LoopConfig().spin_margin_s
    assert default.late_wake_spin_s == LoopConfig().late_wake_spin_s is not None
    # "pieces" is the default without the spinning after a late wake
    pieces = settings["pieces"]
    assert dataclasses.replace(pieces, late_wake_spin_s=default.late_wake_spin_s) == default
    assert pieces.late_wake_spin_s is None
    assert settings["one-sleep"].hygiene == default.hygiene
    assert settings["one-sleep"].sleep_chunk_s is None
    assert settings["sleep-100us"].sleep_chunk_s == 100e-6 != default.sleep_chunk_s
    assert settings["spin"].spin_margin_s == 1.0 / LoopConfig().rate_hz
    assert settings["spin-400us"].spin_margin_s == 400e-6 > default.spin_margin_s
    assert settings["spin-400us"].sleep_chunk_s == default.sleep_chunk_s
    # the other waits' variants are pieces' (always sleeping), the other hygienes default's
    for name in ("one-sleep", "sleep-100us", "spin", "spin-400us", "off"):
        assert settings[name].late_wake_spin_s is None, name
    for name in ("gc-on", "mlock", "rt-sched"):
        assert settings[name].late_wake_spin_s == default.late_wake_spin_s, name
    assert not settings["gc-on"].hygiene.disable_gc
    assert settings["mlock"].hygiene == RealtimeConfig(lock_memory=True)
    assert settings["rt-sched"].hygiene.fifo_priority == 80
    assert settings["off"].sleep_chunk_s is None and not settings["off"].hygiene.disable_gc
    # the host baseline: pieces' schedule, waits and hygiene, a fixed spin instead of the task
    host = settings["host"]
    assert dataclasses.replace(host, host_work_s=None) == pieces
    assert host.host_work_s == 100e-6 == settings["host-spin"].host_work_s
    assert settings["host-spin"].spin_margin_s == settings["spin"].spin_margin_s
    # the fixed-work baselines: the same waits, work counted in calls instead of time
    for clock, fixed in (("host", "host-fixed"), ("host-spin", "host-fixed-spin")):
        assert dataclasses.replace(settings[fixed], host_fixed_work=False) == settings[clock]
        assert settings[fixed].host_fixed_work and not settings[clock].host_fixed_work
    # and with default's waits
    adaptive = settings["host-fixed-adaptive"]
    assert dataclasses.replace(adaptive, host_work_s=None, host_fixed_work=False) == default
    task_settings = [s for name, s in settings.items() if not name.startswith("host")]
    assert all(s.host_work_s is None for s in task_settings)


@pytest.mark.slow
def test_benchmark_writes_every_figure(tmp_path: Path, capsys) -> None:
    out = tmp_path / "loop.json"
    assert main(["--seconds", "2", "--rounds", "2", "--configs", "default", "one-sleep", "host",
                 "--throughput-seconds", "0.3", "--json", str(out)]) == 0
    results = json.loads(out.read_text())
    assert set(results["runs"]) == {"default", "one-sleep", "host"}
    for name, run in results["runs"].items():
        # two rounds of 1 s each, their first 200 cycles left out of the percentiles
        assert run["cycles"] == 2000 and run["summarised"] == 1600, name
        assert len(run["numpy_add7_ns"]) == 2 and run["rounds"] == 2
        for key in ("p50", "p90", "p99", "p99.9", "max"):
            assert run["compute_us"][key] > 0.0
        assert 0 <= run["misses"] <= run["cycles"]
        assert run["solver_failures"] == 0
        assert len(run["steal_ms"]) == 2
        assert len(run["first_cycle_work_us"]) == 2
        assert all(v > 0.0 for v in run["first_cycle_work_us"])
        assert all(v is None or v >= 0.0 for v in run["steal_ms"])
    for name in ("default", "one-sleep"):  # each round's first cycle starts the approach
        rounds = results["runs"][name]["event_cycles"]
        assert [[e["cycle"] for e in r] for r in rounds] == [[0], [0]]
        assert all(r[0]["events"] == ["enter APPROACH"] and r[0]["compute_us"] > 0.0
                   for r in rounds)
        # too short to reach the descent: no transition after the first cycle
        assert results["runs"][name]["event_compute_max_us"] is None
    assert results["runs"]["host"]["event_cycles"] == [[], []]
    for run in results["runs"].values():
        assert set(run["targets"]) == {"compute_p99.9_us", "work_max_us", "miss_fraction",
                                       "longest_miss_run", "all_met"}
        assert run["targets"]["work_max_us"]["value"] == run["work_us"]["max"]
    assert results["runs"]["one-sleep"]["sleep_chunk_s"] is None
    assert results["runs"]["one-sleep"]["late_wake_spin_s"] is None
    assert results["runs"]["default"]["late_wake_spin_s"] == LoopConfig().late_wake_spin_s
    for name, run in results["runs"].items():  # the merged counts of the rounds
        assert run["late_wakes"] >= 0 and run["spun_waits"] >= 0, name  # present; host-dependent
        if run["late_wake_spin_s"] is None:
            assert run["spun_waits"] == 0, name
    host = results["runs"]["host"]
    assert host["host_work_s"] == 100e-6 and results["runs"]["default"]["host_work_s"] is None
    assert host["compute_us"]["p50"] >= 100.0  # each cycle's work spins 100 us at least
    assert results["runs"]["default"]["warm_up_us"] > 0.0 and host["warm_up_us"] == 0.0
    assert results["throughput"]["steps"] > 0
    assert results["machine"]["numpy_add7_ns"] > 0.0
    printed = capsys.readouterr().out
    assert "[default]" in printed and "[throughput]" in printed and "[targets]" in printed


def _signal_on_call(monkeypatch, owner: object, name: str, call: int, signum: int) -> None:
    """Make ``owner.name`` send ``signum`` to this process on its ``call``-th call (in the main
    thread, so the signal lands exactly there)."""
    original = getattr(owner, name)
    calls = [0]

    def wrapped(*args, **kwargs):
        calls[0] += 1
        if calls[0] == call:
            os.kill(os.getpid(), signum)
        return original(*args, **kwargs)

    monkeypatch.setattr(owner, name, wrapped)


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_during_a_run_ends_the_whole_benchmark(
    tmp_path: Path, capsys, monkeypatch, signum: int,
) -> None:
    """Ctrl-C (or SIGTERM) stops the run under way cleanly and starts no other: the figures
    of what ran are printed and written, marked, and the exit status says so."""
    _signal_on_call(monkeypatch, bench_host._SpinController, "step", 500, signum)
    out = tmp_path / "loop.json"
    status = main(["--seconds", "4", "--rounds", "2", "--configs", "host", "host-spin",
                   "--json", str(out)])
    assert status == 128 + signum
    results = json.loads(out.read_text())
    assert results["interrupted_by_signal"] == signum
    assert set(results["runs"]) == {"host"}  # host-spin never started
    host = results["runs"]["host"]
    assert host["stop_reason"] == "signal" and host["stop_signal"] == signum
    assert host["cycles"] == 500 and host["rounds_run"] == 1 and host["interrupted"]
    assert "throughput" not in results
    printed = capsys.readouterr().out
    assert f"interrupted by signal {signum}" in printed and "[host-spin]" not in printed
    assert "benchmark interrupted: 1 of 2 rounds" in printed


@pytest.mark.slow
def test_a_signal_between_runs_ends_the_benchmark_too(tmp_path: Path, capsys, monkeypatch
                                                      ) -> None:
    """A signal outside a loop run (here while the speed gauge of the second run is read) is
    recorded, not raised: the next run does not start and what ran is written."""
    _signal_on_call(monkeypatch, bench_runs, "numpy_call_ns", 2, signal.SIGTERM)
    out = tmp_path / "loop.json"
    handlers = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    status = main(["--seconds", "1", "--configs", "host", "host-spin", "--json", str(out)])
    assert status == 128 + signal.SIGTERM
    results = json.loads(out.read_text())
    assert results["interrupted_by_signal"] == signal.SIGTERM
    host = results["runs"]["host"]
    assert host["stop_reason"] == "duration" and host["cycles"] == 1000
    assert "host-spin" not in results["runs"] and host["interrupted"]
    # the handlers are restored (SIGINT's is SIG_IGN under a shell's background job)
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == handlers


@pytest.mark.slow
def test_a_signal_ends_the_franka_benchmark(tmp_path: Path, capsys, monkeypatch) -> None:
    """Through the stub: the client's loop stops on the signal, holds against the stub (which
    is still serving) and the next setting does not start."""
    pytest.importorskip("pylibfranka")
    from qpwipe.behaviours import wiping

    # A host stall of 20 ms before the signal makes libfranka stop the motion (20 commands
    # lost in a row): that run says nothing of the signal's path, so it is run again, at most
    # three times in all.
    stopped = []
    for attempt in range(3):
        with monkeypatch.context() as patch:
            _signal_on_call(patch, wiping.WipingBehaviour, "step", 400, signal.SIGINT)
            out = tmp_path / f"franka{attempt}.json"
            status = main(["--backend", "franka", "--seconds", "3", "--configs", "default",
                           "one-sleep", "--json", str(out)])
        results = json.loads(out.read_text())
        run = results["runs"]["default"]
        if run["aborted"] is None:
            break
        stopped.append(run["aborted"])
    else:
        pytest.fail(f"libfranka stopped all three runs: {stopped}")
    assert status == 128 + signal.SIGINT
    assert set(results["runs"]) == {"default"}
    assert run["loop"]["stop_reason"] == "signal" and run["loop"]["hold_cycles"] >= 1
    assert 390 <= run["loop"]["cycles"] <= 400


def test_unknown_settings_and_too_short_rounds_are_rejected(capsys) -> None:
    import pytest

    for argv in (["--configs", "fastest"], ["--seconds", "0.5", "--rounds", "3"]):
        with pytest.raises(SystemExit):
            main(argv)
        assert "error" in capsys.readouterr().err


@pytest.mark.slow
def test_franka_benchmark_through_the_stub(tmp_path: Path, capsys) -> None:
    """The hardware-path benchmark runs end to end (pylibfranka against qpwipe stub)."""
    import pytest

    pytest.importorskip("pylibfranka")
    out = tmp_path / "franka.json"
    assert main(["--backend", "franka", "--seconds", "3", "--configs", "default",
                 "--json", str(out)]) == 0
    run = json.loads(out.read_text())["runs"]["default"]

    assert run["backend"] == "franka"
    assert run["loop"]["sleep_chunk_s"] == LoopConfig().sleep_chunk_s == 50e-6
    if run["aborted"] is None:  # an abort (20 lost in a row) is a result too, never a crash
        # every state of the robot's 3 s is answered or counted as skipped (dropped by the
        # robot while the client was late); how many of each depends on the machine's load
        loop = run["loop"]
        assert loop["cycles"] >= 1000
        assert loop["cycles"] + loop["skipped_ticks"] >= 2700
    assert run["stub"]["commands_in_time"] > 0
    assert "franka via stub, default" in capsys.readouterr().out


def _run_script(name: str, *args: str) -> dict:
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[1]
    out = Path(args[-1])
    done = subprocess.run([sys.executable, str(root / "benchmarks" / name), *args],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(out.read_text())


@pytest.mark.slow
def test_sleep_wake_benchmark_runs(tmp_path: Path) -> None:
    results = _run_script("sleep_wake.py", "--cycles", "20", "--wait-us", "200",
                          "--json", str(tmp_path / "s.json"))
    assert list(results["results"]) == ["back-to-back", "one sleep", "pieces of 200 us",
                                        "pieces of 100 us", "pieces of 50 us", "spin"]
    for stats in results["results"].values():
        assert 0.0 < stats["p50"] <= stats["max"]


@pytest.mark.slow
def test_step_latency_benchmark_runs(tmp_path: Path) -> None:
    results = _run_script("step_latency.py", "--cycles", "100", "--block", "50", "--warmup",
                          "10", "--warm-cycles", "50", "--json", str(tmp_path / "step.json"))
    variants = results["variants"]
    assert set(variants) - {"tsid"} == {"qpwipe-proxsuite", "qpwipe-active_set",
                                        "qpsolvers-proxqp", "init-every-cycle", "impedance",
                                        "qpwipe+compiled-row", "qpwipe+python-row"}
    assert results["default"] == next(iter(variants))
    for stats in variants.values():
        assert stats["n"] == 100 and stats["warm"]["n"] == 50
        assert 0.0 < stats["warm"]["p50"] <= stats["warm"]["max"]
    # the host gauge: as many samples as warm steps per variant, a calibrated number of rounds
    gauge = results["host_gauge"]
    assert gauge["n"] == 50 and gauge["rounds"] >= 1
    assert 0.0 < gauge["p50"] <= gauge["p99"] <= gauge["max"]
    assert gauge["p99_over_p50"] == gauge["p99"] / gauge["p50"]
    # the TSID row: its ratio where tsid runs here, else None and the reason it was skipped
    if results["tsid_ratio"] is None:
        assert "tsid" not in results["variants"] and "tsid" in results["tsid_skipped"]
    else:
        assert results["tsid_skipped"] is None and results["tsid_ratio"] > 0.0


@pytest.mark.slow
def test_step_breakdown_benchmark_runs(tmp_path: Path) -> None:
    results = _run_script("step_breakdown.py", "--cycles", "30", "--json",
                          str(tmp_path / "breakdown.json"))
    calls = results["calls"]
    for name in ("computeAllTerms", "assemble", "solve_packed", "finish", "fused_step",
                 "Controller.step (active_set)", "Controller.step (proxsuite)"):
        assert calls[name]["n"] == 30 and 0.0 < calls[name]["p50"] <= calls[name]["p99"]


@pytest.mark.slow
def test_solver_agreement_benchmark_runs(tmp_path: Path) -> None:
    results = _run_script("solver_agreement.py", "--runs", "default", "--max-cycles", "300",
                          "--json", str(tmp_path / "agreement.json"))
    run = results["default"]
    assert run["per_qp"]["cycles"] > 250
    assert 0.0 < run["per_qp"]["active_set_vs_proxsuite_1e-13_max"] < 1e-6
    for row in run["whole_run"].values():
        assert row["cycles"] > 250 and row["torque_max_nm"] < 1e-3


def test_cpu_steal_reads_proc_stat() -> None:
    from qpwipe.apps.machine import cpu_steal_ms

    first = cpu_steal_ms()
    if first is None:
        pytest.skip("this kernel reports no steal time in /proc/stat")
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    assert fields[0] == "cpu"
    tick_ms = 1000.0 / os.sysconf("SC_CLK_TCK")
    assert first == pytest.approx(int(fields[8]) * tick_ms, abs=10 * tick_ms)
    again = cpu_steal_ms()
    assert again is not None and again >= first  # a counter since boot


@pytest.mark.slow
def test_first_cycle_benchmark_runs(tmp_path: Path) -> None:
    results = _run_script("first_cycle.py", "--trials", "1", "--cycles", "10",
                          "--json", str(tmp_path / "f.json"))
    trials = results["trials"]
    assert list(trials) == ["no warm-up", "warm-up"]
    assert trials["no warm-up"][0]["warm_up_us"] == 0.0
    assert trials["warm-up"][0]["warm_up_us"] > 0.0
    for name, (run,) in trials.items():
        assert len(run["work_us"]) == 3 and all(w > 0.0 for w in run["work_us"]), name
    assert set(results["summary"]["warm-up"]) >= {"first_work_us_median", "first_cycle_misses"}


@pytest.mark.slow
def test_event_cycles_finds_the_cycles_that_logged_events() -> None:
    import dataclasses

    from qpwipe.apps.bench.host import _ClockOnly, _SpinController
    from qpwipe.apps.bench.runs import event_cycles
    from qpwipe.realtime.config import LoopConfig
    from qpwipe.realtime.loop import ControlLoop

    report = ControlLoop(_SpinController(0.0), _ClockOnly(),
                         LoopConfig(realtime=False, warm_up_steps=0)).run(max_cycles=10)
    events = [(0.0, "a"), (0.004, "b"), (0.004, "c"), (0.009, "d")]
    counts = np.array([1, 1, 1, 1, 3, 3, 3, 3, 3, 4])
    found = event_cycles(report, counts, events)
    assert [(e["cycle"], e["events"]) for e in found] == [(0, ["a"]), (4, ["b", "c"]),
                                                          (9, ["d"])]
    for e in found:
        assert e["compute_us"] == report.compute_ns[e["cycle"]] * 1e-3
        assert e["work_us"] == report.work_ns[e["cycle"]] * 1e-3
    with pytest.raises(QpwipeValueError, match="holds every cycle"):
        event_cycles(dataclasses.replace(report, first_cycle=5), counts, events)


def test_target_verdicts_apply_the_four_limits() -> None:
    from qpwipe.apps.bench.targets import target_verdicts

    def summary(p999: float | None, work_max: float | None, fraction: float, run: int) -> dict:
        return {"compute_us": {"p99.9": p999}, "work_us": {"max": work_max},
                "miss_fraction": fraction, "longest_miss_run": run}

    met = target_verdicts(summary(300.0, 1000.0, 0.001, 19))
    assert met["all_met"] and all(met[k]["met"] for k in ("compute_p99.9_us", "work_max_us",
                                                           "miss_fraction", "longest_miss_run"))
    assert met["longest_miss_run"] == {"value": 19, "limit": 20, "met": True}
    for bad, key in (((300.1, 1000.0, 0.001, 19), "compute_p99.9_us"),
                     ((300.0, 1000.1, 0.001, 19), "work_max_us"),
                     ((300.0, 1000.0, 0.0011, 19), "miss_fraction"),
                     ((300.0, 1000.0, 0.001, 20), "longest_miss_run"),
                     ((None, None, 0.0, 0), "compute_p99.9_us")):
        verdict = target_verdicts(summary(*bad))
        assert not verdict[key]["met"] and not verdict["all_met"], bad


@pytest.mark.slow
def test_the_fixed_work_baseline_does_a_fixed_number_of_calls(monkeypatch) -> None:
    """Its work is counted in numpy calls, calibrated to about the asked time back to back:
    the same count every step, whatever the clock says."""
    from qpwipe.apps.bench.host import _FixedWorkController
    from qpwipe.robot.state import RobotState

    controller = _FixedWorkController(100e-6)
    assert controller.calls >= 1 and controller.command.safe
    counted = []
    original = np.add

    def counting_add(*args, **kwargs):
        counted.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(np, "add", counting_add)
    for _ in range(3):
        controller.step(RobotState())
    monkeypatch.undo()
    assert len(counted) == 3 * controller.calls
    np.testing.assert_array_equal(controller.command.tau_total, 0.0)
