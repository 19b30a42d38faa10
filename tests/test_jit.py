"""The laws' compiler: its cache key changes with the code and constants of what a function
calls, so an edited law is never served from a stale cache of its composition."""

from __future__ import annotations

import types

from numba import njit

from qpwipe.control import assembly
from qpwipe.control._jit import dependency_digest
from qpwipe.control.tasks import tracking


def _module(source: str) -> types.ModuleType:
    module = types.ModuleType("scratch")
    exec(compile(source, "<scratch>", "exec"), module.__dict__)
    return module


_SOURCE = """
from numba import njit
K = {k}
OFFSETS = {offsets}

@njit
def law(x):
    return x + {c} + K + OFFSETS[1]

@njit
def composition(x):
    return law(x) * 2.0
"""


def test_the_digest_follows_the_callees_code_and_constants() -> None:
    base = _module(_SOURCE.format(k=1.0, offsets=(0, 3), c=1.0))
    digest = dependency_digest(base.composition.py_func)
    same = _module(_SOURCE.format(k=1.0, offsets=(0, 3), c=1.0))
    assert dependency_digest(same.composition.py_func) == digest
    for k, offsets, c in ((2.0, (0, 3), 1.0), (1.0, (0, 4), 1.0), (1.0, (0, 3), 5.0)):
        changed = _module(_SOURCE.format(k=k, offsets=offsets, c=c))
        assert dependency_digest(changed.composition.py_func) != digest, (k, offsets, c)


def test_the_assembly_depends_on_every_built_in_law() -> None:
    """The composition's digest changes when a law it composes is replaced (here, in a copy
    of the assembly's globals, by a function with other code)."""
    py_func = assembly.assemble.py_func
    digest = dependency_digest(py_func)

    @njit
    def other_rows(buffer, terms, q, dq, f_ext, dt, A, b, w):  # pragma: no cover
        A[0, 0] = 2.0

    scope = dict(py_func.__globals__)
    scope["tracking_rows"] = other_rows
    copy = types.FunctionType(py_func.__code__, scope, py_func.__name__)
    assert dependency_digest(copy) != digest
    scope["tracking_rows"] = tracking.tracking_rows
    assert dependency_digest(types.FunctionType(py_func.__code__, scope)) == digest
