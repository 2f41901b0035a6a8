"""A table of typed columns, written as Parquet (pyarrow) or CSV (the standard library).

Parquet keeps each column's type, nulls included, so ``pandas.read_parquet`` gives back
the frame as built; it needs pyarrow, an optional dependency (``commflock[tables]``), as
a run needs none of its 100-odd MB. CSV needs nothing: a null is an empty cell.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Sequence

from commflock.bus.errors import CommflockError

__all__ = ["Column", "Table", "FORMATS", "write_table", "parquet_available"]

Kind = Literal["int", "float", "str", "bool"]
FORMATS = ("parquet", "csv")


@dataclass(frozen=True)
class Column:
    """A column: its name (with its unit as a suffix, ``t_s``, ``x_m``), type and meaning."""

    name: str
    kind: Kind
    doc: str = ""


@dataclass
class Table:
    """Named typed columns of equal length, filled a row at a time by :meth:`append`."""

    name: str
    columns: tuple[Column, ...]
    data: dict[str, list[Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for c in self.columns:
            self.data.setdefault(c.name, [])

    def append(self, *values: Any) -> None:
        """Add one row, values in column order (None for a null)."""
        if len(values) != len(self.columns):
            raise ValueError(f"{self.name}: a row of {len(values)} values for {len(self.columns)} columns")
        for c, v in zip(self.columns, values):
            self.data[c.name].append(v)

    def __len__(self) -> int:
        return len(self.data[self.columns[0].name]) if self.columns else 0


def parquet_available() -> bool:
    """Whether pyarrow can be imported (Parquet can be written)."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def write_table(table: Table, folder: Path, fmt: str) -> Path:
    """Write ``table`` to ``folder/<name>.parquet`` or ``folder/<name>.csv``; the path.

    Raises
    ------
    CommflockError
        If ``fmt`` is Parquet and pyarrow is not installed.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    if fmt == "parquet":
        return _write_parquet(table, folder / f"{table.name}.parquet")
    if fmt == "csv":
        return _write_csv(table, folder / f"{table.name}.csv")
    raise ValueError(f"unknown table format {fmt!r} (one of {', '.join(FORMATS)})")


def _write_parquet(table: Table, path: Path) -> Path:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise CommflockError("Parquet needs pyarrow: pip install 'commflock[tables]', or write CSV "
                             "(--csv DIR)") from None
    types = {"int": pa.int64(), "float": pa.float64(), "str": pa.string(), "bool": pa.bool_()}
    schema = pa.schema([pa.field(c.name, types[c.kind], metadata={"doc": c.doc} if c.doc else None)
                        for c in table.columns])
    pq.write_table(pa.Table.from_pydict(table.data, schema=schema), path)
    return path


def _write_csv(table: Table, path: Path) -> Path:
    names: Sequence[str] = [c.name for c in table.columns]
    with open(path, "w", newline="") as fh:
        out = csv.writer(fh)
        out.writerow(names)
        # repr of a float is the shortest text that reads back to the same number
        out.writerows(["" if v is None else repr(float(v)) if isinstance(v, float) else v for v in row]
                      for row in zip(*(table.data[n] for n in names)))
    return path
