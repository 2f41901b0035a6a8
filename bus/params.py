"""Typed parameter records and the one parser that reads them from a TOML table.

A record is a frozen dataclass whose every field is declared with :func:`param`: its
default, unit, bounds or choices and a one-line doc. :func:`parse_record` turns a table
into such a record and rejects, as a one-line :class:`~commflock.bus.errors.ScenarioError`
naming the file and the dotted field, an unknown key (with the nearest known name), a
value of the wrong type or one out of range. The same metadata writes the parameter
reference in ``docs/scenarios.md`` (:mod:`commflock.bus.params_reference`).

Field types a record may use: ``float``, ``int``, ``bool``, ``str``, :data:`Point`
(``[x, y]``), :data:`Points` (``[[a, b], ...]``), :data:`Tables` (an array of tables, whose
inner structure its reader checks), each optionally ``| None`` (None: "not given", for a
default that depends on other values, described by ``default_doc``).

>>> from dataclasses import dataclass
>>> @dataclass(frozen=True)
... class Demo:
...     k_phi: float = param(1.0, unit="1/m", lo=0.0, doc="weight exponent")
>>> parse_record(Demo, {"k_phi": 2}, source="demo.toml", path="params")
Demo(k_phi=2.0)
>>> parse_record(Demo, {"k_phy": 2}, source="demo.toml", path="params")
Traceback (most recent call last):
...
commflock.bus.errors.ScenarioError: demo.toml: field 'params.k_phy': unknown parameter; did you mean 'k_phi'? (known: k_phi)
"""

from __future__ import annotations

import dataclasses
import difflib
import functools
import math
import types
import typing
from dataclasses import dataclass
from typing import Any, Iterable

from commflock.bus.errors import ScenarioError

__all__ = [
    "Point",
    "Points",
    "Tables",
    "ParamInfo",
    "InvalidParam",
    "param",
    "param_info",
    "record_params",
    "parse_record",
    "parse_value",
    "unknown_key",
    "is_record",
    "optional_type",
]

#: a point ``[x, y]`` [m] in TOML
Point = tuple[float, float]
#: a list of number pairs ``[[a, b], ...]`` in TOML
Points = tuple[tuple[float, float], ...]
#: an array of tables ``[{...}, ...]`` in TOML, checked further by the code that reads it
Tables = tuple[dict, ...]

_META = "commflock.param"


@dataclass(frozen=True)
class ParamInfo:
    """What :func:`param` declares of one field (read by the parser and the reference)."""

    doc: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[str, ...] | None = None
    default_doc: str | None = None
    inf_ok: bool = False

    def range_text(self) -> str:
        """The allowed range as a user reads it, e.g. ``> 0``, ``0 .. 1``, ``''`` (any)."""
        if self.choices is not None:
            return " / ".join(self.choices)
        lo = None if self.lo is None else f"{'>' if self.lo_open else '>='} {self.lo:g}"
        hi = None if self.hi is None else f"{'<' if self.hi_open else '<='} {self.hi:g}"
        if lo and hi:
            return f"{lo}, {hi}"
        return lo or hi or ""


class InvalidParam(ValueError):
    """A record's own check (``__post_init__``) rejects a value: names the field and why."""

    def __init__(self, name: str, problem: str) -> None:
        self.name = name
        self.problem = problem
        super().__init__(f"{name}: {problem}")


def param(default: Any, *, doc: str, unit: str = "", lo: float | None = None, hi: float | None = None,
          lo_open: bool = False, hi_open: bool = False, choices: Iterable[str] | None = None,
          default_doc: str | None = None, inf_ok: bool = False) -> Any:
    """Declare one field of a parameter record.

    Parameters
    ----------
    default
        The value when the key is absent (None with ``default_doc``: derived by the reader).
    doc : str
        One line: what the parameter does.
    unit : str
        Its unit (``m``, ``1/m``, ``s``, ``rad``; empty when dimensionless).
    lo, hi : float, optional
        Inclusive bounds (exclusive with ``lo_open`` / ``hi_open``).
    choices : iterable of str, optional
        The allowed strings.
    default_doc : str, optional
        How a derived default is computed, for the reference (e.g. ``"0.01 d"``).
    inf_ok : bool
        Whether ``inf`` is allowed (a number field is finite otherwise).
    """
    info = ParamInfo(doc=doc, unit=unit, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open,
                     choices=tuple(choices) if choices is not None else None, default_doc=default_doc,
                     inf_ok=inf_ok)
    return dataclasses.field(default=default, metadata={_META: info})


def is_record(cls: Any) -> bool:
    """Whether ``cls`` is a parameter record (a dataclass whose fields are all :func:`param`)."""
    return (isinstance(cls, type) and dataclasses.is_dataclass(cls)
            and all(_META in f.metadata for f in dataclasses.fields(cls)))


def param_info(cls: type, name: str) -> ParamInfo:
    """The :class:`ParamInfo` of field ``name`` of record ``cls``."""
    return next(f for f in dataclasses.fields(cls) if f.name == name).metadata[_META]


@functools.cache
def record_params(cls: type) -> tuple[tuple[str, Any, Any, ParamInfo], ...]:
    """(name, type, default, info) of every field of record ``cls``, in declaration order.

    Kept per class: resolving the annotations compiles each one, and every agent reads its
    group's records as it starts (the fork server resolves them once for all its children).
    """
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name], f.default, f.metadata[_META]) for f in dataclasses.fields(cls))


def unknown_key(key: str, known: Iterable[str], source: str, field: str, what: str) -> ScenarioError:
    """The error for ``key`` that no record takes: names the nearest known key, if any."""
    names = sorted(set(known))
    near = difflib.get_close_matches(key, names, n=1, cutoff=0.6)
    hint = f"; did you mean '{near[0]}'?" if near else ""
    return ScenarioError(source, field, f"unknown parameter{hint} ({what}: {', '.join(names) or 'none'})")


def parse_record(cls: type, table: Any, *, source: str, path: str, what: str = "known") -> Any:
    """Validate ``table`` (from TOML) into an instance of the record ``cls``.

    Parameters
    ----------
    cls : type
        A frozen dataclass whose fields are declared with :func:`param`.
    table : dict
        The TOML table; absent keys take their defaults.
    source : str
        The file (for the error).
    path : str
        Dotted path of the table in the file, e.g. ``groups[0].params``.
    what : str
        How the error lists the known keys (``"known"``, ``"flocking on a disc takes"``).

    Raises
    ------
    ScenarioError
        On an unknown key, a wrong type or an out-of-range value, naming ``path.key``.
    """
    if not isinstance(table, dict):
        raise ScenarioError(source, path, f"expected a table, got {type(table).__name__}")
    fields = record_params(cls)
    names = [name for name, *_ in fields]
    for key in table:
        if key not in names:
            raise unknown_key(key, names, source, f"{path}.{key}", what)
    values = {name: parse_value(table[name], kind, info, source=source, field=f"{path}.{name}")
              for name, kind, _, info in fields if name in table}
    try:
        return cls(**values)
    except InvalidParam as exc:
        raise ScenarioError(source, f"{path}.{exc.name}", exc.problem) from None


def parse_value(value: Any, kind: Any, info: ParamInfo, *, source: str, field: str) -> Any:
    """One TOML value checked against a field's type and bounds (see the module docstring)."""
    optional, kind = optional_type(kind)
    if value is None and optional:
        return None
    if kind is float:
        out = _number(value, source, field, inf_ok=info.inf_ok)
    elif kind is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(source, field, f"expected an integer, got {value!r}")
        out = value
    elif kind is bool:
        if not isinstance(value, bool):
            raise ScenarioError(source, field, f"expected true or false, got {value!r}")
        return value
    elif kind is str:
        if not isinstance(value, str):
            raise ScenarioError(source, field, f"expected a string, got {value!r}")
        if info.choices is not None and value not in info.choices:
            raise ScenarioError(source, field, f"must be one of {', '.join(info.choices)}; got {value!r}")
        return value
    elif kind == Point:
        return _pair(value, source, field)
    elif kind == Points:
        if not isinstance(value, list):
            raise ScenarioError(source, field, f"expected a list of pairs [[a, b], ...], got {value!r}")
        return tuple(_pair(v, source, f"{field}[{i}]") for i, v in enumerate(value))
    elif kind == Tables:
        if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
            raise ScenarioError(source, field, f"expected an array of tables [{{...}}, ...], got {value!r}")
        return tuple(dict(v) for v in value)
    else:  # a record declared with a type the parser does not know is a programming error
        raise TypeError(f"{field}: no parser for parameter type {kind!r}")
    _check_range(out, info, source, field)
    return out


def optional_type(kind: Any) -> tuple[bool, Any]:
    """(whether ``kind`` is ``X | None``, X) of a field's annotation."""
    if isinstance(kind, types.UnionType) or typing.get_origin(kind) is typing.Union:
        args = [a for a in typing.get_args(kind) if a is not type(None)]
        if len(args) == 1:
            return True, args[0]
    return False, kind


def _number(value: Any, source: str, field: str, *, inf_ok: bool = False) -> float:
    if (isinstance(value, bool) or not isinstance(value, (int, float)) or math.isnan(value)
            or (math.isinf(value) and not inf_ok)):
        raise ScenarioError(source, field, f"expected a {'number' if inf_ok else 'finite number'}, got {value!r}")
    return float(value)


def _pair(value: Any, source: str, field: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise ScenarioError(source, field, f"expected a pair [a, b] of two finite numbers, got {value!r}")
    return (_number(value[0], source, field), _number(value[1], source, field))


def _check_range(value: float, info: ParamInfo, source: str, field: str) -> None:
    low = info.lo is not None and (value <= info.lo if info.lo_open else value < info.lo)
    high = info.hi is not None and (value >= info.hi if info.hi_open else value > info.hi)
    if low or high:
        unit = f" {info.unit}" if info.unit else ""
        raise ScenarioError(source, field, f"must be {info.range_text()}{unit}, got {value:g}")
