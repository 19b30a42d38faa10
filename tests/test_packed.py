"""Packed scalars (qpwipe._packed): the tasks' and the controller's float attributes live in
the controller's parameter buffer, which the compiled assembly reads in place."""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import pytest

from qpwipe import _kernels
from qpwipe._packed import Packed, PackedBool, PackedFloat
from qpwipe.controller import Controller
from qpwipe.errors import QpwipeValueError
from qpwipe.tasks import NormalForceTask


class _Gains(Packed):
    scalar_names: ClassVar[tuple[str, ...]] = ("kp", "on")
    kp = PackedFloat()
    on = PackedBool()

    def __init__(self) -> None:
        self._init_scalars()


def test_packed_attributes_read_and_write_their_slot() -> None:
    g = _Gains()
    g.kp = 3.5
    g.on = True
    assert g.kp == 3.5 and type(g.kp) is float
    assert g.on is True
    np.testing.assert_array_equal(g._scalars, [3.5, 1.0])
    g.on = False
    assert g.on is False and g._scalars[1] == 0.0
    assert isinstance(_Gains.kp, PackedFloat) and _Gains.kp.index == 0


def test_pack_scalars_moves_the_storage_into_the_view() -> None:
    g = _Gains()
    g.kp = 2.0
    buffer = np.zeros(5)
    g.pack_scalars(buffer[2:4])
    assert buffer[2] == 2.0
    g.kp = 7.0
    assert buffer[2] == 7.0
    buffer[2] = -1.0
    assert g.kp == -1.0
    with pytest.raises(ValueError, match=r"packs 2 float64 scalars, got a float64 view of shape"):
        g.pack_scalars(buffer[:3])
    with pytest.raises(ValueError, match="int64"):
        g.pack_scalars(np.zeros(2, dtype=np.int64))


@pytest.mark.parametrize("value", ["3", None, [1.0], True])
def test_a_packed_float_rejects_what_is_not_a_number(value: object) -> None:
    g = _Gains()
    with pytest.raises(QpwipeValueError, match=r"kp must be a number"):
        g.kp = value  # type: ignore[assignment]
    assert g.kp == 0.0


def test_class_definitions_that_would_misplace_a_slot_are_refused() -> None:
    with pytest.raises(TypeError, match="must start with"):
        class _Reordered(_Gains):  # a base class's scalar would move to another index
            scalar_names: ClassVar[tuple[str, ...]] = ("on", "kp", "ki")

    with pytest.raises((TypeError, RuntimeError)) as info:
        class _Undeclared(Packed):
            scalar_names: ClassVar[tuple[str, ...]] = ("kp",)
            kd = PackedFloat()
    # Python 3.11 wraps an error of __set_name__ in a RuntimeError
    error = info.value if isinstance(info.value, TypeError) else info.value.__cause__
    assert "kd is packed but not in its scalar_names" in str(error)


def test_a_task_outside_a_controller_keeps_its_own_storage() -> None:
    task = NormalForceTask(kp_force=0.3)
    assert task.kp_force == 0.3 and task._scalars.shape == (len(_kernels.FORCE_SCALARS),)
    task.set_gains(ki_force=5.0)
    assert task.ki_force == 5.0
    task.activate()
    assert task.active and task._scalars[_kernels.FORCE_SCALARS.index("active")] == 1.0


def test_the_controllers_tasks_live_in_its_parameter_buffer(robot) -> None:
    ctrl = Controller(robot)
    params = ctrl._params
    views = _kernels.PARAMS.views(params)
    for key, view in views.items():
        owner_name, attribute = key.split(".")
        owner = ctrl if owner_name == "controller" else getattr(ctrl, owner_name)
        storage = owner._scalars if attribute == "scalars" else getattr(owner, attribute)
        assert np.shares_memory(storage, params), key
        np.testing.assert_array_equal(storage, view)
    # the values survived the move: the configuration's gains, the limits, the period
    cfg = ctrl.config
    assert ctrl.tracking.kp_pos == cfg.kp_pos and ctrl.force.max_force_n == cfg.max_force_n
    assert ctrl.dt == cfg.dt
    np.testing.assert_array_equal(ctrl.posture.q_ref, robot.q_home)
    np.testing.assert_array_equal(ctrl.tracking.R_ref, np.eye(3))
    np.testing.assert_array_equal(views["controller._limits_pack"][-7:],
                                  ctrl.torque_bounds.max_step)
    # an attribute set through the API is the slot the compiled path reads
    ctrl.set_task_gains("force", kp_force=0.9)
    slot = _kernels.PARAMS.offsets["force.scalars"] + _kernels.FORCE_SCALARS.index("kp_force")
    assert params[slot] == 0.9
    ctrl.tracking.v_ref[:] = [0.1, 0.2, 0.3]
    np.testing.assert_array_equal(views["tracking._vel_ref"][:3], [0.1, 0.2, 0.3])
