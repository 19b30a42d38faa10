"""The live view's child process: ``python -m qpwipe.apps.render.live_server JOB.json``.

It reads the states the parent's feeder thread copies into shared memory
(:mod:`qpwipe.apps.render.live`) and draws them: in MuJoCo's passive viewer (``window``) or
offscreen, as JPEG frames served over HTTP on 127.0.0.1 (``web``). Once ready it runs at
nice 19, with Mesa's software renderer on one thread, so that on a busy machine it takes mostly
CPU time the control loop leaves; it ends when the parent sets the stop
slot, when the parent process is gone, or when the window is closed.

The first line on stdout is the parent's answer: ``{"ready": true, "url": ..., "gl": ...}`` or
``{"error": "..."}``.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from multiprocessing import resource_tracker, shared_memory
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.render.live import (
    ATTACHED,
    BLOCK_SLOTS,
    HEADER_SLOTS,
    N_CELLS,
    RING_HEAD,
    RING_POINTS,
    STOP,
    UPDATES,
    ViewState,
    read_state,
)

_PATH_STEP_M = 0.006


def _tenths(value: float) -> float:
    """``value`` rounded to 0.1, without a minus sign on zero."""
    return round(float(value), 1) + 0.0
_PAGE = (b"<!doctype html><html><head><meta charset='utf-8'><title>qpwipe live view</title>"
         b"</head><body style='margin:0;background:#222'>"
         b"<img src='/stream.mjpg' style='display:block;margin:auto;max-width:100%'>"
         b"</body></html>")


def _attach_shm(name: str) -> shared_memory.SharedMemory:
    shm = shared_memory.SharedMemory(name=name)
    # The parent owns the block: this process's tracker must not unlink it at exit.
    with contextlib.suppress(Exception):
        resource_tracker.unregister(shm._name, "shared_memory")  # type: ignore[attr-defined]
    return shm


class _Scene:
    """The run's MuJoCo scene, the arm set from each state, with the ink, the reference's
    trail and its current point as user geoms (the drawing of
    :mod:`qpwipe.apps.render.video_scene`)."""

    def __init__(self, scenario_path: str, width: int, height: int) -> None:
        import mujoco

        from qpwipe.apps.render.video_scene import scene_model_for
        from qpwipe.apps.scenario import load_scenario
        from qpwipe.behaviours.wiping import Phase
        from qpwipe.robot.model import ARM_JOINT_NAMES

        self.scenario = load_scenario(scenario_path)
        self.model = scene_model_for(self.scenario.scene, width, height)
        self.data = mujoco.MjData(self.model)
        self.qpos_adr = [int(self.model.jnt_qposadr[mujoco.mj_name2id(
            self.model, mujoco.mjtObj.mjOBJ_JOINT, name)]) for name in ARM_JOINT_NAMES]
        self.phase_names = [p.name for p in Phase]
        self.ink: Any = None
        self.ink_block: NDArray[np.float64] | None = None
        self._ink_shm: shared_memory.SharedMemory | None = None
        self.trail: list[NDArray[np.float64]] = []
        self.normal = np.array([0.0, 0.0, 1.0])
        self.center = np.zeros(3)
        self.attached = 0.0
        mujoco.mj_forward(self.model, self.data)

    def attach(self, attach_path: str, generation: float) -> None:
        from qpwipe.apps.render.run_record import InkRecord
        from qpwipe.apps.render.video_scene import InkDrawer

        with np.load(attach_path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
        self.center = np.asarray(arrays["board_center"], dtype=float)
        rotation = np.asarray(arrays["board_rotation"], dtype=float)
        self.normal = rotation[:, 2].copy()
        self.ink = None
        if "ink_shm" in arrays:
            self._ink_shm = _attach_shm(str(arrays["ink_shm"]))
            cells = np.asarray(arrays["ink_cells_xy"], dtype=float)
            self.ink_block = np.ndarray((len(cells),), dtype=np.float64,
                                        buffer=self._ink_shm.buf)
            record = InkRecord(cells, float(arrays["ink_cell_m"]), self.ink_block.copy())
            self.ink = InkDrawer(record, self.center, rotation)
        self.trail = []
        self.attached = generation

    def add_trail(self, points: NDArray[np.float64]) -> None:
        """Extend the reference's trail with ``points`` [m, base frame], ``_PATH_STEP_M``
        apart at least."""
        for p in points:
            if not self.trail or float(np.linalg.norm(p - self.trail[-1])) >= _PATH_STEP_M:
                self.trail.append(p.copy())

    def set_state(self, state: ViewState) -> None:
        import mujoco

        self.data.qpos[self.qpos_adr] = state.q
        mujoco.mj_kinematics(self.model, self.data)
        if self.ink is not None and self.ink_block is not None:
            self.ink.set_wiped_t(self.ink_block)

    def decorate(self, scene: Any, state: ViewState | None, line_px: float) -> None:
        """Add the ink, the reference's trail and point to ``scene`` (after MuJoCo's own)."""
        from qpwipe.apps.render.video_scene import _draw_marker, _draw_path

        if self.ink is not None:
            self.ink.draw(scene, math.inf)
        if len(self.trail) >= 2:
            points = np.array(self.trail)
            height = (points - self.center) @ self.normal
            points = points + np.outer(np.maximum(height, 0.0015) - height, self.normal)
            _draw_path(scene, np.stack([points[:-1], points[1:]], axis=1), line_px)
        if state is not None:
            _draw_marker(scene, state.p_des)

    def overlay(self, state: ViewState | None) -> tuple[str, str]:
        if state is None:
            return "qpwipe", "waiting for the run"
        phase = (self.phase_names[state.phase] if 0 <= state.phase < len(self.phase_names)
                 else str(state.phase))
        values = [f"{state.t_s:6.2f} s" + ("  (run ended)" if state.done else ""), phase,
                  f"{_tenths(state.f_meas_n):5.1f} N  (desired {_tenths(state.f_des_n):4.1f} N)",
                  f"{state.error_mm:5.2f} mm in plane",
                  "n/a" if state.coverage is None else f"{100.0 * state.coverage:5.1f} %"]
        return "time\nphase\nforce\nerror\ncoverage", "\n".join(values)

    def max_user_geoms(self) -> int:
        return (self.ink.n_cells if self.ink is not None else 0) + 4000


class _Frames:
    """The latest JPEG frame and state, shared with the HTTP handlers."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.jpeg: bytes | None = None
        self.count = 0
        self.state: dict[str, Any] = {"seq": 0, "frames": 0}

    def publish(self, jpeg: bytes, state: dict[str, Any]) -> None:
        with self.cond:
            self.jpeg = jpeg
            self.count += 1
            self.state = {**state, "frames": self.count}
            self.cond.notify_all()

    def wait_newer(self, count: int, timeout_s: float) -> tuple[bytes | None, int]:
        with self.cond:
            self.cond.wait_for(lambda: self.count > count, timeout_s)
            return self.jpeg, self.count


def _handler(frames: _Frames, stopping: threading.Event) -> type[BaseHTTPRequestHandler]:
    class Handler(BaseHTTPRequestHandler):
        def log_message(self, format: str, *args: Any) -> None:
            return

        def _send(self, body: bytes, kind: str) -> None:
            self.send_response(200)
            self.send_header("Content-Type", kind)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:
            path = self.path.split("?", 1)[0]
            if path == "/":
                self._send(_PAGE, "text/html; charset=utf-8")
            elif path == "/frame.jpg":
                jpeg, _ = frames.wait_newer(0, 10.0)
                if jpeg is None:
                    self.send_error(503, "no frame yet")
                else:
                    self._send(jpeg, "image/jpeg")
            elif path == "/state.json":
                with frames.cond:
                    body = json.dumps(frames.state).encode()
                self._send(body, "application/json")
            elif path == "/stream.mjpg":
                self.send_response(200)
                self.send_header("Content-Type", "multipart/x-mixed-replace; boundary=frame")
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                count = 0
                while not stopping.is_set():
                    jpeg, count = frames.wait_newer(count, 1.0)
                    if jpeg is None:
                        continue
                    try:
                        self.wfile.write(b"--frame\r\nContent-Type: image/jpeg\r\n"
                                         + f"Content-Length: {len(jpeg)}\r\n\r\n".encode()
                                         + jpeg + b"\r\n")
                    except OSError:
                        return
            else:
                self.send_error(404)

    return Handler


def _state_dict(state: ViewState | None, reference_points: int) -> dict[str, Any]:
    if state is None:
        return {"seq": 0}
    return {"seq": state.seq, "t": state.t_s, "phase": state.phase, "q": state.q.tolist(),
            "f_meas_n": state.f_meas_n, "error_mm": state.error_mm,
            "coverage": state.coverage, "done": state.done,
            "reference_points": reference_points}


class _Reader:
    """The shared block, read: the latest state, the stop slot, the parent's life."""

    def __init__(self, job: dict[str, Any]) -> None:
        self.shm = _attach_shm(job["shm"])
        self.header = np.ndarray((BLOCK_SLOTS,), dtype=np.float64, buffer=self.shm.buf)
        self.ring = self.header[HEADER_SLOTS:].reshape(RING_POINTS, 3)
        self.ring_read = 0
        self.parent_pid = int(job["parent_pid"])
        self.attach_path = str(job["attach"])
        self.period_s = 1.0 / float(job["rate_hz"])

    def should_stop(self) -> bool:
        return bool(self.header[STOP]) or os.getppid() != self.parent_pid

    def refresh(self, scene: _Scene) -> tuple[ViewState | None, bool]:
        """The latest state, applied to ``scene``; True when it is new."""
        generation = float(self.header[ATTACHED])
        if generation != scene.attached and Path(self.attach_path).is_file():
            scene.attach(self.attach_path, generation)
            if scene.ink is None and self.header[N_CELLS] > 0:
                return None, False
        if scene.attached == 0.0 or self.header[UPDATES] == 0.0:
            return None, False
        state = read_state(self.header)
        if state is None:
            return None, False
        head = int(self.header[RING_HEAD])
        if head < self.ring_read:  # a new run attached
            self.ring_read = 0
        start = max(self.ring_read, head - RING_POINTS)
        if head > start:
            slots = np.arange(start, head) % RING_POINTS
            scene.add_trail(self.ring[slots])
        self.ring_read = head
        scene.set_state(state)
        return state, True


def _serve_web(job: dict[str, Any], reader: _Reader, scene: _Scene) -> int:
    import mujoco
    from PIL import Image

    from qpwipe.apps.render.gl import GLUnavailable, open_context

    width, height = (int(v) for v in job["size"])
    context = None
    errors = []
    for platform in job["gl"]:
        try:
            context = open_context(platform, width, height)
            break
        except GLUnavailable as exc:
            errors.append(str(exc))
    if context is None:
        _answer({"error": "no headless OpenGL for the web view: " + "; ".join(errors)})
        return 2
    mjv = mujoco.MjvScene(scene.model, maxgeom=scene.model.ngeom + scene.max_user_geoms())
    option = mujoco.MjvOption()
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (0.4, 0.05, 0.25)
    cam.distance, cam.azimuth, cam.elevation = 1.4, 210.0, -30.0
    con = mujoco.MjrContext(scene.model, int(mujoco.mjtFontScale.mjFONTSCALE_100))
    mujoco.mjr_setBuffer(int(mujoco.mjtFramebuffer.mjFB_OFFSCREEN), con)
    rect = mujoco.MjrRect(0, 0, width, height)
    pixels = np.empty((height, width, 3), dtype=np.uint8)
    frames = _Frames()
    stopping = threading.Event()
    try:
        server = ThreadingHTTPServer(("127.0.0.1", int(job["port"])), _handler(frames, stopping))
    except OSError as exc:
        _answer({"error": f"the web view cannot listen on 127.0.0.1:{job['port']}: {exc}"})
        return 2
    server.daemon_threads = True
    thread = threading.Thread(target=server.serve_forever, kwargs={"poll_interval": 0.2},
                              daemon=True)
    thread.start()

    def draw(state: ViewState | None) -> None:
        mujoco.mjv_updateScene(scene.model, scene.data, option, None, cam,
                               int(mujoco.mjtCatBit.mjCAT_ALL), mjv)
        scene.decorate(mjv, state, max(1.0, height / 240.0))
        mujoco.mjr_render(rect, mjv, con)
        left, right = scene.overlay(state)
        mujoco.mjr_overlay(int(mujoco.mjtFont.mjFONT_NORMAL),
                           int(mujoco.mjtGridPos.mjGRID_TOPLEFT), rect, left, right, con)
        mujoco.mjr_readPixels(pixels, None, rect, con)
        buffer = io.BytesIO()
        Image.fromarray(pixels[::-1]).save(buffer, format="JPEG", quality=80)
        frames.publish(buffer.getvalue(), _state_dict(state, reader.ring_read))

    try:
        draw(None)
        _step_aside()
        _answer({"ready": True, "mode": "web", "gl": getattr(context, "platform", None)
                 or job["gl"][0], "url": f"http://127.0.0.1:{server.server_address[1]}/"})
        while not reader.should_stop():
            state, new = reader.refresh(scene)
            if new:
                draw(state)
            time.sleep(reader.period_s)
    finally:
        stopping.set()
        server.shutdown()
        server.server_close()
        con.free()
        context.free()
    return 0


def _serve_window(reader: _Reader, scene: _Scene) -> int:
    import glfw
    import mujoco
    import mujoco.viewer

    # MuJoCo's viewer ends the process when GLFW cannot start: ask GLFW first, to answer why.
    if not glfw.init():
        shown = ", ".join(f"{k}={os.environ.get(k, '')!r}" for k in ("DISPLAY",
                                                                      "WAYLAND_DISPLAY"))
        _answer({"error": f"GLFW cannot open a window on this display ({shown}); use --view "
                          "web for the browser view"})
        return 2
    try:
        handle = mujoco.viewer.launch_passive(scene.model, scene.data, show_left_ui=False,
                                              show_right_ui=False)
    except Exception as exc:  # GLFW raises several kinds without a usable display
        _answer({"error": f"MuJoCo's passive viewer did not open: {type(exc).__name__}: {exc}"})
        return 2
    cam = handle.cam  # the videos' view
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = (0.4, 0.05, 0.25)
    cam.distance, cam.azimuth, cam.elevation = 1.4, 210.0, -30.0
    _step_aside()
    _answer({"ready": True, "mode": "window", "gl": "glfw"})
    try:
        while handle.is_running() and not reader.should_stop():
            with handle.lock():
                state, new = reader.refresh(scene)
                if new:
                    user = handle.user_scn
                    user.ngeom = 0
                    scene.decorate(user, state, 2.0)
            # set_texts takes the viewer's lock itself (not re-entrant): outside the block
            if new and hasattr(handle, "set_texts"):
                left, right = scene.overlay(state)
                handle.set_texts((None, None, left, right))
            handle.sync()
            time.sleep(reader.period_s)
    finally:
        handle.close()
    return 0


def _step_aside() -> None:
    """From now on take mostly CPU time the control loop leaves: the lowest nice level (the
    start-up, before the parent's run, goes at the parent's level so that it is ready
    soon)."""
    with contextlib.suppress(OSError):
        os.nice(19 - os.nice(0))


def _answer(reply: dict[str, Any]) -> None:
    """The one line the parent reads; then stdout goes to /dev/null, so that nothing printed
    later can fill a pipe nobody reads."""
    sys.stdout.write(json.dumps(reply) + "\n")
    sys.stdout.flush()
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    os.close(devnull)


def main(job_path: str) -> int:
    """Entry of the child process; returns its exit status (2: the view could not open)."""
    job = json.loads(Path(job_path).read_text())
    try:
        reader = _Reader(job)
        scene = _Scene(job["scenario"], *(int(v) for v in job["size"]))
    except Exception as exc:  # the parent raises ViewUnavailable with it
        _answer({"error": f"{type(exc).__name__}: {exc}"})
        return 2
    if job["mode"] == "window":
        return _serve_window(reader, scene)
    return _serve_web(job, reader, scene)


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
