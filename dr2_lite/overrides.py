"""Overrides of a config dataclass's fields, from the command line or from Python, typed and checked.

``--set lr=3e-4`` and ``dr2_args={"meta_every": "4"}`` arrive as text or loose values; :func:`parse_pairs`
reads ``KEY=VALUE`` items, :func:`typed_overrides` converts each value to its field's annotated type (or
names the field and the type it takes), and :func:`apply_overrides` is ``dataclasses.replace`` with that
conversion. Generic over dataclasses (the agent configs and :class:`dr2_lite.plugin.DR2Config` go through
it); ranges are checked where each field declares them (:mod:`dr2_lite.ranges`), not here.
"""
from __future__ import annotations

import dataclasses
import json
import types
import typing

from .ranges import ConfigError
from .ranges import type_name as _type_name

_TRUE, _FALSE = ("true", "yes", "on", "1"), ("false", "no", "off", "0")


def _coerce(value, hint):
    """``value`` as type ``hint`` (bool, int, float, str, ``Literal[...]``, ``X | None``, ``tuple[X, ...]``);
    ValueError if it is not one. Strings come from the command line (``--set lr=1e-3``), so they are parsed
    too."""
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        if value is None or (isinstance(value, str) and value.strip().lower() in ("none", "null")):
            if type(None) in args:
                return None
        for arm in (a for a in args if a is not type(None)):
            try:
                return _coerce(value, arm)
            except ValueError:
                pass
        raise ValueError
    if typing.get_origin(hint) is typing.Literal:  # one of a few named values (``"auto"``), any case
        text = value.strip().lower() if isinstance(value, str) else value
        for choice in typing.get_args(hint):
            if text == choice:
                return choice
        raise ValueError
    if typing.get_origin(hint) is tuple or hint is tuple:
        items = value.split(",") if isinstance(value, str) else value
        if not isinstance(items, (list, tuple)):
            raise ValueError
        arm = args[0] if args else None
        return tuple(items if arm in (None, typing.Any) else (_coerce(v, arm) for v in items))
    if hint is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if isinstance(value, (str, int)) and text in _TRUE + _FALSE:
            return text in _TRUE
        raise ValueError
    if hint is int:
        if isinstance(value, bool):
            raise ValueError
        number = float(value) if isinstance(value, str) else value
        if isinstance(number, (int, float)) and float(number).is_integer():
            return int(number)
        raise ValueError
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise ValueError
        return float(value)
    if hint is str:
        if isinstance(value, str):
            return value
        raise ValueError
    return value  # a field of another type (dict, ...): taken as given


def parse_pairs(items: list[str] | None, flag: str) -> dict:
    """``KEY=VALUE`` command-line items (``--set``, ``--dr2-set``, ``--slurm``) as a dict: dashes in a key
    become underscores (``meta-lr`` = ``meta_lr``), a value is JSON if it parses (``3``, ``true``,
    ``null``, ``[1, 2]``), else the string. :func:`typed_overrides` later converts to the fields' types."""
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"{flag} takes KEY=VALUE, got {item!r}")
        try:
            out[key.replace("-", "_")] = json.loads(value)
        except ValueError:
            out[key.replace("-", "_")] = value
    return out


def typed_overrides(cls, overrides: dict | None) -> dict:
    """``overrides`` of dataclass ``cls``'s fields, each converted to its field's type (``"False"`` ->
    False, ``"1e-3"`` -> 0.001, ``"none"`` -> None for an optional field). A wrong name or a value that is
    not of the field's type raises :class:`ConfigError` naming the field and the valid names or type."""
    overrides = dict(overrides or {})
    names = [f.name for f in dataclasses.fields(cls)]
    unknown = sorted(set(overrides) - set(names))
    if unknown:
        raise ConfigError(f"unknown {cls.__name__} field(s) {', '.join(unknown)}; valid: {', '.join(sorted(names))}")
    hints = typing.get_type_hints(cls)
    out = {}
    for name, value in overrides.items():
        try:
            out[name] = _coerce(value, hints[name])
        except (ValueError, TypeError):
            raise ConfigError(f"{cls.__name__}.{name} takes {_type_name(hints[name])}, got {value!r}") from None
    return out


def apply_overrides(cfg, overrides: dict):
    """``dataclasses.replace`` with :func:`typed_overrides`: values converted to the fields' types, a wrong
    field name or value named in the error."""
    return dataclasses.replace(cfg, **typed_overrides(type(cfg), overrides))
