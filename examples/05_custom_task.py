"""A task of your own on the compiled path: swing the elbow while the tool holds still. [--out DIR]

One row, ``ddq_3 = kp (q3_target - q_3) - kd dq_3``, compiled, added to the shipped controller.
The tracking task keeps the tool where it is, so joint 3 can only move with the arm's
self-motion: the elbow swinging about the shoulder-wrist line, joints 1, 3, 5 and 7 together.
It swings 0.3 rad in 3 s (the posture task, pulling toward home, keeps it 15 mrad short) while
the tool moves 0.05 mm at most.
"""
import sys
from pathlib import Path

import numpy as np

from qpwipe._compiled import Layout
from qpwipe.backends.pinocchio_sim import PinocchioBackend
from qpwipe.control._jit import compiled
from qpwipe.control.controller import Controller
from qpwipe.control.parameters import Scalar, offsets
from qpwipe.control.tasks import ROWS_SIGNATURE, TASK_FIELDS, Task

JOINT3 = Layout(*TASK_FIELDS, ("target_rad", ()), ("kp", ()), ("kd", ()))
_J = offsets(JOINT3)  # the slots of the task's buffer, compiled into its law as constants


@compiled(ROWS_SIGNATURE)
def joint3_rows(buffer, terms, q, dq, f_ext, dt, A, b, w):  # A (1, 8), b (1,), w (1,)
    A[0, :] = 0.0
    A[0, 2] = 1.0  # ddq_3 (joints count from 1)
    b[0] = buffer[_J.kp] * (buffer[_J.target_rad] - q[2]) - buffer[_J.kd] * dq[2]
    w[0] = buffer[_J.weight]


class Joint3Task(Task):
    layout, rows_function = JOINT3, joint3_rows
    target_rad = Scalar("Joint 3's target [rad].")
    kp = Scalar("Stiffness [1/s^2].", minimum=0.0)
    kd = Scalar("Damping [1/s].", minimum=0.0)

    def __init__(self, target_rad: float, weight: float = 0.1) -> None:
        super().__init__("joint3", weight, rows=1)
        self.target_rad, self.kp, self.kd = target_rad, 25.0, 10.0


controller = Controller()
plant = PinocchioBackend(controller.robot)
state = plant.reset(controller.robot.q_home)
pose = controller.robot.tool_pose(state.q)
controller.tracking.set_reference(pose.translation, rotation=pose.rotation)
target = float(state.q[2]) + 0.3
controller.add_task(Joint3Task(target))
joint3, tool = np.zeros(3000), np.zeros(3000)
for k in range(3000):  # 3 s at 1 kHz
    controller.step(state)
    plant.write(controller.command)
    state = plant.read()
    joint3[k] = state.q[2]
    tool[k] = np.linalg.norm(controller.robot.tool_pose(state.q).translation - pose.translation)
print(f"joint 3: {joint3[-1] - target:+.2e} rad from its target; the tool moved "
      f"{tool.max() * 1e3:.3f} mm at most; the task's residual "
      f"{controller.diagnostics.task_residuals['joint3']:.2e} rad/s^2")
out = Path(sys.argv[-1] if "--out" in sys.argv else "runs")
out.mkdir(parents=True, exist_ok=True)
np.savez(out / "custom_task.npz", joint3_rad=joint3, tool_offset_m=tool)
sys.exit(int(abs(joint3[-1] - target) > 0.05 or tool.max() > 1e-3))  # the task and the tool
