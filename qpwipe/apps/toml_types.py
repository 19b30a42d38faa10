"""Exact TOML types for a settings dataclass, read from its field annotations.

A scenario file is parsed by :mod:`tomllib` into Python values, and each section fills one
frozen dataclass. The dataclasses' own checks convert with ``float()``, which takes the string
``"900"`` and the boolean ``true`` as numbers; here every value is held to its field's
annotation first, so that a string or a boolean where a number belongs is an error naming the
key and the type. The rules, by annotation:

* ``float``: a TOML float or integer (converted to ``float``), never a boolean;
* ``int``: a TOML integer, never a float or a boolean;
* ``bool``, ``str``: exactly that type;
* ``tuple[X, ...]``, ``Collection[X]``, ``frozenset[X]``: an array whose items are ``X``;
  ``tuple[X, Y, Z]``: an array of exactly that length, item by item;
* ``Literal[...]``: one of the listed values; ``X | None``: ``X`` (TOML has no null);
* anything else (a nested dataclass, a class the file cannot spell): left to the dataclass.

The rules follow the annotations, so a section added to the scenario gets them for free.
"""

from __future__ import annotations

import collections.abc
import dataclasses
import types
import typing
from functools import cache
from typing import Any

_TOML_NAMES = {bool: "a boolean", int: "an integer", float: "a float", str: "a string",
               list: "an array", tuple: "an array", dict: "a table"}


def _toml_type(value: Any) -> str:
    """What the TOML file held, in TOML's words."""
    for cls, name in _TOML_NAMES.items():
        if isinstance(value, cls):
            return name
    return type(value).__name__


def _expected(hint: Any) -> str:
    """The annotation in words, for the message."""
    if hint is float:
        return "a number"
    if hint is int:
        return "an integer"
    if hint is bool:
        return "a boolean (true or false)"
    if hint is str:
        return "a string"
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Literal:
        return "one of " + ", ".join(repr(a) for a in args)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_expected(a) for a in args if a is not type(None))
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        return f"an array of {_plural(args[0])}"
    if origin is tuple:
        return f"an array of {len(args)} {_plural(args[0]) if len(set(args)) == 1 else 'items'}"
    if origin in (frozenset, set, list, collections.abc.Collection, collections.abc.Sequence):
        return f"an array of {_plural(args[0]) if args else 'items'}"
    return getattr(hint, "__name__", str(hint))


def _plural(hint: Any) -> str:
    words = {float: "numbers", int: "integers", bool: "booleans", str: "strings"}
    if hint in words:
        return words[hint]
    return f"({_expected(hint)})"


def check_value(value: Any, hint: Any) -> tuple[bool, Any]:
    """``(True, converted value)`` when ``value`` (as :mod:`tomllib` gives it) has the type
    ``hint`` names, ``(False, None)`` otherwise. Integers become floats where a float belongs
    and arrays become tuples (nested)."""
    if hint is Any:
        return True, value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False, None
        return True, float(value)
    if hint in (int, bool, str):
        if hint is int and isinstance(value, bool):
            return False, None
        return isinstance(value, hint), value
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin is typing.Literal:
        ok = any(value == a and type(value) is type(a) for a in args)
        return ok, value
    if origin in (typing.Union, types.UnionType):
        for member in args:
            if member is type(None):
                if value is None:
                    return True, None
                continue
            ok, converted = check_value(value, member)
            if ok:
                return True, converted
        return False, None
    if origin is tuple or origin in (frozenset, set, list, collections.abc.Collection,
                                     collections.abc.Sequence):
        if not isinstance(value, list | tuple):
            return False, None
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            if len(value) != len(args):
                return False, None
            item_hints = list(args)
        else:
            item_hints = [args[0] if args else Any] * len(value)
        items = []
        for item, item_hint in zip(value, item_hints, strict=True):
            ok, converted = check_value(item, item_hint)
            if not ok:
                return False, None
            items.append(converted)
        return True, tuple(items)
    return True, value  # a type the file cannot spell: the dataclass checks it


@cache
def field_hints(cls: type) -> dict[str, Any]:
    """The resolved annotation of each field of the dataclass ``cls``."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def toml_repr(value: Any) -> str:
    """``value`` as it would be written in TOML (``true``, ``"0.1"``, ``[1, 2]``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list | tuple):
        return "[" + ", ".join(toml_repr(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {toml_repr(v)}" for k, v in value.items()) + "}"
    return repr(value)


def check_fields(section: str, cls: type, values: dict[str, Any]
                 ) -> tuple[dict[str, Any], list[tuple[str, str]]]:
    """Hold each value of ``values`` (keys of the dataclass ``cls``) to its annotation.

    Returns:
        The converted values of the keys that passed, and a ``(section.key, message)`` for
        each key that did not (``"expected a number, got a string ("0.1")"``).
    """
    hints = field_hints(cls)
    converted: dict[str, Any] = {}
    problems: list[tuple[str, str]] = []
    for key, value in values.items():
        hint = hints.get(key, Any)
        ok, result = check_value(value, hint)
        if ok:
            converted[key] = result
        else:
            problems.append((f"{section}.{key}", f"expected {_expected(hint)}, got "
                             f"{_toml_type(value)} ({toml_repr(value)})"))
    return converted, problems


__all__ = ["check_fields", "check_value", "field_hints", "toml_repr"]
