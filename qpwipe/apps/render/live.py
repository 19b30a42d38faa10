"""The live view of a run (``qpwipe wipe --view``), fed from outside the 1 kHz cycle.

The control loop does nothing for the view. The run's :class:`~qpwipe.apps.wipe.log.WipeLog`
is preallocated and a row is complete once the log's count ``n`` has passed it, so a feeder
thread reads the latest row ``rate_hz`` times a second (30 by default), as the log stream's
writer does, and copies it into a small shared-memory block: time, phase, ``q``, the
reference point, the forces, the in-plane tracking error, the coverage, and the ink's
first-wiped times, and the reference point of every 20th cycle since the last copy (a ring
the view draws the path from). A copy is 12-25 microseconds of Python under the GIL, 30 times
a second; the torques the loop computes never depend on it. A child process (``python -m
qpwipe.apps.render.live_server``, at nice 19 once ready, its software renderer on one thread,
so that it takes mostly CPU time the control loop leaves) reads the block and draws the scene:

* ``window``: MuJoCo's passive viewer (``mujoco.viewer.launch_passive``), where a display
  exists (``DISPLAY`` or ``WAYLAND_DISPLAY`` set);
* ``web``: frames rendered offscreen (EGL or OSMesa, :mod:`qpwipe.apps.render.gl`), encoded as
  JPEG (Pillow, the ``view`` extra) and served as an MJPEG stream by a small HTTP server bound
  to 127.0.0.1 only: ``/`` (a page), ``/stream.mjpg``, ``/frame.jpg`` (the latest frame) and
  ``/state.json`` (the latest state the view read).

:func:`choose_mode` picks the mode and names the missing piece when neither can work, so
``qpwipe wipe --view`` fails before anything moves.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import select
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from multiprocessing import shared_memory
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from qpwipe.apps.render.gl import (
    RenderError,
    child_environment,
    install_hint,
    library_found,
    platforms,
)
from qpwipe.errors import QpwipeValueError

if TYPE_CHECKING:
    from qpwipe.apps.scenario import Scenario
    from qpwipe.apps.wipe.log import WipeLog
    from qpwipe.backends.mujoco.ink import InkGrid

VIEW_MODES = ("auto", "window", "web")
"""What ``--view`` accepts: ``auto`` is ``window`` with a display, else ``web``."""

# The shared block: float64 slots.
SEQ, STOP, ATTACHED, T, PHASE = 0, 1, 2, 3, 4
Q = slice(5, 12)
P_DES = slice(12, 15)
F_MEAS, F_DES, ERROR_MM, COVERAGE, N_CELLS, DONE, UPDATES = 15, 16, 17, 18, 19, 20, 21
RING_HEAD = 22
HEADER_SLOTS = 24
RING_POINTS = 512
"""Reference points [m, base frame] the ring after the header holds (the view's trail)."""
TRAIL_EVERY = 20
"""Cycles between two reference points put in the ring (20 ms at 1 kHz)."""
BLOCK_SLOTS = HEADER_SLOTS + 3 * RING_POINTS


class ViewUnavailable(RenderError):
    """The live view cannot open here; the message names the missing piece."""


def has_display(environ: dict[str, str] | None = None) -> bool:
    """True when a window can open: ``DISPLAY`` or ``WAYLAND_DISPLAY`` is set."""
    env = os.environ if environ is None else environ
    return bool(env.get("DISPLAY") or env.get("WAYLAND_DISPLAY"))


def web_missing(gl: str | None = None) -> list[str]:
    """What the web view lacks here (empty: it can run): Pillow, a headless OpenGL library."""
    missing = []
    try:
        import PIL.Image  # noqa: F401
    except ImportError:
        missing.append("Pillow, to encode the frames (pip install 'qpwipe[view]')")
    if not any(library_found(p) for p in platforms(gl)):
        missing.append("a headless OpenGL library: " + " or ".join(
            install_hint(p) for p in platforms(gl)))
    return missing


def choose_mode(mode: str = "auto", environ: dict[str, str] | None = None,
                gl: str | None = None) -> str:
    """The view mode to open: ``"window"`` or ``"web"``.

    Args:
        mode: ``"auto"`` (a window where a display exists, else the web view), ``"window"``
            or ``"web"``.
        environ: The environment to look for a display in (default: this process's).
        gl: The web view's headless platform (default: ``MUJOCO_GL``, else EGL, then OSMesa).

    Raises:
        QpwipeValueError: ``mode`` is not one of :data:`VIEW_MODES`.
        ViewUnavailable: the mode cannot work here (the message names what is missing).
    """
    if mode not in VIEW_MODES:
        raise QpwipeValueError(f"view must be one of {VIEW_MODES}, got {mode!r}")
    display = has_display(environ)
    if mode == "window" or (mode == "auto" and display):
        if not display:
            raise ViewUnavailable("--view window needs a display: DISPLAY and WAYLAND_DISPLAY "
                                  "are unset (use --view web for the browser view)")
        return "window"
    missing = web_missing(gl)
    if missing:
        lead = ("no display (DISPLAY and WAYLAND_DISPLAY unset) and " if mode == "auto"
                else "")
        raise ViewUnavailable(f"--view: {lead}the web view needs " + "; ".join(missing))
    return "web"


@dataclass(frozen=True)
class ViewState:
    """One state as the view reads it from the shared block."""

    seq: int
    t_s: float
    phase: int
    q: NDArray[np.float64]
    p_des: NDArray[np.float64]
    f_meas_n: float
    f_des_n: float
    error_mm: float
    coverage: float | None
    done: bool


def read_state(header: NDArray[np.float64], tries: int = 100) -> ViewState | None:
    """The latest consistent state in ``header`` (a seqlock: the writer makes ``seq`` odd
    while it writes); None before the first state or when every try met a write."""
    for _ in range(tries):
        seq = header[SEQ]
        if seq == 0.0 or int(seq) % 2 == 1:
            time.sleep(0.0005)
            continue
        block = header[:HEADER_SLOTS].copy()
        if header[SEQ] == seq:
            cov = float(block[COVERAGE])
            return ViewState(int(seq), float(block[T]), int(block[PHASE]), block[Q].copy(),
                             block[P_DES].copy(), float(block[F_MEAS]), float(block[F_DES]),
                             float(block[ERROR_MM]), None if math.isnan(cov) else cov,
                             bool(block[DONE]))
    return None


class _Feeder:
    """The thread that copies the log's latest row into the shared block."""

    def __init__(self, header: NDArray[np.float64], ink_block: NDArray[np.float64] | None,
                 log: WipeLog, normal: NDArray[np.float64], ink: InkGrid | None,
                 rate_hz: float) -> None:
        self.header = header
        self.ink_block = ink_block
        self.log = log
        self.normal = normal
        self.ink = ink
        self.period_s = 1.0 / rate_hz
        self.published = 0
        self._last_row = -1
        self._next_trail_row = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="qpwipe-live-view",
                                        daemon=True)
        self._err = np.zeros(3)
        # the inked cells' flat indices, in the order of InkGrid.cell_centers (row-major)
        self._ink_index = np.flatnonzero(ink.inked) if ink is not None else None

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(10.0)
        self.publish(done=True)

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.publish(done=False)

    def publish(self, done: bool) -> None:
        """Copy row ``n - 1`` into the block (nothing when no new row and not ``done``)."""
        log, h = self.log, self.header
        i = min(log.n, log.capacity) - 1
        if i < 0 or (i == self._last_row and not done):
            return
        self._last_row = i
        seq = h[SEQ]
        h[SEQ] = seq + 1.0  # odd: a write is under way
        h[T] = log.t[i]
        h[PHASE] = log.phase[i]
        h[Q] = log.q[i]
        h[P_DES] = log.p_des[i]
        h[F_MEAS] = log.f_meas[i]
        h[F_DES] = log.f_des[i]
        err = self._err
        np.subtract(log.p_des[i], log.p_act[i], out=err)
        err -= (err @ self.normal) * self.normal
        h[ERROR_MM] = 1e3 * math.sqrt(float(err @ err))
        h[COVERAGE] = log.coverage[i] if log.has_coverage else math.nan
        if self.ink is not None and self.ink_block is not None and self._ink_index is not None:
            np.take(self.ink.wiped_t.reshape(-1), self._ink_index, out=self.ink_block)
        if len(h) >= BLOCK_SLOTS:
            ring = h[HEADER_SLOTS:BLOCK_SLOTS].reshape(RING_POINTS, 3)
            head = int(h[RING_HEAD])
            row = self._next_trail_row
            while row <= i:
                ring[head % RING_POINTS] = log.p_des[row]
                head += 1
                row += TRAIL_EVERY
            self._next_trail_row = row
            h[RING_HEAD] = head
        h[DONE] = 1.0 if done else 0.0
        self.published += 1
        h[UPDATES] = self.published
        h[SEQ] = seq + 2.0


class LiveView:
    """A live view of one run in a child process (module docstring).

    Use: :meth:`open` before the run (the child starts; a view that cannot work raises
    :class:`ViewUnavailable` then, before anything moves), :meth:`attach` when the run's log
    exists (``run_wipe(view=...)`` does it), :meth:`detach` after the loop, :meth:`close` at
    the end.

    Args:
        mode: ``"auto"``, ``"window"`` or ``"web"`` (:func:`choose_mode`).
        port: The web view's TCP port on 127.0.0.1 (0: any free port).
        rate_hz: States copied per second, and the most frames drawn per second.
        size: The web view's frame size ``(width, height)`` [pixels].
        gl: The web view's headless OpenGL platform (default: ``MUJOCO_GL``, EGL, OSMesa).
        startup_timeout_s: How long the child may take to be ready [s].

    Attributes:
        mode: The mode opened (``"window"`` or ``"web"``), after :meth:`open`.
        url: The web view's address (``http://127.0.0.1:PORT/``), None for a window.
    """

    def __init__(self, mode: str = "auto", port: int = 8765, rate_hz: float = 30.0,
                 size: tuple[int, int] = (640, 480), gl: str | None = None,
                 startup_timeout_s: float = 60.0) -> None:
        if mode not in VIEW_MODES:
            raise QpwipeValueError(f"view must be one of {VIEW_MODES}, got {mode!r}")
        if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
            raise QpwipeValueError(f"view port must be an integer in [0, 65535], got {port!r}")
        if not (isinstance(rate_hz, int | float) and 1.0 <= rate_hz <= 120.0):
            raise QpwipeValueError(f"view rate_hz must be in [1, 120] Hz, got {rate_hz!r}")
        if (len(size) != 2 or not all(isinstance(v, int) and 16 <= v <= 4096 and v % 2 == 0
                                      for v in size)):
            raise QpwipeValueError(f"view size must be even integers in [16, 4096], "
                                   f"got {size!r}")
        self.requested = mode
        self.port = port
        self.rate_hz = float(rate_hz)
        self.size = (int(size[0]), int(size[1]))
        self.gl = gl
        self.startup_timeout_s = float(startup_timeout_s)
        self.mode: str | None = None
        self.url: str | None = None
        self.gl_used: str | None = None
        self._proc: subprocess.Popen[bytes] | None = None
        self._work: tempfile.TemporaryDirectory[str] | None = None
        self._shm: shared_memory.SharedMemory | None = None
        self._ink_shm: shared_memory.SharedMemory | None = None
        self._header: NDArray[np.float64] | None = None
        self._feeder: _Feeder | None = None

    @property
    def published(self) -> int:
        """States copied into the shared block so far."""
        return self._feeder.published if self._feeder is not None else 0

    def open(self, scenario: Scenario) -> LiveView:
        """Start the child process on ``scenario``'s scene and wait until it is ready.

        Raises:
            ViewUnavailable: no mode can work here, or the child could not open it (the
                message names the missing piece).
        """
        from qpwipe.apps.scenario import scenario_to_toml

        mode = choose_mode(self.requested, gl=self.gl)
        self._work = tempfile.TemporaryDirectory(prefix="qpwipe-view-")
        work = Path(self._work.name)
        (work / "scenario.toml").write_text(scenario_to_toml(scenario))
        self._shm = shared_memory.SharedMemory(create=True, size=8 * BLOCK_SLOTS)
        self._header = np.ndarray((BLOCK_SLOTS,), dtype=np.float64, buffer=self._shm.buf)
        self._header[:] = 0.0
        job = {"mode": mode, "shm": self._shm.name, "scenario": str(work / "scenario.toml"),
               "attach": str(work / "attach.npz"), "port": self.port,
               "rate_hz": self.rate_hz, "size": list(self.size),
               "gl": list(platforms(self.gl)), "parent_pid": os.getpid()}
        job_path = work / "job.json"
        job_path.write_text(json.dumps(job))
        env = dict(os.environ)
        if mode == "web":
            env = child_environment(platforms(self.gl)[0])
            env.setdefault("LP_NUM_THREADS", "1")  # llvmpipe: one thread, not one per core
        else:
            env.pop("MUJOCO_GL", None)
            env.pop("PYOPENGL_PLATFORM", None)
        self._proc = subprocess.Popen(
            [sys.executable, "-m", "qpwipe.apps.render.live_server", str(job_path)],
            env=env, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE)
        try:
            ready = self._wait_ready()
        except BaseException:
            self.close()
            raise
        self.mode = mode
        self.url = ready.get("url")
        self.gl_used = ready.get("gl")
        return self

    def _wait_ready(self) -> dict[str, Any]:
        proc = self._proc
        if proc is None or proc.stdout is None:
            raise ViewUnavailable("the view process did not start")
        deadline = time.monotonic() + self.startup_timeout_s
        line = b""
        while not line.endswith(b"\n"):
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise ViewUnavailable(f"the view process was not ready within "
                                      f"{self.startup_timeout_s:g} s")
            readable, _, _ = select.select([proc.stdout], [], [], min(left, 0.5))
            if readable:
                chunk = os.read(proc.stdout.fileno(), 4096)
                if not chunk:
                    code = proc.wait(5.0)
                    raise ViewUnavailable(f"the view process exited ({code}) before it was "
                                          "ready (its error output is above)")
                line += chunk
        reply = json.loads(line.decode().strip().splitlines()[-1])
        if "error" in reply:
            raise ViewUnavailable(f"--view {self.requested}: {reply['error']}")
        return dict(reply)

    def attach(self, log: WipeLog, board_center: NDArray[np.float64],
               board_rotation: NDArray[np.float64], ink: InkGrid | None) -> None:
        """Give the view the run's log, board pose [m, base frame] and ink, and start the
        feeder thread (before the loop runs)."""
        if self._header is None or self._work is None:
            raise ViewUnavailable("LiveView.attach: open() the view first")
        arrays: dict[str, Any] = {"board_center": np.asarray(board_center, dtype=float),
                                  "board_rotation": np.asarray(board_rotation, dtype=float)}
        ink_block = None
        if ink is not None and ink.n_cells > 0:
            self._ink_shm = shared_memory.SharedMemory(create=True, size=8 * ink.n_cells)
            ink_block = np.ndarray((ink.n_cells,), dtype=np.float64, buffer=self._ink_shm.buf)
            ink_block[:] = ink.wiped_t[ink.inked]
            arrays.update(ink_cells_xy=ink.cell_centers(), ink_cell_m=np.array(ink.cell_m),
                          ink_shm=np.array(self._ink_shm.name))
        path = Path(self._work.name) / "attach.npz"
        tmp = path.with_suffix(".tmp.npz")
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)
        os.replace(tmp, path)
        normal = np.asarray(board_rotation, dtype=float)[:, 2].copy()
        self._feeder = _Feeder(self._header, ink_block, log, normal, ink, self.rate_hz)
        self._header[N_CELLS] = 0.0 if ink_block is None else float(len(ink_block))
        self._header[ATTACHED] += 1.0
        self._feeder.start()

    def detach(self) -> None:
        """Stop the feeder after a last copy of the final state (marked done)."""
        if self._feeder is not None:
            self._feeder.stop()

    @property
    def running(self) -> bool:
        """True while the child process runs (a closed window ends it)."""
        return self._proc is not None and self._proc.poll() is None

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop the feeder and the child process, free the shared memory."""
        if self._feeder is not None and self._feeder._thread.is_alive():
            self._feeder.stop()
        if self._header is not None:
            self._header[STOP] = 1.0
        if self._proc is not None:
            try:
                self._proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self._proc.terminate()
                try:
                    self._proc.wait(5.0)
                except subprocess.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(5.0)
            if self._proc.stdout is not None:
                self._proc.stdout.close()
            self._proc = None
        self._header = None
        if self._feeder is not None:
            self._feeder.header = np.zeros(BLOCK_SLOTS)  # no view of freed memory
            self._feeder.ink_block = None
        for shm in (self._shm, self._ink_shm):
            if shm is not None:
                with contextlib.suppress(FileNotFoundError, BufferError):
                    shm.close()
                with contextlib.suppress(FileNotFoundError):
                    shm.unlink()
        self._shm = self._ink_shm = None
        if self._work is not None:
            self._work.cleanup()
            self._work = None

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
