"""Against franky-sim's FR3 (a third-party libfranka-protocol simulator): the controller with the
FR3 model holds the tool still and tracks the approach through FrankaBackend.

franky-sim (PyPI) simulates a Franka Research 3 in MuJoCo with a 0.73 kg hand and adds its own
gravity compensation (its own Pinocchio model of the FR3 plus the load set with SetLoad) to the
torque it receives, as a real robot does. What that means for the controller's model here:

* franky-sim's plant carries no wiping pad, so the controller's model carries none either
  (``PadGeometry(mass_kg=0)``; the tool frame stays where the pad's face would be), and no load
  is set (a load would add compensation for a mass its plant does not have);
* its joints have rotor inertia, in full (``armature`` 0.195 kg m^2 on joints 1-4, 0.074 on
  5-7 in its MJCF: 40 times the bare FR3 wrist's own inertia on joint 7), which a robot's own
  torque loop would mostly hide. That, not the arm's inertials, is what the controller's model
  missed: without it the approach's in-plane error is 2.06 mm with the FR3 model and 2.17 mm
  with the Panda's; with it 0.115 mm and 0.117 mm (``python tests/test_franky_sim.py``). So
  the controller's model here is qpwipe's FR3 plus franky-sim's armature, read from its own
  MJCF file. Its joint damping (0.21 N m s/rad) and dry friction (0.25-1.14 N m, which a
  Franka robot would compensate itself) are not modelled: the position integral absorbs them;
* its robot reports no external wrench, so only free-space motion is tested: the tool held still
  at the start, then the wiping task's APPROACH (a rectilinear move to the hover point above the
  circle), stopped when the approach ends (nothing to touch in its scene).

FrankaBackend's own check runs too: franky-sim's ``load_model()`` gives the FR3's mass matrix
(it reports zero gravity, ``O_ddP_O = 0``, which the check takes as given).

franky-sim is in the ``test`` extra; the test skips, saying so, where it is not installed or
pylibfranka is not. It runs franky-sim as a child process on a free loopback address (it takes
about 10 s to start) and bounds every wait.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import os
import select
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from qpwipe.apps.stub_process import free_loopback_host
from qpwipe.behaviours.wiping import Board, Phase, WipingBehaviour, WipingConfig
from qpwipe.control.controller import Controller
from qpwipe.robot.model import PadGeometry, RobotModel

pytest.importorskip("pylibfranka", reason="FrankaBackend needs pylibfranka")

START_TIMEOUT_S = 90.0
"""Longest wait [s] for franky-sim's "Connect to the server" line (about 10 s when idle)."""

HOLD_CYCLES = 1000
"""Cycles (1 ms each) of holding the tool still before the approach."""

APPROACH_LIMIT_CYCLES = 8000
"""Bound on the approach's cycles (it takes about 2.5 s)."""

IN_PLANE_RMS_BOUND_MM = 0.3
"""The issue's target for the approach's in-plane tracking error."""


def franky_sim_armature() -> np.ndarray:
    """Rotor inertia [kg m^2] of franky-sim's seven FR3 joints, from its own MJCF (a joint's
    ``armature`` or its default class's)."""
    import xml.etree.ElementTree as ET

    package = pytest.importorskip(
        "franky_sim", reason="franky-sim is not installed (pip install franky-sim; test extra)"
    )
    root = ET.parse(Path(package.__file__).parent / "assets" / "fr3.xml").getroot()
    default = root.find("default/default[@class='fr3']/joint")
    fallback = float(default.get("armature", "0")) if default is not None else 0.0
    joints = {j.get("name"): j for j in root.iter("joint")}
    return np.array([float(joints[f"fr3_joint{i}"].get("armature", fallback))
                     for i in range(1, 8)])


def franky_sim_executable() -> str | None:
    """The ``franky-sim`` script of this interpreter's environment, or on PATH."""
    local = Path(sys.executable).parent / "franky-sim"
    if local.is_file():
        return str(local)
    return shutil.which("franky-sim")


@contextlib.contextmanager
def franky_sim(timeout_s: float = START_TIMEOUT_S) -> Iterator[str]:
    """Run franky-sim's MuJoCo simulator on a free loopback address; yield the address."""
    exe = franky_sim_executable()
    if exe is None:
        pytest.skip("franky-sim is not installed (pip install franky-sim; it is in the test extra)")
    host = free_loopback_host()
    proc = subprocess.Popen(
        [exe, "--simulator", "mujoco", "--hostname", host],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
    )
    assert proc.stdout is not None
    seen = b""
    deadline = time.monotonic() + timeout_s
    try:
        while b"Connect to the server" not in seen:
            left = deadline - time.monotonic()
            if left <= 0 or proc.poll() is not None:
                raise AssertionError(
                    f"franky-sim did not start on {host} within {timeout_s} s: {seen.decode()!r}"
                )
            ready, _, _ = select.select([proc.stdout], [], [], min(left, 1.0))
            if ready:
                chunk = os.read(proc.stdout.fileno(), 4096)
                seen += chunk
        yield host
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
        proc.stdout.close()


@dataclass
class FreeSpaceRun:
    """Tracking errors of one run against franky-sim (tool position, base frame)."""

    hold_rms_mm: float
    hold_max_mm: float
    approach_in_plane_rms_mm: float
    approach_in_plane_max_mm: float
    approach_normal_rms_mm: float
    approach_cycles: int
    model_check: str


def hold_and_approach(
    host: str, robot: str, armature: bool = True, check_model: bool = True
) -> FreeSpaceRun:
    """Hold the tool still for :data:`HOLD_CYCLES`, then run the wiping APPROACH, with the
    controller's model of ``robot`` (no pad, as franky-sim has none; with franky-sim's rotor
    inertia when ``armature``); the errors are ``reference - measured`` at each cycle,
    in-plane = in the board's (horizontal) plane."""
    from qpwipe.backends.franka.backend import FrankaBackend

    model = RobotModel(pad=PadGeometry(mass_kg=0.0), robot=robot,
                       armature=franky_sim_armature() if armature else None)
    controller = Controller(model)
    backend = FrankaBackend(host, model=model, check_model=check_model)
    checked = backend.model_check.describe() if backend.model_check is not None else "off"
    hold_err: list[float] = []
    in_plane: list[float] = []
    normal: list[float] = []
    board = Board()
    n = board.normal
    try:
        state = backend.read()
        pose = model.tool_pose(state.q)
        controller.tracking.set_reference(pose.translation, rotation=pose.rotation)
        for _ in range(HOLD_CYCLES):
            controller.step(state)
            hold_err.append(float(np.linalg.norm(controller.tracking.reference.position
                                                 - controller.terms.position)))
            backend.write(controller.command)
            state = backend.read()
        behaviour = WipingBehaviour(controller, board, WipingConfig())
        for _ in range(APPROACH_LIMIT_CYCLES):
            behaviour.step(state)
            if behaviour.phase is not Phase.APPROACH:
                break
            err = behaviour.reference_position - controller.terms.position
            normal.append(float(err @ n))
            in_plane.append(float(np.linalg.norm(err - (err @ n) * n)))
            backend.write(behaviour.command)
            state = backend.read()
        phase = behaviour.phase
        backend.finish()
    finally:
        backend.close()
        del backend
        gc.collect()
    if phase is Phase.FAULT or len(in_plane) >= APPROACH_LIMIT_CYCLES:
        raise AssertionError(f"the approach did not end normally: {phase.name} "
                             f"{behaviour.fault_reason}")
    h, p, z = np.array(hold_err), np.array(in_plane), np.array(normal)
    return FreeSpaceRun(
        hold_rms_mm=1e3 * float(np.sqrt(np.mean(h**2))),
        hold_max_mm=1e3 * float(h.max()),
        approach_in_plane_rms_mm=1e3 * float(np.sqrt(np.mean(p**2))),
        approach_in_plane_max_mm=1e3 * float(p.max()),
        approach_normal_rms_mm=1e3 * float(np.sqrt(np.mean(z**2))),
        approach_cycles=len(p),
        model_check=checked,
    )


@pytest.fixture(scope="module")
def franky_host() -> Iterator[str]:
    """One franky-sim for the module (the refusal test after the run moves nothing)."""
    with franky_sim() as host:
        yield host


@pytest.fixture
def watchdog() -> Iterator[None]:
    """pylibfranka blocks with the GIL held: if it ever hung, end the run with tracebacks."""
    faulthandler.dump_traceback_later(300, exit=True)
    yield
    faulthandler.cancel_dump_traceback_later()


def test_franky_sims_armature_is_read_from_its_file() -> None:
    np.testing.assert_array_equal(franky_sim_armature(), [0.195] * 4 + [0.074] * 3)


@pytest.mark.slow
def test_fr3_model_tracks_franky_sims_fr3(franky_host: str, watchdog: None) -> None:
    run = hold_and_approach(franky_host, "fr3")
    print(run)
    assert run.model_check.startswith("fr3: mass matrix"), run.model_check
    assert run.approach_cycles > 1000, run
    assert run.hold_rms_mm <= IN_PLANE_RMS_BOUND_MM, run
    assert run.approach_in_plane_rms_mm <= IN_PLANE_RMS_BOUND_MM, run


@pytest.mark.slow
def test_franka_backend_refuses_the_panda_model_on_franky_sims_fr3(
    franky_host: str, watchdog: None
) -> None:
    from qpwipe.backends.franka.backend import FrankaBackend
    from qpwipe.errors import BackendError

    with pytest.raises(BackendError) as info:
        FrankaBackend(franky_host, model=RobotModel(robot="panda", pad=PadGeometry(mass_kg=0.0)))
    gc.collect()  # the refused backend's connection is closed before the next client
    message = str(info.value)
    assert "told it is a 'panda'" in message and "that of a 'fr3'" in message, message
    assert "--robot fr3" in message


if __name__ == "__main__":  # the figures of both models: python tests/test_franky_sim.py
    for name in ("fr3", "panda"):
        for rotor in (False, True):
            with franky_sim() as address:
                print(name, "armature" if rotor else "no armature",
                      hold_and_approach(address, name, rotor, check_model=(name == "fr3")))
