"""The robot stub's settings, :class:`StubConfig` (read from TOML or a mapping, written back as
TOML for a stub run in another process)."""

from __future__ import annotations

import dataclasses
import json
import logging
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpwipe.errors import ConfigError
from qpwipe.robot.description import DEFAULT_ROBOT, ROBOT_NAMES


@dataclass(frozen=True, slots=True)
class StubConfig:
    """Settings of a :class:`~qpwipe.backends.franka.stub.server.RobotStub` (all optional;
    TOML keys have the same names, at the top level or in a ``[stub]`` table).

    Attributes:
        robot: The robot the stub is: ``"fr3"`` (the default) or ``"panda"``; its plant, the URDF
            it serves (GetRobotModel), its gravity compensation and its limits.
        plant: ``"mujoco"`` (the whiteboard scene, Pinocchio fallback) or ``"pinocchio"``.
        q_start: Initial joint configuration [rad] (the model's home by default).
        joint_damping: Viscous joint damping of the Pinocchio plant [N m s/rad].
        lost_command_limit: Consecutive lost commands that raise
            communication_constraints_violation.
        spin_us: How long before each tick the loop stops sleeping and spins [us].
        sleep_chunk_us: The sleep before the spin is taken in pieces of at most this [us]
            (0: one sleep), which keeps a virtual machine's vCPU scheduled between ticks (see
            ``qpwipe.realtime.loop.LoopConfig.sleep_chunk_s``).
        handshake_timeout_s: A new connection must send Connect within this time [s].
        message_timeout_s: A started TCP message must be complete within this time [s].
        log_level: Level of the ``qpwipe.stub`` logger when run by :func:`qpwipe.cli.stub.main`.
        force_reading: Report the plant's contact wrench in ``O_F_ext_hat_K``,
            ``K_F_ext_hat_K`` and ``tau_ext_hat_filtered``; False reports zeros whatever the
            plant touches, as a robot with a broken external-force estimate would (and as
            simulators without contact forces do), to test what a client makes of that.
    """

    robot: str = DEFAULT_ROBOT
    plant: str = "mujoco"
    q_start: tuple[float, ...] | None = None
    joint_damping: float = 0.0
    lost_command_limit: int = 20
    spin_us: int = 250
    sleep_chunk_us: int = 100
    handshake_timeout_s: float = 2.0
    message_timeout_s: float = 1.0
    log_level: str = "INFO"
    force_reading: bool = True

    def __post_init__(self) -> None:
        if self.robot not in ROBOT_NAMES:
            raise ConfigError(f"stub.robot must be one of {list(ROBOT_NAMES)}, got {self.robot!r}")
        if self.plant not in ("mujoco", "pinocchio"):
            raise ConfigError(f"stub.plant must be 'mujoco' or 'pinocchio', got {self.plant!r}")
        if self.q_start is not None:
            q = np.asarray(self.q_start, dtype=float)
            if q.shape != (7,) or not np.all(np.isfinite(q)):
                raise ConfigError("stub.q_start must be 7 finite joint positions [rad]")
            object.__setattr__(self, "q_start", tuple(float(x) for x in q))
        if not (np.isfinite(self.joint_damping) and self.joint_damping >= 0.0):
            raise ConfigError("stub.joint_damping must be a finite number >= 0")
        if int(self.lost_command_limit) < 1:
            raise ConfigError("stub.lost_command_limit must be >= 1")
        if not 0 <= int(self.spin_us) <= 1000:
            raise ConfigError("stub.spin_us must be within [0, 1000]")
        if not 0 <= int(self.sleep_chunk_us) <= 1000:
            raise ConfigError("stub.sleep_chunk_us must be within [0, 1000]")
        for name in ("handshake_timeout_s", "message_timeout_s"):
            if not getattr(self, name) > 0.0:
                raise ConfigError(f"stub.{name} must be > 0")
        if not isinstance(self.force_reading, bool):
            raise ConfigError(f"stub.force_reading must be true or false, got "
                              f"{self.force_reading!r}")
        if logging.getLevelName(str(self.log_level).upper()) not in range(0, 100):
            raise ConfigError(f"stub.log_level {self.log_level!r} is not a logging level")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> StubConfig:
        """Build from a mapping (a ``stub`` sub-table is used when present)."""
        if "stub" in data and isinstance(data["stub"], Mapping):
            data = data["stub"]
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown stub config keys {unknown}; valid: {sorted(names)}")
        values = dict(data)
        if values.get("q_start") is not None:
            values["q_start"] = tuple(values["q_start"])
        return cls(**values)

    @classmethod
    def from_toml(cls, path: str | Path) -> StubConfig:
        """Read a TOML file (raises :class:`~qpwipe.errors.ConfigError` naming the problem)."""
        try:
            with open(path, "rb") as handle:
                data = tomllib.load(handle)
        except (OSError, tomllib.TOMLDecodeError) as exc:
            raise ConfigError(f"cannot read stub config {str(path)!r}: {exc}") from exc
        return cls.from_mapping(data)

    def to_toml(self) -> str:
        """This configuration as a TOML ``[stub]`` table."""
        lines = ["[stub]"]
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if value is None:
                continue
            if isinstance(value, str | bool):
                lines.append(f"{f.name} = {json.dumps(value)}")
            elif isinstance(value, tuple):
                lines.append(f"{f.name} = [{', '.join(repr(float(v)) for v in value)}]")
            else:
                lines.append(f"{f.name} = {value!r}")
        return "\n".join(lines) + "\n"


__all__ = ["StubConfig"]
