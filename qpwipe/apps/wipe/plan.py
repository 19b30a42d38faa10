"""The wipe job's coverage plan: the scenario's pattern over its ink, planned before the run."""

from __future__ import annotations

from qpwipe.apps.ink_section import ink_mask
from qpwipe.apps.scenario import Scenario
from qpwipe.behaviours.coverage import plan_wipe
from qpwipe.errors import ConfigError, QpwipeValueError
from qpwipe.motion.coverage import CoveragePlan

__all__ = ["scenario_plan"]


def scenario_plan(scenario: Scenario) -> CoveragePlan | None:
    """The coverage plan of ``[task] pattern`` over the ``[ink]`` mask with the scenario's
    pad, overlap, contact limits and board (:func:`qpwipe.behaviours.coverage.plan_wipe`);
    None for the circle (the behaviour's own path).

    Raises:
        ConfigError: naming ``task.pattern`` when the pattern cannot cover the ink on the
            board (a spiral that would leave it, ...), or ``[ink]`` when its shape cannot be
            made.
    """
    task = scenario.task
    if task.pattern == "circle":
        return None
    pad = scenario.scene.pad
    try:
        mask = ink_mask(scenario.ink, pad.radius_m)
    except QpwipeValueError as exc:
        raise ConfigError(f"[ink] invalid value: {exc}") from exc
    board = scenario.scene.board_size
    try:
        return plan_wipe(mask, task, pad_radius_m=pad.radius_m,
                         board_size_m=(board[0], board[1]))
    except QpwipeValueError as exc:
        raise ConfigError(f"task.pattern = {task.pattern!r}: {exc}") from exc
