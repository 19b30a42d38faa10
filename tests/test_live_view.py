"""The live view (``qpwipe wipe --view``): the mode chosen, the missing piece named before
anything moves, and a run watched through the web view on 127.0.0.1 computing the same
torques as a run without it."""

from __future__ import annotations

import io
import json
import os
import shutil
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from qpwipe.apps.render import live
from qpwipe.apps.render.live import (
    HEADER_SLOTS,
    SEQ,
    TRAIL_EVERY,
    LiveView,
    T,
    ViewUnavailable,
    choose_mode,
    read_state,
)
from qpwipe.apps.scenario import scenario_from_dict
from qpwipe.cli import main

# 2 s of simulated time: the approach, and the start of the descent.
SHORT = {"task": {"laps": 1, "lap_duration_s": 2.0}, "run": {"max_duration_s": 2.0}}


def _web_view_ready() -> str | None:
    missing = live.web_missing()
    return "; ".join(missing) if missing else None


def test_auto_is_the_window_with_a_display_and_the_web_view_without() -> None:
    assert choose_mode("auto", {"DISPLAY": ":0"}) == "window"
    assert choose_mode("auto", {"WAYLAND_DISPLAY": "wayland-0"}) == "window"
    if _web_view_ready() is None:
        assert choose_mode("auto", {}) == "web"
        assert choose_mode("web", {"DISPLAY": ":0"}) == "web"


def test_window_without_a_display_names_the_variables() -> None:
    with pytest.raises(ViewUnavailable, match="DISPLAY and WAYLAND_DISPLAY are unset"):
        choose_mode("window", {})


def test_no_display_and_no_pillow_names_the_missing_piece(monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    monkeypatch.setitem(sys.modules, "PIL.Image", None)  # import PIL.Image fails
    with pytest.raises(ViewUnavailable, match=r"no display .*Pillow.*qpwipe\[view\]"):
        choose_mode("auto", {})


def test_no_headless_gl_names_the_libraries(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(live, "library_found", lambda platform: False)
    with pytest.raises(ViewUnavailable, match=r"headless OpenGL library: libEGL.* or libOSMesa"):
        choose_mode("web", {})


def test_bad_mode_is_refused() -> None:
    with pytest.raises(live.QpwipeValueError, match="view must be one of"):
        choose_mode("browser", {})


def test_cli_refuses_before_anything_moves(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setitem(sys.modules, "PIL.Image", None)
    out = tmp_path / "run"
    assert main(["wipe", "--view", "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "Pillow" in err and "nothing has moved" in err
    assert not out.exists()  # refused before the output folder, before the robot


def test_read_state_waits_out_a_write() -> None:
    header = np.zeros(HEADER_SLOTS)
    assert read_state(header) is None  # nothing published yet
    header[SEQ], header[T] = 3.0, 1.25  # odd: a write under way
    assert read_state(header, tries=3) is None
    header[SEQ] = 4.0
    state = read_state(header)
    assert state is not None and state.seq == 4 and state.t_s == 1.25


def _get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=10) as reply:
        return bytes(reply.read())


@pytest.mark.slow
@pytest.mark.skipif(_web_view_ready() is not None, reason=f"no web view here: "
                                                          f"{_web_view_ready()}")
def test_a_watched_run_computes_the_same_torques_and_the_view_sees_its_states() -> None:
    from PIL import Image

    from qpwipe.apps.wipe.job import run_wipe

    scenario = scenario_from_dict(SHORT)
    plain = run_wipe(scenario, out_dir=None, figures=False)
    with LiveView("web", port=0, size=(160, 120), startup_timeout_s=120.0) as view:
        view.open(scenario)
        assert view.url is not None and view.url.startswith("http://127.0.0.1:")
        watched = run_wipe(scenario, out_dir=None, figures=False, view=view)
        assert view.published >= 1
        last_t = float(watched.log.t[watched.log.n - 1])
        deadline = time.monotonic() + 30.0
        state: dict[str, object] = {}
        while time.monotonic() < deadline:  # the view reads the final state (marked done)
            state = json.loads(_get(view.url + "state.json"))
            if state.get("done"):
                break
            time.sleep(0.1)
        assert state.get("done") is True, state
        assert state["t"] == pytest.approx(last_t, abs=1e-9)
        np.testing.assert_allclose(state["q"], watched.log.q[watched.log.n - 1], atol=1e-12)
        # every 20th cycle's reference point reached the view's ring (its trail)
        assert state["reference_points"] == -(-watched.log.n // TRAIL_EVERY)
        frame = Image.open(io.BytesIO(_get(view.url + "frame.jpg")))
        assert frame.format == "JPEG" and frame.size == (160, 120)
        assert b"/stream.mjpg" in _get(view.url)
    assert watched.log.n == plain.log.n
    # Two lockstep runs in one process, neither watched, already differ by up to 8e-13 N m
    # (rounding, from cycle 1); a view that changed the run would show far above 1e-9 N m.
    np.testing.assert_allclose(watched.log.tau[:watched.log.n], plain.log.tau[:plain.log.n],
                               rtol=0.0, atol=1e-9)
    assert not view.running


@pytest.mark.slow
def test_a_display_that_does_not_answer_is_named(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setenv("DISPLAY", ":987")  # no X server answers there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    out = tmp_path / "run"
    assert main(["wipe", "--view", "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "GLFW cannot open a window on this display (DISPLAY=':987'" in err
    assert "nothing has moved" in err
    assert not (out / "log.npz").exists()


@pytest.mark.slow
@pytest.mark.skipif(_web_view_ready() is not None, reason=f"no web view here: "
                                                          f"{_web_view_ready()}")
def test_cli_runs_with_the_web_view(monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    config = tmp_path / "short.toml"
    config.write_text("[task]\nlaps = 1\nlap_duration_s = 2.0\n[run]\nmax_duration_s = 1.0\n")
    out = tmp_path / "run"
    code = main(["wipe", "--view", "--view-port", "0", "--config", str(config), "--out",
                 str(out), "--no-figures"])
    captured = capsys.readouterr()
    assert code == 1, captured.err  # the 1 s bound ends the task before it completes
    assert "live view: http://127.0.0.1:" in captured.out
    assert (out / "log.npz").is_file()


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("Xvfb") is None,
                    reason="no Xvfb here (apt-get install xvfb) to give the window a display")
def test_the_window_view_on_a_virtual_display(monkeypatch: pytest.MonkeyPatch) -> None:
    from PIL import ImageGrab

    from qpwipe.apps.wipe.job import run_wipe

    display = f":{400 + os.getpid() % 500}"
    server = subprocess.Popen(["Xvfb", display, "-screen", "0", "800x600x24", "-nolisten",
                               "tcp"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(1.0)
        monkeypatch.setenv("DISPLAY", display)
        scenario = scenario_from_dict({"task": {"laps": 1, "lap_duration_s": 2.0},
                                       "run": {"max_duration_s": 6.0}})
        with LiveView("auto", startup_timeout_s=120.0) as view:
            view.open(scenario)
            assert view.mode == "window" and view.url is None
            result = run_wipe(scenario, out_dir=None, figures=False, view=view)
            assert view.published >= 1 and view.running
            deadline = time.monotonic() + 30.0
            blue = 0
            while time.monotonic() < deadline and blue < 200:  # the ink, drawn on the board
                time.sleep(0.5)
                shot = np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB")).astype(int)
                r, g, b = shot[..., 0], shot[..., 1], shot[..., 2]
                blue = int(np.count_nonzero((b > 70) & (b > 2 * r) & (b > g + 40)))
            assert blue >= 200, "no ink seen in the window"
        assert not view.running  # closed with the block
        assert result.log.n > 0
    finally:
        server.terminate()
        server.wait(10)
