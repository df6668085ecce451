"""The one coercer: a nested dict (a TOML table, a recorded JSON config) into a tree of
dataclasses, checked field by field.

A settings class is a dataclass deriving from :class:`Section`; each field's type hint
says what it takes and :func:`setting` declares its range next to it::

    @dataclass
    class HalConfig(Section):
        period_s: float = setting(1 / 30, gt=0)

The rules, the same for every table of every file:

* an unknown key, a value of the wrong type or out of range is a
  :class:`~hal.errors.ConfigError` of one line naming the dotted key, what came and
  what was wanted (``hal.period_s must be a number > 0, got 0``);
* ``bool`` is not an ``int``; an ``int`` is accepted for a ``float``; numbers are
  finite; a ``tuple[...]`` takes a list; an enum takes its value; a nested
  :class:`Section` takes a table; ``dict[str, X]`` is an open table of ``X``;
* a missing key keeps the field's default (a field without one is required).

Building a :class:`Section` directly (``DriveConfig(torque_limit_nm=-1)``) runs the
same checks in ``__post_init__``. Imports only the standard library and
:mod:`hal.errors`, so every layer (hal, sim_backend, the numpy-only learner) can use it.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import enum
import math
import types
import typing
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any, Self, TypeVar

from hal.errors import ConfigError

T = TypeVar("T")
_KEY = "strata"
#: the dotted path of the table being built, for __post_init__'s messages
_WHERE: contextvars.ContextVar[str | None] = contextvars.ContextVar("strata_where", default=None)


@dataclasses.dataclass(frozen=True)
class Spec:
    """The range of one field: bounds (for a tuple: of each item), allowed values,
    allowed tuple lengths, or a check returning what is wanted when ``v`` is bad."""

    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    choices: tuple[Any, ...] | None = None
    lengths: tuple[int, ...] | None = None
    check: Callable[[Any], str | None] | None = None

    def want(self) -> str:
        """The range in words: ``> 0``, ``in [0, 1]``, ``in (0, 1)``."""
        lo = ("(", self.gt) if self.gt is not None else ("[", self.ge)
        hi = (")", self.lt) if self.lt is not None else ("]", self.le)
        if lo[1] is not None and hi[1] is not None:
            return f"in {lo[0]}{_num(lo[1])}, {_num(hi[1])}{hi[0]}"
        if lo[1] is not None:
            return f"{'>' if lo[0] == '(' else '>='} {_num(lo[1])}"
        if hi[1] is not None:
            return f"{'<' if hi[0] == ')' else '<='} {_num(hi[1])}"
        return ""

    def in_range(self, v: float) -> bool:
        return not (
            (self.ge is not None and v < self.ge)
            or (self.gt is not None and v <= self.gt)
            or (self.le is not None and v > self.le)
            or (self.lt is not None and v >= self.lt)
        )


def _num(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def setting(
    default: Any = dataclasses.MISSING,
    *,
    default_factory: Any = dataclasses.MISSING,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    lt: float | None = None,
    choices: Iterable[Any] | None = None,
    lengths: Iterable[int] | None = None,
    check: Callable[[Any], str | None] | None = None,
) -> Any:
    """A dataclass field with its range (``ge``/``gt``/``le``/``lt`` bounds, ``choices``,
    tuple ``lengths``, or ``check(v) -> None | what is wanted``) in its metadata."""
    spec = Spec(
        ge,
        gt,
        le,
        lt,
        tuple(choices) if choices is not None else None,
        tuple(lengths) if lengths is not None else None,
        check,
    )
    return dataclasses.field(
        default=default, default_factory=default_factory, metadata={_KEY: spec}
    )


def _bad(path: str, want: str, got: Any) -> ConfigError:
    return ConfigError(f"{path} must be {want}, got {got!r}")


def _spec(f: dataclasses.Field[Any]) -> Spec:
    return f.metadata.get(_KEY) or Spec()


_HINTS: dict[type, dict[str, Any]] = {}


def _hints(cls: type) -> dict[str, Any]:
    if cls not in _HINTS:
        _HINTS[cls] = typing.get_type_hints(cls)
    return _HINTS[cls]


def _is_section(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _kind(tp: Any, spec: Spec) -> str:
    """What ``tp`` wants, in words, for the messages."""
    rng = spec.want()
    if spec.choices is not None:
        return "one of " + ", ".join(repr(c) for c in spec.choices)
    if tp is bool:
        return "true or false"
    if tp is int:
        return f"an integer {rng}".rstrip()
    if tp is float:
        # "in [0, 1]" alone: a range of numbers (the message older checks gave)
        return rng if rng.startswith("in ") else f"a number {rng}".rstrip()
    if tp is str:
        return "a string"
    if isinstance(tp, type) and issubclass(tp, enum.Enum):
        return "one of " + ", ".join(repr(m.value) for m in tp)
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin is tuple:
        item = _kind(args[0], Spec(spec.ge, spec.gt, spec.le, spec.lt))
        if len(args) == 2 and args[1] is Ellipsis:
            n = " or ".join(str(k) for k in spec.lengths) + " " if spec.lengths else ""
            return f"a list of {n}items, each {item}"
        return f"a list of {len(args)} items, each {item}"
    if _is_section(tp) or origin is dict:
        return "a table"
    return str(tp)


def coerce_value(tp: Any, spec: Spec, v: Any, path: str) -> Any:
    """``v`` as type ``tp`` within ``spec``, or a :class:`ConfigError` naming ``path``."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if v is None and type(None) in args:
            return None
        (tp,) = [a for a in args if a is not type(None)]
        return coerce_value(tp, spec, v, path)
    out: Any
    if tp is Any:
        out = v
    elif _is_section(tp):
        out = coerce(tp, v, path)
    elif origin is dict:
        if not isinstance(v, Mapping):
            raise _bad(path, "a table", v)
        out = {str(k): coerce_value(args[1], Spec(), x, f"{path}.{k}") for k, x in v.items()}
    elif origin is tuple:
        if not isinstance(v, list | tuple):
            raise _bad(path, _kind(tp, spec), v)
        if len(args) == 2 and args[1] is Ellipsis:
            if spec.lengths is not None and len(v) not in spec.lengths:
                raise _bad(path, _kind(tp, spec), v)
            types_ = [args[0]] * len(v)
        elif len(v) != len(args):
            raise _bad(path, _kind(tp, spec), v)
        else:
            types_ = list(args)
        item = Spec(spec.ge, spec.gt, spec.le, spec.lt, spec.choices)
        try:
            out = tuple(coerce_value(t, item, x, path) for t, x in zip(types_, v, strict=True))
        except ConfigError:
            raise _bad(path, _kind(tp, spec), v) from None
    elif tp is bool:
        if not isinstance(v, bool):
            raise _bad(path, _kind(tp, spec), v)
        out = v
    elif tp is int:
        if isinstance(v, bool) or not isinstance(v, int):
            raise _bad(path, _kind(tp, spec), v)
        out = v
    elif tp is float:
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise _bad(path, _kind(tp, spec), v)
        out = float(v)
    elif tp is str:
        if not isinstance(v, str):
            raise _bad(path, _kind(tp, spec), v)
        out = v
    elif isinstance(tp, type) and issubclass(tp, enum.Enum):
        try:
            out = tp(v)
        except ValueError:
            raise _bad(path, _kind(tp, spec), v) from None
    else:  # pragma: no cover - a settings class declared a type the coercer lacks
        raise TypeError(f"{path}: the coercer does not handle {tp!r}")
    if spec.choices is not None and origin is not tuple and out not in spec.choices:
        raise _bad(path, _kind(tp, spec), v)
    if tp in (int, float) and not spec.in_range(out):
        raise _bad(path, _kind(tp, spec), v)
    if spec.check is not None and (want := spec.check(out)) is not None:
        raise _bad(path, want, v)
    return out


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def coerce(cls: type[T], data: Any, where: str = "") -> T:
    """Build the dataclass ``cls`` from the table ``data`` (missing keys: defaults),
    checking every key; ``where`` is the table's dotted path in messages."""
    if isinstance(data, cls):
        return data
    with _as(cls):
        if not isinstance(data, Mapping):
            raise _bad(where or cls.__name__, "a table", data)
        fields = {f.name: f for f in dataclasses.fields(cls) if f.init}  # type: ignore[arg-type]
        hints = _hints(cls)
        kwargs: dict[str, Any] = {}
        for key, v in data.items():
            if key not in fields:
                raise ConfigError(
                    f"unknown setting {_join(where, str(key))}; known here: {', '.join(fields)}"
                )
            base = _default(fields[key])
            if isinstance(v, Mapping) and isinstance(base, Mapping | Section):
                # a partial table fills in over this field's default, which may differ
                # from its class's defaults (LearningConfig's upper_layer, say)
                v = deep_merge(to_plain(base), v)
            kwargs[key] = coerce_value(hints[key], _spec(fields[key]), v, _join(where, key))
        for name, f in fields.items():
            if name not in kwargs and _default(f) is dataclasses.MISSING:
                raise ConfigError(f"{_join(where, name)} is missing")
        token = _WHERE.set(where)
        try:
            return cls(**kwargs)
        finally:
            _WHERE.reset(token)


def _default(f: dataclasses.Field[Any]) -> Any:
    if f.default is not dataclasses.MISSING:
        return f.default
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return dataclasses.MISSING


@contextlib.contextmanager
def _as(cls: type[Any]) -> Iterator[None]:
    """Raise a ConfigError as ``cls.ERROR`` (a subclass, e.g. LearningConfigError)."""
    err = getattr(cls, "ERROR", ConfigError)
    try:
        yield
    except ConfigError as exc:
        if isinstance(exc, err):
            raise
        raise err(str(exc)) from None


def to_plain(x: Any) -> Any:
    """``x`` with sections as dicts, tuples as lists and enums as their values: what
    TOML and JSON hold."""
    if dataclasses.is_dataclass(x) and not isinstance(x, type):
        return {f.name: to_plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, Mapping):
        return {k: to_plain(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [to_plain(v) for v in x]
    if isinstance(x, enum.Enum):
        return x.value
    return x


def _rebuild(cls: type[Any], d: dict[str, Any]) -> Any:
    return coerce(cls, d, cls.WHERE)


class Section:
    """Base of every settings dataclass: checked when built, ``to_dict`` /
    ``from_dict``. Read a setting as an attribute (``cfg.hal.period_s``); a section is
    not a mapping (``cfg["hal"]`` is a TypeError). Setting an attribute after the
    section is built (``cfg.hal.period_s = v``, :meth:`update`) is checked like a
    file's value; a frozen section refuses it.
    """

    #: the dotted path of this table in the run config, for messages when built directly
    WHERE: typing.ClassVar[str] = ""
    #: the ConfigError subclass its checks raise
    ERROR: typing.ClassVar[type[ConfigError]] = ConfigError

    def __post_init__(self) -> None:
        where = _WHERE.get()
        where = self.WHERE if where is None else where
        hints = _hints(type(self))
        with _as(type(self)):
            for f in dataclasses.fields(self):  # type: ignore[arg-type]
                v = getattr(self, f.name)
                v = coerce_value(hints[f.name], _spec(f), v, _join(where, f.name))
                object.__setattr__(self, f.name, v)
            self.check(where)
        object.__setattr__(self, "_built", True)

    def check(self, where: str) -> None:
        """Checks across fields; raise :class:`ConfigError` naming the keys."""

    @classmethod
    def from_dict(cls, d: Mapping[str, Any] | None, where: str | None = None) -> Self:
        """Built from a (possibly partial) nested dict; missing keys keep their defaults."""
        return coerce(cls, {} if d is None else d, cls.WHERE if where is None else where)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dicts, lists and strings (TOML/JSON content)."""
        out: dict[str, Any] = to_plain(self)
        return out

    def __setattr__(self, name: str, value: Any) -> None:
        """Before the section is built: as a dataclass. After: a field is set as a
        file would set it (unknown key, type and range checked)."""
        fields = self.__dataclass_fields__  # type: ignore[attr-defined]
        if not self.__dict__.get("_built"):
            object.__setattr__(self, name, value)
            return
        path = _join(self.WHERE, name)
        with _as(type(self)):
            if name not in fields:
                raise ConfigError(f"unknown setting {path}; known here: {', '.join(fields)}")
            v = coerce_value(_hints(type(self))[name], _spec(fields[name]), value, path)
            object.__setattr__(self, name, v)
            self.check(self.WHERE)

    def update(self, other: Mapping[str, Any] | None = None, /, **kw: Any) -> None:
        """Set several fields at once as a file would (checked together, so a change of
        two related keys does not fail half way)."""
        with _as(type(self)):
            new = coerce(type(self), {**self.to_dict(), **dict(other or {}), **kw}, self.WHERE)
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            object.__setattr__(self, f.name, getattr(new, f.name))

    def __copy__(self) -> Any:
        return _rebuild(type(self), self.to_dict())

    def __deepcopy__(self, memo: dict[int, Any]) -> Any:
        return _rebuild(type(self), self.to_dict())

    def __reduce__(self) -> Any:  # pickled (to a worker process) as its plain dict
        return (_rebuild, (type(self), self.to_dict()))


def deep_merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """``over`` merged into a plain copy of ``base`` table by table (a table in ``over``
    updates the table in ``base`` key by key; anything else replaces). Unknown keys are
    kept: the coercer rejects them, naming them."""
    out: dict[str, Any] = to_plain(base)
    for key, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], v)
        else:
            out[key] = to_plain(v)
    return out
