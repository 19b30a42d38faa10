"""Coverage plans for the wiping behaviour: the planner's settings read from the task's.

:func:`plan_wipe` plans the passes that wipe an ink mask (:mod:`qpwipe.motion.coverage`) with
the settings of a :class:`~qpwipe.behaviours.config.WipingConfig`: its pattern (``"raster"``
or ``"spiral"``), overlap and contact speed and acceleration (:func:`coverage_limits`), the
pad's radius, the board's size, and what a lift between two passes costs with this task's
lift-off, travel and descent (:func:`transition_costs`). The plan is in the board frame; hand
it to :class:`~qpwipe.behaviours.wiping.WipingBehaviour` as ``plan=``, which runs its passes
(each one stroke under a :class:`~qpwipe.motion.path_timing.VelocityLimitedProfile`) and its
transitions (a slide: a stroke in contact; a lift: lift-off, travel, descent).

Board frame, m, s, N, rad.
"""

from __future__ import annotations

from qpwipe.behaviours.config import WipingConfig
from qpwipe.behaviours.phases import NORMAL_ACCELERATION_M_S2
from qpwipe.errors import QpwipeValueError
from qpwipe.motion.coverage import CoveragePlan, CoverageSettings, TransitionCosts, plan_coverage
from qpwipe.motion.ink import InkMask
from qpwipe.motion.path_timing import MotionLimits, trapezoid_time_s
from qpwipe.robot.model import PadGeometry

__all__ = ["coverage_limits", "coverage_settings", "plan_wipe", "transition_costs"]

DEFAULT_BOARD_SIZE_M = (0.6, 0.8)
"""The default scene's board, along board x and y [m]
(``qpwipe.backends.mujoco.config.SceneConfig.board_size``)."""


def coverage_limits(config: WipingConfig) -> MotionLimits:
    """The contact motion's limits of ``config``: ``coverage_speed_m_s`` [m/s] and
    ``coverage_acceleration_m_s2`` [m/s²]."""
    return MotionLimits(config.coverage_speed_m_s, config.coverage_acceleration_m_s2)


def transition_costs(config: WipingConfig) -> TransitionCosts:
    """What a lift between two passes costs with ``config``'s moves.

    The fixed part [s]: the force unloaded over ``force_ramp_s``, the lift of
    ``retract_distance_m`` at ``retract_speed_m_s``, the descent of ``hover_height_m`` at
    ``descend_speed_m_s`` (both trapezoids at the normal moves' acceleration,
    :data:`~qpwipe.behaviours.phases.NORMAL_ACCELERATION_M_S2`), and the force settling over
    ``force_ramp_s`` after contact. The travel between them is timed at the approach's limits.
    """
    a_n = NORMAL_ACCELERATION_M_S2
    fixed = (2.0 * config.force_ramp_s
             + trapezoid_time_s(config.retract_distance_m, config.retract_speed_m_s, a_n)
             + trapezoid_time_s(config.hover_height_m, config.descend_speed_m_s, a_n))
    return TransitionCosts(fixed, config.approach_velocity_m_s,
                           config.approach_acceleration_m_s2)


def coverage_settings(config: WipingConfig, pad_radius_m: float | None = None,
                      board_size_m: tuple[float, float] = DEFAULT_BOARD_SIZE_M
                      ) -> CoverageSettings:
    """The planner's settings for ``config``: its overlap, the pad's radius [m] (default
    :class:`~qpwipe.robot.model.PadGeometry`'s) and the board's size [m]."""
    radius = PadGeometry().radius_m if pad_radius_m is None else pad_radius_m
    return CoverageSettings(pad_radius_m=radius, overlap=config.overlap,
                            board_size_m=(float(board_size_m[0]), float(board_size_m[1])))


def plan_wipe(mask: InkMask, config: WipingConfig | None = None, *,
              pad_radius_m: float | None = None,
              board_size_m: tuple[float, float] = DEFAULT_BOARD_SIZE_M,
              pattern: str | None = None) -> CoveragePlan:
    """The coverage plan that wipes ``mask`` (board frame) with ``config``'s settings.

    Args:
        mask: The ink to wipe, board frame.
        config: The task (default :class:`WipingConfig`; its ``pattern`` unless ``pattern``
            is given).
        pad_radius_m: The pad's radius [m] (default :class:`PadGeometry`'s).
        board_size_m: The board's size along board x and y [m].
        pattern: ``"raster"`` or ``"spiral"`` (overrides ``config.pattern``).

    Raises:
        QpwipeValueError: the pattern is ``"circle"`` (the behaviour's own path, from the
            config; no plan) or unknown, an empty mask, or a plan that cannot stay on the
            board.
    """
    config = WipingConfig() if config is None else config
    if not isinstance(config, WipingConfig):
        raise QpwipeValueError(f"config must be a WipingConfig, got {config!r}")
    chosen = config.pattern if pattern is None else pattern
    if chosen not in ("raster", "spiral"):
        raise QpwipeValueError(
            f"plan_wipe plans the 'raster' and 'spiral' patterns, got {chosen!r} (the circle "
            "is the behaviour's own path: give it no plan)"
        )
    settings = coverage_settings(config, pad_radius_m, board_size_m)
    return plan_coverage(mask, "raster" if chosen == "raster" else "spiral",
                         coverage_limits(config), settings, transition_costs(config))
