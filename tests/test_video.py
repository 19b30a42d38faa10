"""The video of a run: the log's ink record, the mp4 decoded back (frame count, size, codec,
frames changing, ink disappearing), the child-process path, and the errors."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from qpwipe.apps.render import gl
from qpwipe.apps.render.run_record import frame_indices, load_run
from qpwipe.apps.render.video import CameraView, _render_in_child, render_video
from qpwipe.behaviours.wiping import Phase
from qpwipe.errors import QpwipeValueError

imageio = pytest.importorskip("imageio.v2", reason="the video extra: pip install 'qpwipe[video]'")
pytest.importorskip("imageio_ffmpeg", reason="the video extra: pip install 'qpwipe[video]'")
if not any(gl.library_found(p) for p in gl.GL_PLATFORMS):
    pytest.skip("no headless OpenGL on this machine: " + gl.missing_message([]),
                allow_module_level=True)

SIZE = (320, 240)


def _frames(path):
    reader = imageio.get_reader(str(path), format="ffmpeg")
    meta = reader.get_meta_data()
    frames = [np.asarray(f) for f in reader]
    reader.close()
    return meta, frames


def _ink_pixels(frame: np.ndarray) -> int:
    """Pixels of the ink's blue (0.12, 0.18, 0.55, shaded), which nothing else in the scene has."""
    r, g, b = (frame[..., c].astype(int) for c in range(3))
    return int(np.count_nonzero((b > 70) & (b > 2 * r) & (b > g + 40)))


@pytest.fixture(scope="module")
def video(short_wipe_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("video") / "run.mp4"
    report = render_video(short_wipe_run, out, fps=30, speed=1.0, size=SIZE, progress=False)
    return report, out


def test_the_log_records_when_each_cell_was_wiped(short_wipe_run) -> None:
    # Every wiped cell was under the pad (the logged tool point, Pinocchio's, within the pad
    # radius plus half a cell) while it pressed, at the cycle its time names; every cell never
    # wiped stayed outside the pad whenever the pad pressed.
    record = load_run(short_wipe_run)
    metrics = json.loads((short_wipe_run / "metrics.json").read_text())
    ink = record.ink
    assert ink is not None and not ink.estimated
    wiped = ~np.isnan(ink.wiped_t)
    assert np.count_nonzero(wiped) / len(wiped) == pytest.approx(metrics["coverage"])
    assert 0.3 < metrics["coverage"] < 0.95  # the short run wipes part of the ink
    a = record.arrays
    local = (a["p_act"] - record.board_center) @ record.board_rotation
    pad_r = record.scenario.scene.pad.radius_m
    tol = 0.5 * ink.cell_m * math.sqrt(2) + 1e-3
    # the row whose state the wiping step produced (the last step's state is not logged)
    rows = np.minimum(np.searchsorted(a["t"], ink.wiped_t[wiped] - 1e-9), len(a["t"]) - 1)
    dist = np.hypot(*(ink.cells_xy[wiped] - local[rows, :2]).T)
    assert np.all(dist <= pad_r + tol), dist.max()
    assert np.all(np.isin(a["phase"][rows], [int(Phase.DESCEND), int(Phase.WIPE)]))
    pressing = a["f_meas"] >= record.scenario.scene.wipe_force_threshold_n + 0.5
    for cell in ink.cells_xy[~wiped][::7]:
        d = np.hypot(*(local[pressing, :2] - cell).T)
        assert d.min() > pad_r - tol


@pytest.mark.slow
def test_video_decodes_with_the_expected_frames(video, short_wipe_run) -> None:
    report, out = video
    record = load_run(short_wipe_run)
    expected = math.floor(record.duration_s * 30 + 1e-9) + 1
    assert report.frames == expected == len(frame_indices(record.t, 30, 1.0))
    assert report.gl in gl.GL_PLATFORMS and report.width == SIZE[0]
    meta, frames = _frames(out)
    assert len(frames) == expected
    assert all(f.shape == (SIZE[1], SIZE[0], 3) for f in frames)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert meta["fps"] == pytest.approx(30.0)


@pytest.mark.slow
def test_frames_change_and_the_ink_disappears(video) -> None:
    _, out = video
    _, frames = _frames(out)
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert np.mean(np.abs(first - last)) > 2.0  # the arm moved, the ink went
    diffs = [np.mean(np.abs(frames[k + 1].astype(int) - frames[k].astype(int)))
             for k in range(0, len(frames) - 1, 10)]
    assert np.count_nonzero(np.array(diffs) > 0.05) >= len(diffs) // 2
    start, end = _ink_pixels(frames[0]), _ink_pixels(frames[-1])
    assert start > 300, start  # the annulus is on screen
    assert end < 0.6 * start, (start, end)


@pytest.mark.slow
def test_speed_shortens_the_video(short_wipe_run, tmp_path) -> None:
    report = render_video(short_wipe_run, tmp_path / "fast.mp4", fps=10, speed=3.0,
                          size=(64, 48), progress=False)
    record = load_run(short_wipe_run)
    assert report.frames == math.floor(record.duration_s * 10 / 3.0 + 1e-9) + 1
    _, frames = _frames(tmp_path / "fast.mp4")
    assert len(frames) == report.frames and frames[0].shape == (48, 64, 3)


@pytest.mark.slow
def test_a_child_process_renders_with_mujoco_gl_set_first(short_wipe_run, tmp_path) -> None:
    record = load_run(short_wipe_run)
    platform = next(p for p in gl.GL_PLATFORMS if gl.library_found(p))
    report = _render_in_child(record, tmp_path / "child.mp4", platform, 10, 2.0, (64, 48),
                              CameraView(), False)
    assert report.child_process and report.gl == platform
    _, frames = _frames(tmp_path / "child.mp4")
    assert len(frames) == report.frames == math.floor(record.duration_s * 5 + 1e-9) + 1


def test_no_headless_gl_names_the_missing_libraries(short_wipe_run, tmp_path,
                                                    monkeypatch) -> None:
    monkeypatch.setattr(gl, "library_found", lambda platform: False)
    with pytest.raises(gl.RenderError, match=r"libEGL.*libOSMesa"):
        render_video(short_wipe_run, tmp_path / "x.mp4", size=(64, 48), progress=False)
    assert not (tmp_path / "x.mp4").exists()
    with pytest.raises(gl.RenderError, match="gl must be one of"):
        render_video(short_wipe_run, tmp_path / "x.mp4", gl="glx", progress=False)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"fps": 0}, "fps"), ({"speed": -1.0}, "speed"), ({"size": (65, 48)}, "size"),
])
def test_bad_arguments_are_named(short_wipe_run, tmp_path, kwargs, match) -> None:
    with pytest.raises(QpwipeValueError, match=match):
        render_video(short_wipe_run, tmp_path / "x.mp4", progress=False, **kwargs)


def test_a_folder_without_a_log_is_rejected(tmp_path) -> None:
    with pytest.raises(QpwipeValueError, match=r"no log\.npz"):
        render_video(tmp_path, tmp_path / "x.mp4", progress=False)
