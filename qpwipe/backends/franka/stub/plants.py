"""The stub's physics: factories of lockstep plants that implement
:class:`~qpwipe.backends.base.Backend` with :attr:`~qpwipe.backends.base.TorqueConvention.TOTAL`
(the MuJoCo whiteboard scene by default, else a contact-free Pinocchio plant). The plant modules
are imported when a factory runs, so configuring a stub does not import MuJoCo."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from qpwipe.backends.base import Backend
from qpwipe.backends.franka.stub.config import StubConfig
from qpwipe.backends.franka.stub.log import LOGGER
from qpwipe.robot.model import RobotModel

PlantFactory = Callable[[RobotModel], Backend]
"""Builds the stub's plant from the stub's robot model; the plant must use
:attr:`TorqueConvention.TOTAL` and its ``write`` must advance exactly one period (1 ms)."""


def pinocchio_plant_factory(joint_damping: float = 0.0, substeps: int = 4) -> PlantFactory:
    """A factory of :class:`~qpwipe.backends.pinocchio_sim.PinocchioBackend` plants (no
    contact), with viscous ``joint_damping`` [N m s/rad]."""
    from qpwipe.backends.pinocchio_sim import PinocchioBackend

    def factory(model: RobotModel) -> Backend:
        # the motors saturate; the stub checks the commanded torque itself first
        return PinocchioBackend(model, joint_damping=joint_damping, substeps=substeps,
                                torque_limit="clip")

    return factory


def _mujoco_backend_class() -> Any:
    from qpwipe.backends.mujoco import backend as mujoco_backend

    return mujoco_backend.MujocoBackend


def mujoco_plant_factory(model: RobotModel) -> Backend:
    """The MuJoCo whiteboard scene, :class:`qpwipe.backends.mujoco.backend.MujocoBackend`, of the
    model's robot with its wiping pad (default :class:`~qpwipe.backends.mujoco.config.SceneConfig`
    otherwise).

    Raises:
        ImportError: the MuJoCo backend is not importable.
    """
    from qpwipe.backends.mujoco.config import SceneConfig

    # the motors saturate; the stub checks the commanded torque itself first
    plant: Backend = _mujoco_backend_class()(SceneConfig(pad=model.pad, robot=model.name),
                                             torque_limit="clip")
    return plant


def default_plant_factory(model: RobotModel) -> Backend:
    """The MuJoCo whiteboard scene, or a Pinocchio plant if MuJoCo's backend is unavailable
    (the fallback is logged as a warning that names the import error)."""
    try:
        _mujoco_backend_class()
    except (ImportError, AttributeError) as exc:
        LOGGER.warning(
            "stub: the MuJoCo whiteboard scene (qpwipe.backends.mujoco.backend.MujocoBackend) is "
            "not importable (%s); falling back to a contact-free Pinocchio plant",
            exc,
        )
        return pinocchio_plant_factory()(model)
    return mujoco_plant_factory(model)


def configured_plant_factory(config: StubConfig) -> PlantFactory:
    """The factory ``config.plant`` names (``"pinocchio"`` with ``config.joint_damping``, or
    the default MuJoCo scene)."""
    if config.plant == "pinocchio":
        return pinocchio_plant_factory(config.joint_damping)
    return default_plant_factory


__all__ = [
    "PlantFactory",
    "configured_plant_factory",
    "default_plant_factory",
    "mujoco_plant_factory",
    "pinocchio_plant_factory",
]
