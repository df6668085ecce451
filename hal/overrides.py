"""KEY=VALUE settings (``strata ... --set hal.period_s=0.05``), each value read as its
field wants and checked by the one coercer (:mod:`hal.coerce`).
"""

from __future__ import annotations

import dataclasses
import enum
import tomllib
import types
import typing
from collections.abc import Iterable
from typing import Any

from hal.coerce import Spec, _bad, _hints, _is_section, _join, _kind, _spec, coerce_value
from hal.errors import ConfigError

__all__ = ["field_type", "parse_overrides", "parse_value"]


def field_type(cls: type[Any], dotted: str, where: str = "") -> tuple[Any, Spec]:
    """The type hint and range of ``a.b.c`` below the settings class ``cls`` (whose
    table is at ``where``)."""
    node: Any = cls
    parts = dotted.split(".")
    spec = Spec()
    for i, part in enumerate(parts):
        path = _join(where, ".".join(parts[: i + 1]))
        if typing.get_origin(node) is dict:  # an open table: any key, of its value type
            node, spec = typing.get_args(node)[1], Spec()
            continue
        if not _is_section(node):
            parent = _join(where, ".".join(parts[:i]))
            raise ConfigError(f"unknown setting {path}: {parent} is not a table")
        fields = {f.name: f for f in dataclasses.fields(node)}
        if part not in fields:
            raise ConfigError(f"unknown setting {path}; known here: {', '.join(fields)}")
        node, spec = _hints(node)[part], _spec(fields[part])
    return node, spec


def parse_value(tp: Any, text: str, path: str, spec: Spec | None = None) -> Any:
    """The string ``text`` read as the type ``tp`` wants (true/false, an integer, a
    number, a TOML list or table, else the string itself); the coercer checks it."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        tp = next(a for a in typing.get_args(tp) if a is not type(None))
        origin = typing.get_origin(tp)
    if tp is str or (isinstance(tp, type) and issubclass(tp, enum.Enum)):
        try:  # a quoted TOML string is its content; anything else the text as given
            v = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            return text
        return v if isinstance(v, str) else text
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        if tp in (bool, int, float) or origin in (tuple, dict) or _is_section(tp):
            raise _bad(path, _kind(tp, spec or Spec()), text) from None
        return text


def parse_overrides(items: Iterable[str], cls: type[Any], where: str = "") -> dict[str, Any]:
    """``["a.b=1", "c=true"]`` -> ``{"a": {"b": 1}, "c": True}``, each value read as its
    field in ``cls`` wants and checked; an unknown key, a missing ``=``, a key given
    twice or a bad value is a :class:`ConfigError` naming it."""
    out: dict[str, Any] = {}
    seen: set[str] = set()
    for item in items:
        key, sep, text = (x.strip() for x in item.partition("="))
        if not sep or not key:
            raise ConfigError(f"expected KEY=VALUE (e.g. hal.period_s=0.05), got {item!r}")
        if key in seen:
            raise ConfigError(f"{_join(where, key)} is given twice")
        seen.add(key)
        tp, spec = field_type(cls, key, where)
        path = _join(where, key)
        value = parse_value(tp, text, path, spec)
        coerce_value(tp, spec, value, path)  # one line naming the key, now
        node = out
        *parents, leaf = key.split(".")
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = value
    return out
