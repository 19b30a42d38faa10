"""Replaying run folders: ``qpwipe replay`` on a saved run, a robot run (no ink), an old log
(ink replayed from the tool path), and ``qpwipe wipe --video`` keeping the run's files when the
rendering fails."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest

from qpwipe.apps.render import gl
from qpwipe.apps.render.run_record import load_run
from qpwipe.apps.scenario import load_scenario, scenario_to_toml
from qpwipe.cli import main as cli_main

imageio = pytest.importorskip("imageio.v2", reason="the video extra: pip install 'qpwipe[video]'")
pytest.importorskip("imageio_ffmpeg", reason="the video extra: pip install 'qpwipe[video]'")
if not any(gl.library_found(p) for p in gl.GL_PLATFORMS):
    pytest.skip("no headless OpenGL on this machine: " + gl.missing_message([]),
                allow_module_level=True)

SHORT_TOML = """
[task]
laps = 1
lap_duration_s = 2.0
force_ramp_s = 0.2
done_hold_s = 0.1
descend_speed_m_s = 0.03
hover_height_m = 0.01
approach_velocity_m_s = 0.5
approach_acceleration_m_s2 = 2.0

[run]
max_duration_s = 1.0

[output]
video_size = [64, 48]
video_fps = 10
"""


def _frame_count(path) -> int:
    reader = imageio.get_reader(str(path), format="ffmpeg")
    n = sum(1 for _ in reader)
    reader.close()
    return n


@pytest.mark.slow
def test_replay_of_a_saved_run_writes_a_video(short_wipe_run, tmp_path, capsys) -> None:
    out = tmp_path / "replay.mp4"
    code = cli_main(["replay", str(short_wipe_run), "--video", str(out), "--size", "64x48",
                     "--fps", "10", "--speed", "2"])
    assert code == 0, capsys.readouterr().err
    record = load_run(short_wipe_run)
    assert _frame_count(out) == math.floor(record.duration_s * 10 / 2 + 1e-9) + 1
    assert "MUJOCO_GL=" in capsys.readouterr().out


@pytest.mark.slow
def test_a_robot_run_replays_from_its_joint_states(short_wipe_run, tmp_path, capsys) -> None:
    # A robot run's folder: a franka scenario and a log without ink; the logged joint states
    # drive the model, and the default output is DIR/run.mp4.
    robot_run = tmp_path / "robot_run"
    robot_run.mkdir()
    with np.load(short_wipe_run / "log.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if not k.startswith("ink_")}
    np.savez(robot_run / "log.npz", **arrays)
    scenario = load_scenario(short_wipe_run / "scenario.toml").replace("run", backend="franka")
    (robot_run / "scenario.toml").write_text(scenario_to_toml(scenario))
    record = load_run(robot_run)
    assert record.ink is None
    code = cli_main(["replay", str(robot_run), "--size", "64x48", "--fps", "5"])
    assert code == 0, capsys.readouterr().err
    assert _frame_count(robot_run / "run.mp4") == math.floor(record.duration_s * 5 + 1e-9) + 1


def test_an_old_sim_log_gets_its_ink_replayed_from_the_tool_path(short_wipe_run,
                                                                tmp_path) -> None:
    old = tmp_path / "old_run"
    shutil.copytree(short_wipe_run, old)
    with np.load(old / "log.npz") as npz:
        arrays = {k: npz[k] for k in npz.files if not k.startswith("ink_")}
    np.savez(old / "log.npz", **arrays)
    recorded = load_run(short_wipe_run).ink
    estimated = load_run(old).ink
    assert recorded is not None and estimated is not None and estimated.estimated
    np.testing.assert_allclose(estimated.cells_xy, recorded.cells_xy)
    same = np.isnan(estimated.wiped_t) == np.isnan(recorded.wiped_t)
    assert np.mean(same) > 0.97  # the logged force and tool point, not the sim's own
    both = ~np.isnan(estimated.wiped_t) & ~np.isnan(recorded.wiped_t)
    assert np.median(np.abs(estimated.wiped_t[both] - recorded.wiped_t[both])) <= 2e-3


def test_replay_of_a_folder_that_is_no_run_fails_clearly(tmp_path, capsys) -> None:
    assert cli_main(["replay", str(tmp_path)]) == 2
    assert "no log.npz" in capsys.readouterr().err


@pytest.mark.slow
def test_wipe_with_video_writes_it_and_records_it(tmp_path, capsys) -> None:
    config = tmp_path / "short.toml"
    config.write_text(SHORT_TOML)
    out = tmp_path / "run"
    code = cli_main(["wipe", "--config", str(config), "--out", str(out), "--video",
                     "--no-figures"])
    captured = capsys.readouterr()
    assert code == 1, captured.err  # the 1 s run stops before the task is done
    metrics = json.loads((out / "metrics.json").read_text())
    video = metrics["render"]["video"]
    assert video["frames"] == _frame_count(out / "run.mp4") == 10 * 1 + 1
    assert "video: " in captured.out


@pytest.mark.slow
def test_a_failed_render_keeps_the_run_and_exits_3(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.setattr(gl, "library_found", lambda platform: False)
    config = tmp_path / "short.toml"
    config.write_text(SHORT_TOML.replace("max_duration_s = 1.0", "max_duration_s = 0.0"))
    out = tmp_path / "run"
    code = cli_main(["wipe", "--config", str(config), "--out", str(out), "--video",
                     "--no-figures"])
    captured = capsys.readouterr()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["completed"], metrics.get("fault_reason")
    assert code == 3
    assert "libEGL" in metrics["render"]["video"]["error"]
    assert "video failed" in captured.err and "libOSMesa" in captured.err
    assert (out / "log.npz").is_file() and not (out / "run.mp4").exists()
    # the log is whole: a replay still works once the renderer is back
    monkeypatch.undo()
    assert cli_main(["replay", str(out), "--size", "64x48", "--fps", "2"]) == 0
