"""The phases of the wiping task (:class:`Phase`), apart so that what reports or plots a run's
phases need not import the behaviour."""

from __future__ import annotations

import enum


class Phase(enum.IntEnum):
    """Phases of the wiping task, in the order they normally happen."""

    APPROACH = 0
    PROBE = 1
    DESCEND = 2
    WIPE = 3
    RETRACT = 4
    RETURN = 5
    DONE = 6
    FAULT = 7


__all__ = ["Phase"]
