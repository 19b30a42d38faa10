"""The Rerun recording of a run, read back with rerun's own reader: the entities, the rows, and
the logged poses against MuJoCo's kinematics of the same logged joint states."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from qpwipe.apps.render.rerun_export import LINKS, TIMELINE, write_rerun
from qpwipe.apps.render.run_record import load_run
from qpwipe.backends.mujoco.scene import build_scene
from qpwipe.robot.model import TOOL_FRAME

pytest.importorskip("rerun", reason="rerun-sdk is not installed (the viz extra: "
                                    "pip install 'qpwipe[viz]')")
chunk_api = pytest.importorskip("rerun.chunk", reason="this rerun-sdk has no rerun.chunk "
                                                      "reader (0.46 or later reads .rrd files)")


@pytest.fixture(scope="module")
def recording(short_wipe_run, tmp_path_factory):
    out = tmp_path_factory.mktemp("rerun") / "run.rrd"
    report = write_rerun(short_wipe_run, out)
    chunks = chunk_api.RrdReader(out).store().stream().to_chunks()
    return report, chunks


def _columns(chunks, entity: str, component: str):
    """(times [s], values) of one component of one entity, over its temporal chunks."""
    times, values = [], []
    for chunk in chunks:
        if chunk.entity_path != "/" + entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        names = batch.schema.names
        if component not in names:
            continue
        times.append(np.asarray(batch.column(names.index(TIMELINE)).cast("int64")) * 1e-9)
        values.extend(batch.column(names.index(component)).to_pylist())
    order = np.argsort(np.concatenate(times))
    return np.concatenate(times)[order], [values[i] for i in order]


def test_the_recording_holds_the_expected_entities(recording, short_wipe_run) -> None:
    report, chunks = recording
    found = {c.entity_path.lstrip("/") for c in chunks}
    expected = {"joints/q", "joints/dq", "joints/tau", "force/measured", "force/desired",
                "force/f_ext", "tracking/error_mm", "phase", "events/phase", "coverage",
                "world/board", "world/board/ink", "world/tool/desired", "world/tool/actual",
                "world/tool/desired_path", "world/tool/actual_path",
                f"world/robot/{TOOL_FRAME}/pad",
                *(f"world/robot/{name}" for name in LINKS)}
    assert expected <= found, expected - found
    assert set(report.entities) <= found
    meshes = [c for c in chunks if c.is_static and "Asset3D:blob" in
              c.to_record_batch().schema.names]
    assert len(meshes) == 9  # link0..link7 and the hand: example-robot-data's STL meshes
    record = load_run(short_wipe_run)
    t, q = _columns(chunks, "joints/q", "Scalars:scalars")
    assert len(t) == report.cycles == len(record.t)
    np.testing.assert_allclose(np.array(q), record.arrays["q"], atol=0.0)
    np.testing.assert_allclose(t, record.t, atol=1e-9)


def test_link_poses_match_mujoco_kinematics_of_the_logged_q(recording, short_wipe_run) -> None:
    # Pinocchio's FK wrote the poses; MuJoCo's scene, built from the same URDF, checks them.
    _, chunks = recording
    record = load_run(short_wipe_run)
    model, info = build_scene(record.scenario.scene)
    data = mujoco.MjData(model)
    t, translation = _columns(chunks, f"world/robot/{TOOL_FRAME}", "Transform3D:translation")
    _, link7 = _columns(chunks, "world/robot/panda_link7", "Transform3D:translation")
    assert len(t) > 100
    body7 = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "panda_link7")
    for k in range(0, len(t), len(t) // 20):
        i = int(np.argmin(np.abs(record.t - t[k])))
        data.qpos[list(info.qpos_adr)] = record.arrays["q"][i]
        mujoco.mj_kinematics(model, data)
        np.testing.assert_allclose(np.ravel(translation[k]), data.site_xpos[info.tool_site_id],
                                   atol=1e-5)
        np.testing.assert_allclose(np.ravel(link7[k]), data.xpos[body7], atol=1e-5)


def test_the_ink_snapshots_lose_cells_as_the_log_says(recording, short_wipe_run) -> None:
    _, chunks = recording
    record = load_run(short_wipe_run)
    t, points = _columns(chunks, "world/board/ink", "Points3D:positions")
    counts = np.array([len(p) for p in points])
    logged_t = record.t[np.searchsorted(record.t, t - 1e-6)]  # the cycles' exact times
    expected = [int(np.count_nonzero(record.ink.remaining(float(ti)))) for ti in logged_t]
    np.testing.assert_array_equal(counts, expected)
    assert counts[0] == len(record.ink.cells_xy) and counts[-1] < counts[0]


def test_without_rerun_the_error_names_the_extra(short_wipe_run, tmp_path, monkeypatch) -> None:
    import builtins

    from qpwipe.apps.render.gl import RenderError

    real_import = builtins.__import__

    def no_rerun(name, *args, **kwargs):
        if name == "rerun" or name.startswith("rerun."):
            raise ImportError("No module named 'rerun'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_rerun)
    with pytest.raises(RenderError, match=r"qpwipe\[viz\]"):
        write_rerun(short_wipe_run, tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()
