"""Every config field's valid values, declared once next to the field and checked wherever a config is built.

    lr: float = bounded(1e-3, gt=0)        # then the field's docstring, as for any field
    gamma: float = bounded(0.99, ge=0, le=1)
    augmentation: str = one_of("shift", AUGMENTATIONS)

A config dataclass calls :func:`check_fields` in its ``__post_init__``, so every way a value arrives is
checked: the dataclass built from the command line (``--set``, ``--dr2-set``), from Python
(``dr2.train(agent_args=...)``), by a sweep, or from a ``config.json`` being resumed or read, and every
``dataclasses.replace`` of it. Each field must be of its annotated type (an int is not a bool; a float
field takes an int), finite, and in its declared range; the first that is not raises :class:`ConfigError`
in one line naming the class, the field, the value and the valid range
(``SACConfig.gamma must be a number in [0, 1], got 2``). A subclass that only changes a field's default
(``augmentation: str = "crop"`` in ``CURLConfig``) keeps the range its base class declared.

Ground floor: imports nothing of ours.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import types
import typing
from dataclasses import dataclass


class ConfigError(ValueError):
    """A configuration value that cannot work (bad budget, non-positive steps, a field out of its range, ...)."""


@dataclass(frozen=True)
class Range:
    """The values a field admits: bounds (``ge``/``gt`` below, ``le``/``lt`` above) or a tuple of ``choices``."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple | None = None

    def admits(self, value) -> bool:
        if self.choices is not None:
            return value in self.choices
        return ((self.ge is None or value >= self.ge) and (self.gt is None or value > self.gt)
                and (self.le is None or value <= self.le) and (self.lt is None or value < self.lt))

    def __str__(self) -> str:
        if self.choices is not None:
            return "one of " + ", ".join(map(repr, self.choices))
        low = (f"[{self.ge:g}" if self.ge is not None else f"({self.gt:g}" if self.gt is not None else None)
        high = (f"{self.le:g}]" if self.le is not None else f"{self.lt:g})" if self.lt is not None else None)
        if low and high:
            return f"in {low}, {high}"
        if low:
            return f"{'>=' if low[0] == '[' else '>'} {low[1:]}"
        if high:
            return f"{'<=' if high[-1] == ']' else '<'} {high[:-1]}"
        return "finite"


def bounded(default, *, ge=None, gt=None, le=None, lt=None):
    """A dataclass field with ``default`` whose values must satisfy the bounds (none: any finite number)."""
    return dataclasses.field(default=default, metadata={"range": Range(ge=ge, gt=gt, le=le, lt=lt)})


def one_of(default, choices):
    """A dataclass field with ``default`` whose values must be one of ``choices``."""
    if default not in choices:
        raise ValueError(f"default {default!r} is not one of {choices!r}")
    return dataclasses.field(default=default, metadata={"range": Range(choices=tuple(choices))})


def type_name(hint) -> str:
    """``int``, ``int | None``, ``bool | 'auto'``: a field's type as an error message names it."""
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return " | ".join("None" if arm is type(None) else type_name(arm) for arm in typing.get_args(hint))
    if typing.get_origin(hint) is typing.Literal:
        return " | ".join(map(repr, typing.get_args(hint)))
    return getattr(hint, "__name__", None) or str(hint).replace("typing.", "")


def is_of_type(value, hint) -> bool:
    """Whether ``value`` is of the annotated type ``hint``, strictly: a bool is not an int, an int is a
    float; a type other than bool, int, float, str, ``Literal``, unions, tuple, list or dict admits anything."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(is_of_type(value, arm) for arm in typing.get_args(hint))
    if origin is typing.Literal:
        return any(type(value) is type(choice) and value == choice for choice in typing.get_args(hint))
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    for kind in (tuple, list, dict):
        if hint is kind or origin is kind:
            return isinstance(value, kind)
    return True


@functools.cache
def field_rules(cls) -> dict[str, tuple]:
    """``{field: (type hint, Range or None)}`` of dataclass ``cls``; a field redeclared in a subclass
    without a range keeps the range of the nearest base class that declares one."""
    hints = typing.get_type_hints(cls)
    rules = {}
    for f in dataclasses.fields(cls):
        declared = (getattr(c, "__dataclass_fields__", {}).get(f.name) for c in cls.__mro__)
        ranges = (d.metadata.get("range") for d in declared if d is not None)
        rules[f.name] = (hints[f.name], next((r for r in ranges if r is not None), None))
    return rules


def field_error(cls, name: str, value) -> str | None:
    """Why ``value`` cannot be field ``name`` of dataclass ``cls`` (one line), or None if it can."""
    hint, valid = field_rules(cls)[name]
    where = f"{cls.__name__}.{name}"
    if not is_of_type(value, hint):
        return f"{where} takes {type_name(hint)}, got {value!r}"
    if isinstance(value, float) and not math.isfinite(value):
        return f"{where} must be a finite number{f' {valid}' if valid else ''}, got {value!r}"
    if value is None or valid is None or isinstance(value, bool) or valid.admits(value):
        return None
    optional = " (or None)" if is_of_type(None, hint) else ""
    what = "" if valid.choices is not None else "a number " if is_of_type(0.5, hint) else "an integer "
    return f"{where} must be {what}{valid}{optional}, got {value!r}"


def check_fields(obj) -> None:
    """Raise :class:`ConfigError` naming the first field of dataclass instance ``obj`` that is not of its
    type, not finite, or out of its declared range (module docstring)."""
    for name in field_rules(type(obj)):
        error = field_error(type(obj), name, getattr(obj, name))
        if error:
            raise ConfigError(error)
