"""The wipe job's outputs are safe: the folder is checked before anything moves, the log is
streamed to disk during the run (a full disk mid-run keeps what was written and stops the run
with the hold), metrics.json comes before the figures. Rows of issue 17's table, each named."""

from __future__ import annotations

import errno
import json
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from qpwipe.apps import files
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.apps.wipe import job, log_stream
from qpwipe.apps.wipe.job import run_wipe
from qpwipe.apps.wipe.log_stream import STREAM_NAME, LogStream, read_log_stream
from qpwipe.apps.wipe.metrics import format_summary
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.cli import main as cli_main
from qpwipe.errors import OutputError

SHORT = {"task": {"laps": 1, "lap_duration_s": 4.0, "force_ramp_s": 0.3, "done_hold_s": 0.2,
                  "descend_speed_m_s": 0.02, "hover_height_m": 0.02}}
BRIEF = {**SHORT, "run": {"max_duration_s": 1.5}}
"""1.5 s of the task (the approach): enough cycles for a few chunks of the stream."""


@pytest.fixture
def spy_backends(monkeypatch):
    """Every MujocoBackend the job builds, to tell whether anything moved."""
    built: list[MujocoBackend] = []
    original = job.make_backend

    def make(scenario):
        backend = original(scenario)
        built.append(backend)
        return backend

    monkeypatch.setattr(job, "make_backend", make)
    return built


def _cli(out: Path, *extra: str) -> int:
    return cli_main(["wipe", "--out", str(out), "--no-figures", *extra])


def test_out_that_is_a_file_is_refused_before_anything_moves(tmp_path, capsys,
                                                             spy_backends) -> None:
    """Row "--out a file ...: the whole 22 s robot run executed, then a raw traceback":
    exit status 2, a message naming the path, no backend built."""
    target = tmp_path / "results"
    target.write_text("not a folder")
    assert _cli(target) == 2
    err = capsys.readouterr().err
    assert str(target) in err and "is a file" in err
    assert spy_backends == [] and target.read_text() == "not a folder"


def test_out_under_a_file_is_refused_before_anything_moves(tmp_path, capsys,
                                                           spy_backends) -> None:
    """Row "--out ... a folder under a file": exit status 2 naming the file in the way."""
    blocker = tmp_path / "notes.txt"
    blocker.write_text("x")
    assert _cli(blocker / "run1") == 2
    err = capsys.readouterr().err
    assert "cannot be created" in err and f"{str(blocker)!r} is a file" in err
    assert spy_backends == []


def test_read_only_out_is_refused_before_anything_moves(tmp_path, capsys,
                                                        spy_backends) -> None:
    """Row "--out ... a read-only ... disk": exit status 2, "read-only"."""
    folder = tmp_path / "locked"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert _cli(folder) == 2
    finally:
        folder.chmod(0o755)
    assert "read-only" in capsys.readouterr().err
    assert spy_backends == [] and list(folder.iterdir()) == []


def test_too_little_room_is_refused_before_the_first_cycle(tmp_path, monkeypatch) -> None:
    """Row "--out ... a full disk": with 2 MB free (statvfs says so) the run is refused
    before its first cycle, naming what it needs."""
    real = os.statvfs

    class Small:
        def __init__(self, path):
            info = real(path)
            self.f_frsize = info.f_frsize
            self.f_bavail = 2_000_000 // info.f_frsize

    monkeypatch.setattr(files.os, "statvfs", Small)
    backend = MujocoBackend()
    try:
        with pytest.raises(OutputError, match=r"needs about \d+\.\d MB .* only 2\.0 MB"):
            run_wipe(scenario_from_dict(SHORT), out_dir=tmp_path / "o", backend=backend)
        assert backend.cycles == 0
    finally:
        backend.close()


@pytest.mark.slow
def test_a_full_disk_mid_run_keeps_the_chunks_and_stops_with_the_hold(tmp_path,
                                                                     monkeypatch) -> None:
    """Row "--out ... a full disk": the stream's third chunk fails with ENOSPC. The two chunks
    before it are on disk and read back equal to the log; the run stops as on a stop request
    (one hold command, the motion finished); the failure is reported in metrics.json and the
    summary; every chunk was written by the writer thread, none on the loop's."""
    calls: list[str] = []
    original = LogStream.write_chunk

    def failing(self, start, stop):
        calls.append(threading.current_thread().name)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        original(self, start, stop)

    monkeypatch.setattr(LogStream, "write_chunk", failing)
    # the page cache is enough for this test: a loaded host's fsync can take seconds
    monkeypatch.setattr(log_stream.os, "fsync", lambda fd: None)
    out = tmp_path / "o"
    # paced at 1 kHz, as a robot paces it (a lockstep run as fast as it goes can leave the
    # writer thread little time); the whole default task (22 s): the failure, in its first
    # second, must stop it
    result = run_wipe(scenario_from_dict({}), out_dir=out, figures=False, realtime=True,
                      log_chunk_cycles=200)
    assert set(calls) == {"qpwipe-log-stream"}
    report = result.loop_report
    assert report is not None
    assert report.stop_reason.value == "request_stop", (
        report.stop_reason, result.log.n, result.metrics["fault_reason"], calls)
    assert report.hold_cycles == 1 and report.finished
    assert result.behaviour.controller.command.safe  # the last command was the hold
    m = result.metrics
    assert not m["completed"]
    assert "No space left on device" in m["log_stream"]["error"]
    assert m["log_stream"]["rows"] == 400 and m["log_stream"]["chunks"] == 2
    assert "log stream could not be written" in m["interrupted"]
    assert "log stream failed after 400 cycles" in format_summary(m)
    assert json.loads((out / "metrics.json").read_text())["log_stream"]["rows"] == 400
    streamed = read_log_stream(out / STREAM_NAME)
    assert streamed["chunks"] == 2 and len(streamed["t"]) == 400
    saved = np.load(out / "log.npz")
    assert len(saved["t"]) == result.log.n > 400  # the run went on a little, then held
    for name in ("t", "q", "tau_cmd", "phase", "safe", "f_ext"):
        np.testing.assert_array_equal(streamed[name], saved[name][:400])
    assert streamed["header"]["phase_names"][0] == "APPROACH"


@pytest.mark.slow
def test_a_killed_run_leaves_the_stream_readable(tmp_path) -> None:
    """Row "--out ... a full disk: ... nothing saved", the crash half: a process that dies
    mid-run (SIGKILL: no exception handler, no final log.npz) leaves log.stream with its
    complete chunks, one a second, the rows contiguous from t = 0."""
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "o"
    proc = subprocess.Popen(
        [sys.executable, "-c", "from qpwipe.cli import main; raise SystemExit(main())", "wipe",
         "--realtime", "--no-figures", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 60.0
        for line in proc.stdout:
            if "phase APPROACH" in line or time.monotonic() > deadline:
                break
        time.sleep(3.0)  # two or three chunks (a second each at 1 kHz), each synced
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    assert not (out / "log.npz").exists()
    streamed = read_log_stream(out / STREAM_NAME)
    # at least one (a loaded host's fsync can take a second or more)
    assert streamed["chunks"] >= 1 and len(streamed["t"]) == 1000 * streamed["chunks"]
    np.testing.assert_allclose(streamed["t"], np.arange(len(streamed["t"])) * 1e-3, atol=1e-9)


@pytest.mark.slow
def test_a_finished_run_keeps_log_npz_only(tmp_path) -> None:
    """Once log.npz is written the stream is redundant and removed; it had every row."""
    result = run_wipe(scenario_from_dict(BRIEF), out_dir=tmp_path, figures=False,
                      log_chunk_cycles=300)
    stream = result.metrics["log_stream"]
    assert stream["error"] is None and stream["rows"] == result.log.n
    assert stream["chunks"] == -(-result.log.n // 300)
    assert not (tmp_path / STREAM_NAME).exists()
    assert len(np.load(tmp_path / "log.npz")["t"]) == result.log.n


@pytest.mark.slow
def test_metrics_are_written_before_the_figures(tmp_path, monkeypatch, capsys) -> None:
    """Figures that cannot be drawn (a broken matplotlib, a full disk) leave metrics.json and
    log.npz written; the command says what was not written and exits with 1."""
    from qpwipe.apps.wipe import plots

    def broken(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(plots, "write_run_figures", broken)
    config = tmp_path / "brief.toml"
    config.write_text("[run]\nmax_duration_s = 0.3\n")
    out = tmp_path / "o"
    assert cli_main(["wipe", "--config", str(config), "--out", str(out)]) == 1
    assert json.loads((out / "metrics.json").read_text())["cycles"] > 0
    assert (out / "log.npz").exists()
    assert "not written: figures" in capsys.readouterr().err
