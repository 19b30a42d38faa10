"""Progress bars on long work: quiet off a terminal, a bar with counts and an ETA when forced
(a study's runs, a video's frames)."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

from qpwipe.apps.progress import ENV_VAR, progress_bar, progress_enabled
from qpwipe.apps.study.pool import run_specs
from qpwipe.apps.study.specs import RunOutcome, RunSpec


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def _quick_runner(spec: RunSpec) -> RunOutcome:
    """A runner that returns at once (the pool's progress is under test, not the runs)."""
    return RunOutcome(spec, "ok", {"tracking_rms_mm": 0.5}, wall_s=0.01)


SPECS = [RunSpec("a", "qp"), RunSpec("b", "qp")]


def test_enabled_follows_the_terminal_unless_forced(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    assert progress_enabled(None, io.StringIO()) is False
    assert progress_enabled(None, _Terminal()) is True
    assert progress_enabled(True, io.StringIO()) is True
    assert progress_enabled(False, _Terminal()) is False
    monkeypatch.setenv(ENV_VAR, "1")
    assert progress_enabled(None, io.StringIO()) is True
    monkeypatch.setenv(ENV_VAR, "0")
    assert progress_enabled(None, _Terminal()) is False


def test_study_progress_is_plain_lines_off_a_terminal(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ENV_VAR, raising=False)
    stream = io.StringIO()
    outcomes = run_specs(SPECS, jobs=1, progress=stream, runner=_quick_runner)
    text = stream.getvalue()
    assert [o.status for o in outcomes] == ["ok", "ok"]
    assert "\r" not in text and "\x1b" not in text  # no bar drawn
    assert "[1/2]" in text and "[2/2]" in text  # one line per finished run


def test_study_progress_draws_a_bar_with_an_eta_when_forced(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(ENV_VAR, "1")
    stream = io.StringIO()
    run_specs(SPECS, jobs=1, progress=stream, runner=_quick_runner)
    text = stream.getvalue()
    assert "\r" in text and "runs:" in text
    assert "2/2 run" in text  # the count
    assert "<" in text and "run/s" in text  # elapsed<remaining, rate
    assert "[2/2]" in text  # the per-run lines stay


def test_a_bar_not_enabled_writes_nothing() -> None:
    stream = io.StringIO()
    bar = progress_bar(5, False, "video", stream=stream)
    for _ in range(5):
        bar.update(1)
    bar.close()
    assert stream.getvalue() == ""


@pytest.mark.slow
def test_video_progress_on_stderr_only_when_forced(short_wipe_run: Path, tmp_path: Path,
                                                   capfd: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("imageio_ffmpeg", reason="the video extra: pip install 'qpwipe[video]'")
    from qpwipe.apps.render import gl
    from qpwipe.apps.render.video import render_video

    if not any(gl.library_found(p) for p in gl.GL_PLATFORMS):
        pytest.skip("no headless OpenGL here")
    monkeypatch.delenv(ENV_VAR, raising=False)
    render_video(short_wipe_run, tmp_path / "quiet.mp4", fps=10, speed=4.0, size=(64, 48))
    assert capfd.readouterr().err == ""  # stderr is not a terminal under pytest
    report = render_video(short_wipe_run, tmp_path / "bar.mp4", fps=10, speed=4.0,
                          size=(64, 48), progress=True)
    err = capfd.readouterr().err
    assert "video:" in err and f"/{report.frames} frame" in err  # done/total
    assert "<" in err and "frame/s" in err  # elapsed<remaining, rate
