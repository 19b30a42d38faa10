"""The stiffness study's side-by-side video, on a shortened real study: written after the
runs from their traces, the impedance run on the left and the QP run on the right, each with
its actual path drawn; and the choice of runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from qpwipe.apps.render import gl
from qpwipe.apps.study.specs import RunOutcome, RunSpec
from qpwipe.apps.study.stiffness_video import VIDEO_NAME, pick_runs
from qpwipe.cli.study import main

imageio = pytest.importorskip("imageio.v2", reason="the video extra: pip install 'qpwipe[video]'")
pytest.importorskip("imageio_ffmpeg", reason="the video extra: pip install 'qpwipe[video]'")

PANEL = (320, 240)
SPEED = 4.0


def _frames(path: Path) -> tuple[dict[str, object], list[np.ndarray]]:
    reader = imageio.get_reader(str(path), format="ffmpeg")
    meta = reader.get_meta_data()
    frames = [np.asarray(f) for f in reader]
    reader.close()
    return meta, frames


def _green_pixels(panel: np.ndarray) -> int:
    """Pixels where green clearly dominates: the actual path's line (0.05, 0.55, 0.15) and
    the pad's felt (0.3, 0.62, 0.36), which is in every frame."""
    r, g, b = (panel[..., c].astype(int) for c in range(3))
    return int(np.count_nonzero((g > r + 20) & (g > b + 20)))


@pytest.mark.slow
@pytest.mark.skipif(not any(gl.library_found(p) for p in gl.GL_PLATFORMS),
                    reason="no headless OpenGL here: " + gl.missing_message([]))
def test_a_short_study_writes_the_impedance_and_qp_runs_side_by_side(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from qpwipe.apps.study.analysis import load_trace

    out = tmp_path / "study"
    code = main(["stiffness", "--values", "250", "--laps", "1", "--lap-duration", "2",
                 "--jobs", "2", "--no-figures", "--video-speed", str(SPEED),
                 "--video-size", f"{PANEL[0]}x{PANEL[1]}", "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert f"video: {out / VIDEO_NAME} (impedance_K250 | qp" in captured.out
    durations = [float(np.ptp(load_trace(out / key / "trace.npz")["t"]))
                 for key in ("impedance_K250", "qp")]
    meta, frames = _frames(out / VIDEO_NAME)
    assert meta["codec"] == "h264"
    assert meta["size"] == (2 * PANEL[0], PANEL[1])
    assert len(frames) == int(np.floor(max(durations) * 30 / SPEED + 1e-9)) + 1
    first, last = frames[0], frames[-1]
    left, right = last[:, :PANEL[0]], last[:, PANEL[0]:]
    # the two runs differ, and each panel's actual path is drawn by the end (beside the pad)
    assert np.mean(np.abs(left.astype(int) - right.astype(int))) > 1.0
    for panel in (slice(0, PANEL[0]), slice(PANEL[0], 2 * PANEL[0])):
        assert _green_pixels(last[:, panel]) > _green_pixels(first[:, panel]) + 100


def _outcome(key: str, controller: str, k: float | None, with_q: bool = True) -> RunOutcome:
    trace = {"t": np.zeros(3), **({"q": np.zeros((3, 7))} if with_q else {})}
    return RunOutcome(RunSpec(key, controller, stiffness=k), "ok", {"completed": True}, {},
                      trace)


def test_the_middle_stiffness_goes_against_the_qp_run() -> None:
    runs = [_outcome(f"impedance_K{k:g}", "impedance", k) for k in (270.0, 230.0, 250.0)]
    qp = _outcome("qp", "qp", None)
    chosen = pick_runs([*runs, qp])
    assert not isinstance(chosen, str)
    assert [o.spec.key for o in chosen] == ["impedance_K250", "qp"]


def test_runs_without_joint_positions_give_a_reason() -> None:
    chosen = pick_runs([_outcome("impedance_K250", "impedance", 250.0),
                        _outcome("qp", "qp", None, with_q=False)])
    assert chosen == "no video: the QP run with a trace of its joint positions is missing"
