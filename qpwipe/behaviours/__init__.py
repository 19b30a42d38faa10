"""Behaviours: state machines that set a controller's references every cycle.

* :mod:`~qpwipe.behaviours.base`: the :class:`Behaviour` protocol (what the loop runs) and
  the :class:`Guard` protocol (what a behaviour checks every cycle).
* :mod:`~qpwipe.behaviours.sinks`: a behaviour's only access to its controller.
* :mod:`~qpwipe.behaviours.board`: the :class:`Board`, paths in its frame, and
  :class:`ScalarPath` to write a path as one scalar function.
* :mod:`~qpwipe.behaviours.phases`: the planned pieces (moves, descent to contact, stroke
  with a :class:`ForceProfile`, lift-off) a contact behaviour is made of.
* :mod:`~qpwipe.behaviours.wiping`: the wiping task, :class:`WipingBehaviour`.
* :mod:`~qpwipe.behaviours.coverage`: :func:`plan_wipe`, a coverage plan over the ink with a
  task's settings, for the wiping behaviour's ``plan=``.

Imports :mod:`qpwipe.control`, :mod:`qpwipe.motion` and :mod:`qpwipe.robot`.
"""

from qpwipe.behaviours.base import Behaviour, Guard
from qpwipe.behaviours.board import Board, BoardPath, ScalarPath
from qpwipe.behaviours.coverage import plan_wipe
from qpwipe.behaviours.phases import ContactRamp, ForceProfile
from qpwipe.behaviours.wiping import Phase, WipingBehaviour, WipingConfig

__all__ = [
    "Behaviour", "Board", "BoardPath", "ContactRamp", "ForceProfile", "Guard", "Phase",
    "ScalarPath", "WipingBehaviour", "WipingConfig", "plan_wipe",
]
