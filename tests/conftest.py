"""Shared fixtures: one robot model per session (loading the URDF costs ~50 ms)."""

from __future__ import annotations

import numpy as np
import pytest

from qpwipe.robot.model import RobotModel


@pytest.fixture(scope="session")
def robot() -> RobotModel:
    return RobotModel()


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)


def random_configuration(
    robot: RobotModel, rng: np.random.Generator, margin: float = 0.1
) -> np.ndarray:
    """Uniform joint positions [rad] inside the limits, ``margin`` away from them."""
    lo = robot.limits.q_min + margin
    hi = robot.limits.q_max - margin
    return rng.uniform(lo, hi)


SHORT_WIPE = {
    "task": {"laps": 1, "lap_duration_s": 2.0, "force_ramp_s": 0.2, "done_hold_s": 0.1,
             "descend_speed_m_s": 0.03, "hover_height_m": 0.01, "approach_velocity_m_s": 0.5,
             "approach_acceleration_m_s2": 2.0, "probe_points": 0},
    "run": {"max_duration_s": 3.0},
}
"""A 3 s MuJoCo run that reaches the board at 1.5 s (no probes: the board is where told) and
wipes about three quarters of the ink (for the renderers' tests)."""


@pytest.fixture(scope="session")
def short_wipe_run(tmp_path_factory):
    """A finished short run's folder (log.npz, metrics.json, scenario.toml; no figures)."""
    from qpwipe.apps.scenario import scenario_from_dict
    from qpwipe.apps.wipe import run_wipe

    out = tmp_path_factory.mktemp("short_wipe")
    run_wipe(scenario_from_dict(SHORT_WIPE), out_dir=out, figures=False)
    return out
