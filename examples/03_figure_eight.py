"""A custom path and force profile: a figure eight at 8-12 N in MuJoCo. [--out DIR] (the log)"""
import math
import sys
from pathlib import Path

from qpwipe.apps.files import write_npz
from qpwipe.apps.wipe import WipeLog, check_targets, compute_metrics, format_summary
from qpwipe.backends.mujoco.backend import MujocoBackend
from qpwipe.behaviours import Board, ContactRamp, ScalarPath, WipingBehaviour, WipingConfig
from qpwipe.control.controller import Controller
from qpwipe.realtime.loop import ControlLoop, LoopConfig

R = 0.05  # m: the radius of the eight's two loops, which touch at the board's centre


class FigureEight(ScalarPath):  # board frame, by arc length s [m]; turn -1: the second loop
    length, periodic = 4 * math.pi * R, True

    def evaluate_into(self, s, ds, dds, p, v, a):  # p(s), p'(s) ds, p''(s) ds^2 + p'(s) dds
        c, n, turn = math.cos(s / R), math.sin(s / R), math.copysign(1.0, math.sin(s / R / 2))
        p[0], p[1], p[2] = R * n, turn * R * (1.0 - c), 0.0
        v[0], v[1], v[2] = c * ds, turn * n * ds, 0.0
        a[0], a[1], a[2] = c * dds - n * ds * ds / R, turn * (n * dds + c * ds * ds / R), 0.0


ramp = ContactRamp(10.0, 0.5)  # the seed's: from the contact force to 10 N in 0.5 s
behaviour = WipingBehaviour(
    Controller(), Board(), WipingConfig(laps=1), path=FigureEight(), path_frame="board",
    force_profile=lambda t_s, s_m, f0: ramp(t_s, s_m, f0) + 2.0 * math.sin(s_m / R))
log = WipeLog(30_000, behaviour)
loop = ControlLoop(behaviour, MujocoBackend(), LoopConfig(realtime=False), on_cycle=log.record)
report = loop.run(29_000, should_stop=lambda: behaviour.done or behaviour.fault_reason is not None)
metrics = compute_metrics(log, behaviour, behaviour.controller.robot)
metrics.update(targets_met=(met := check_targets(metrics)), wall_time_s=report.elapsed_ns * 1e-9)
print(format_summary(metrics))
write_npz(Path(sys.argv[-1] if "--out" in sys.argv else "runs", "figure_eight.npz"), log.arrays())
sys.exit(False in met.values())  # a missed target fails the run
