"""The compiler of the controller's laws: :func:`qpwipe._compiled.compiled` with a cache that
knows what each function calls.

numba's on-disk cache checks the source file of the cached function only. The controller's
laws live next to their classes, one module each, and the assembly that composes them lives in
another (:mod:`qpwipe.control.assembly`); with numba's own cache, editing a law would leave the
composition's cached machine code, which has the old law compiled into it, in use. The cache
here adds to numba's key a digest of every compiled function the function calls (their
bytecode and constants, recursively) and of the plain constants (ints, floats, tuples: the
buffer offsets) it reads from module globals, so a change to any of them compiles it again.

Functions it cannot see through: a compiled function reached through a container (a list or
a dict) rather than a module global or a module attribute. The laws only call module globals.
"""

from __future__ import annotations

import hashlib
import types as pytypes
from collections.abc import Callable
from typing import Any

from numba import njit
from numba.core import typeinfer
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher

_CONSTANTS = (int, float, bool, str, bytes, tuple, type(None))
_OPTIONS = {"nogil": True, "inline": "always"}  # what decorate() passes to njit
"""numba's options for every law: no GIL, and inlined where another law calls it (a call
between compiled functions is not inlined otherwise, and passing a law's arrays cost the
assembly 1.5 µs a cycle). Part of the cache key."""


def _code_names(code: pytypes.CodeType, names: set[str]) -> None:
    names.update(code.co_names)
    for const in code.co_consts:
        if isinstance(const, pytypes.CodeType):
            _code_names(const, names)


def _hash_code(code: pytypes.CodeType, digest: Any) -> None:
    digest.update(code.co_code)
    for const in code.co_consts:
        if isinstance(const, pytypes.CodeType):
            _hash_code(const, digest)
        else:
            digest.update(repr(const).encode())


def _hash_function(func: Callable[..., Any], digest: Any, seen: set[int]) -> None:
    """Hash ``func``'s code, its compiled callees (recursively) and the constants it reads."""
    if id(func) in seen:
        return
    seen.add(id(func))
    _hash_code(func.__code__, digest)
    names: set[str] = set()
    _code_names(func.__code__, names)
    scope = func.__globals__
    for name in sorted(names):
        if name not in scope:
            continue
        value = scope[name]
        digest.update(name.encode())
        if isinstance(value, Dispatcher):
            _hash_function(value.py_func, digest, seen)
        elif isinstance(value, pytypes.ModuleType):
            for attribute in sorted(names):
                member = getattr(value, attribute, None)
                if isinstance(member, Dispatcher):
                    _hash_function(member.py_func, digest, seen)
        elif isinstance(value, _CONSTANTS):
            digest.update(repr(value).encode())


def dependency_digest(func: Callable[..., Any]) -> str:
    """The digest this module's cache adds to numba's key for ``func`` (hex)."""
    digest = hashlib.sha256()
    _hash_function(func, digest, set())
    return digest.hexdigest()


class _DependencyCache(FunctionCache):
    """numba's function cache, keyed also on :func:`dependency_digest`."""

    def _index_key(self, sig: Any, codegen: Any) -> tuple[Any, ...]:
        key: tuple[Any, ...] = super()._index_key(sig, codegen)
        return (*key, dependency_digest(self._py_func), repr(sorted(_OPTIONS.items())))


def compiled(signature: Any) -> Callable[[Callable[..., Any]], Any]:
    """Compile a function for ``signature`` at import (or load it from the on-disk cache),
    without the GIL, like :func:`qpwipe._compiled.compiled`; the cache is invalidated when a
    compiled function it calls, or a constant it reads, changes."""

    def decorate(func: Callable[..., Any]) -> Any:
        dispatcher = njit(nogil=True, inline="always")(func)
        setattr(dispatcher, "_cache", _DependencyCache(func))  # noqa: B010 - numba's slot
        with typeinfer.register_dispatcher(dispatcher):
            dispatcher.compile(signature)
        dispatcher.disable_compile()
        return dispatcher

    return decorate
