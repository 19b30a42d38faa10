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
An intrinsic's code (its typing and code generation) is part of the digest too.

:func:`call_law` calls a compiled law by its address (:func:`law_address`), so that one
compiled function can run laws it does not know when it is compiled, the laws of tasks and
limits added to a controller, and still be cached: the address is data, read at run time.
"""

from __future__ import annotations

import hashlib
import types as pytypes
from collections.abc import Callable
from typing import Any

from numba import njit, types
from numba.core import cgutils, typeinfer
from numba.core.caching import FunctionCache
from numba.core.dispatcher import Dispatcher
from numba.core.extending import _Intrinsic as Intrinsic
from numba.extending import intrinsic

from qpwipe._compiled import F1, F2, R1, F, void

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
        elif isinstance(value, Intrinsic):
            _hash_code(value._defn.__code__, digest)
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


LAW_SIGNATURE = void(F1, R1, R1, R1, R1, F, F2, F1, F1)
"""The signature of a task's or a limit's law, ``rows(buffer, terms, q, dq, f_ext, dt, A, b,
w)`` (:data:`qpwipe.control.tasks.task.ROWS_SIGNATURE`): what :func:`call_law` calls."""
_LAW_ARGS = tuple(LAW_SIGNATURE.args)


def law_address(law: Any) -> int:
    """The address of ``law``'s machine code for :data:`LAW_SIGNATURE` (numba's own calling
    convention), for :func:`call_law`; valid while ``law`` is alive.

    Raises:
        TypeError: ``law`` is not a numba function compiled for :data:`LAW_SIGNATURE`.
    """
    overloads = getattr(law, "overloads", {})
    if _LAW_ARGS not in overloads:
        raise TypeError(f"{law!r} is not compiled for {LAW_SIGNATURE}")
    result = overloads[_LAW_ARGS]
    return int(result.library.get_pointer_to_function(result.fndesc.llvm_func_name))


def _same_array(given: Any, declared: Any) -> bool:
    """An argument of ``given`` type can be passed where the law declares ``declared``: the
    same scalar, or an array of the same dtype, dimensions and layout (a writable array
    where the law reads only has the same machine representation)."""
    if isinstance(declared, types.Array):
        return (isinstance(given, types.Array) and given.dtype == declared.dtype
                and given.ndim == declared.ndim and given.layout == declared.layout)
    return bool(given == declared)


@intrinsic
def _call_law(typingctx, address, buffer, terms, q, dq, f_ext, dt, A, b, w):  # type: ignore[no-untyped-def]  # pragma: no cover
    """Call the law at ``address`` (an int64 from :func:`law_address`) with the rest; an
    exception the law raises propagates to the caller."""
    given = (buffer, terms, q, dq, f_ext, dt, A, b, w)
    if not isinstance(address, types.Integer) or not all(
        _same_array(g, d) for g, d in zip(given, _LAW_ARGS, strict=True)
    ):
        return None

    def codegen(context, builder, signature, args):  # type: ignore[no-untyped-def]
        call_conv = context.call_conv
        law_type = call_conv.get_function_type(types.none, _LAW_ARGS)
        law = builder.inttoptr(args[0], law_type.as_pointer())
        returned = call_conv.get_return_type(types.none).pointee
        return_slot = cgutils.alloca_once(builder, returned)
        builder.store(cgutils.get_null_value(returned), return_slot)
        excinfo_type = law_type.args[1].pointee
        excinfo = cgutils.alloca_once(builder, excinfo_type, name="excinfo")
        packed = call_conv._get_arg_packer(_LAW_ARGS).as_arguments(builder, list(args[1:]))
        code = builder.call(law, [return_slot, excinfo, *packed])
        status = call_conv._get_return_status(builder, code, builder.load(excinfo))
        with cgutils.if_unlikely(builder, status.is_error):
            call_conv.return_status_propagate(builder, status)
        return context.get_dummy_value()

    return types.void(address, *given), codegen


call_law: Any = _call_law
""":func:`_call_law` as the type checker may call it, in compiled code only:
``call_law(address, buffer, terms, q, dq, f_ext, dt, A, b, w)``."""
