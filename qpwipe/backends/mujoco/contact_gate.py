"""The pad-board contact pair of a plane-collision board, switched on only over the board.

MuJoCo's plane is infinite, so with ``SceneConfig.board_collision = "plane"`` the pad would
touch it beyond the board's edges. :class:`PlaneContactGate` enables the pad-board pair only
while the pad's centre is over the board, and re-enables it only from above (or barely below)
the surface, never deep inside, where the board's side face would have stopped the pad.
"""

from __future__ import annotations

import mujoco

_PAIR_OFF_M = 1e3
"""Margin shift [m] that keeps the pad-board pair from producing any force while the pad is off
the board."""

_REENTRY_DEPTH_M = 1e-3
"""Depth [m] below the board surface beyond which a pad coming back over the board is not caught
by it (it would have hit the side face, which the plane collision does not model)."""


class PlaneContactGate:
    """Enables or disables one contact pair of ``model`` by the pad's board-frame position.

    Args:
        model: The scene's MuJoCo model (its ``pair_margin``, ``pair_gap`` are written).
        pair_id: The pad-board contact pair.
        board_size: The board's size [m] in its own frame, ``(x, y, ...)`` (the first two
            are the surface's).
    """

    def __init__(self, model: mujoco.MjModel, pair_id: int,
                 board_size: tuple[float, ...]) -> None:
        self._model = model
        self._pair = pair_id
        self._half_x = 0.5 * board_size[0]
        self._half_y = 0.5 * board_size[1]
        self._on = True

    @property
    def enabled(self) -> bool:
        """Whether the pair makes contact forces now."""
        return self._on

    def enable(self) -> None:
        """Switch the pair on (a reset)."""
        self._on = True
        self._set(True)

    def update(self, tool_board: tuple[float, float, float]) -> None:
        """Switch the pair for the pad's centre at ``tool_board`` (board frame [m]: x, y on the
        surface, z the height above it)."""
        x_b, y_b, z_b = tool_board
        over = abs(x_b) <= self._half_x and abs(y_b) <= self._half_y
        if over == self._on:
            return
        if over and z_b < -_REENTRY_DEPTH_M:
            return
        self._on = over
        self._set(over)

    def _set(self, enabled: bool) -> None:
        # MuJoCo detects a pair's contacts below margin + gap and makes forces below margin:
        # margin = -1 km, gap = +1 km keeps the detection and removes the force.
        self._model.pair_margin[self._pair] = 0.0 if enabled else -_PAIR_OFF_M
        self._model.pair_gap[self._pair] = 0.0 if enabled else _PAIR_OFF_M


__all__ = ["PlaneContactGate"]
