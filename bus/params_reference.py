"""The parameter reference of ``docs/scenarios.md``, generated from the parameter records.

``python -m commflock.bus.params_reference docs/scenarios.md`` rewrites the section
between :data:`BEGIN` and :data:`END` of that file (the rest is written by hand); without
an argument it prints the section. A test fails when the file and the records disagree.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path
from typing import Any

from commflock.bus.params import Point, Points, Tables, optional_type, record_params
from commflock.bus.settings import BEHAVIOR_SETTINGS, RadioSettings, TwoLevelSettings
from commflock.bus.vehicles import VEHICLE_SETTINGS

__all__ = ["BEGIN", "END", "params_reference", "with_reference"]

BEGIN = "<!-- BEGIN generated parameters: python -m commflock.bus.params_reference docs/scenarios.md -->"
END = "<!-- END generated parameters -->"

_TYPE_NAMES = {float: "number", int: "integer", bool: "bool", str: "string", Point: "[a, b]",
               Points: "[[a, b], ...]", Tables: "[{...}, ...]"}


def params_reference() -> str:
    """The generated section: one table per behavior, the two levels, each vehicle kind and the radio."""
    lines = [BEGIN, "", "## Parameters (generated)", "",
             "Generated from the records in `bus/settings.py` and `bus/vehicles.py`; do not edit by hand.",
             "A group's `params` takes the keys of its behavior, of its vehicle kind and of the two levels;",
             "any other key is an error naming the nearest known one. A default in words is computed from",
             "other values when the key is absent.", ""]
    for name, cls in BEHAVIOR_SETTINGS.items():
        lines += _table(f"### `{name}` (`groups.params`)", cls)
    lines += _table("### Two levels (`groups.params`, every behavior)", TwoLevelSettings)
    for kind, cls in VEHICLE_SETTINGS.items():
        lines += _table(f"### Vehicle `{kind.value}` (`groups.params`)", cls)
    lines += _table("### Radio (`radio.params`)", RadioSettings)
    lines.append(END)
    return "\n".join(lines)


def _table(title: str, cls: type) -> list[str]:
    out = [title, "", (cls.__doc__ or "").strip().splitlines()[0], ""]
    rows = record_params(cls)
    if not rows:
        return out + ["No parameters.", ""]
    out += ["| param | type | default | unit | range | meaning |", "|---|---|---|---|---|---|"]
    for name, kind, default, info in rows:
        out.append(f"| `{name}` | {_type_name(kind)} | {_default(default, info.default_doc)} | {info.unit} | "
                   f"{info.range_text()} | {info.doc} |")
    return out + [""]


def _type_name(kind: Any) -> str:
    optional, kind = optional_type(kind)
    return _TYPE_NAMES.get(kind, str(kind))


def _default(value: Any, doc: str | None) -> str:
    if doc is not None:
        return doc
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f"`{value}`"
    if isinstance(value, float) and math.isinf(value):
        return "inf"
    return f"{value:g}" if isinstance(value, float) else str(value)


def with_reference(text: str) -> str:
    """``text`` (a docs file) with its generated section replaced by the current one.

    Raises
    ------
    ValueError
        If the file has no section delimited by :data:`BEGIN` and :data:`END`.
    """
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"no generated section ({BEGIN} ... {END}) in the file")
    return text[:start] + params_reference() + text[end + len(END):]


if __name__ == "__main__":
    if len(sys.argv) > 1:
        path = Path(sys.argv[1])
        path.write_text(with_reference(path.read_text()))
    else:
        print(params_reference())
