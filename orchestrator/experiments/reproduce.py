"""Registry of reproductions of the thesis's figures and propositions.

A reproduction is a function ``run(out_dir) -> ReproductionResult`` registered under the
thesis's figure or proposition id (``"fig2.7"``, ``"thm4.4.2"``), with the thesis's claim,
how it runs (``processes`` or ``library``) and whether it is a project ``extension``. Its
result states the claim's parts (:mod:`commflock.orchestrator.experiments.verdict`), from
which :func:`commflock.orchestrator.experiments.verdict.judge` computes the verdict. It
writes ``out_dir/<id>.png`` itself (see :func:`save_figure`); the registry writes
``<id>.json`` (the parts, the verdict, the figures and the note) and, when the result
carries a time series, ``<id>.csv``.

Reproductions live in the modules of :mod:`commflock.orchestrator.experiments.reproductions`, one module per
topic; every module there is imported when the registry is first listed.
"""

from __future__ import annotations

import csv
import importlib
import json
import pkgutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

from commflock.orchestrator.experiments.verdict import RAN_AS, Part, Verdict, judge

__all__ = [
    "Reproduction",
    "ReproductionResult",
    "pyplot",
    "register",
    "registry",
    "run_reproduction",
    "run_unless_finished",
    "save_figure",
]

@dataclass(frozen=True)
class ReproductionResult:
    """What one reproduction measured.

    Attributes
    ----------
    figures : dict
        The numbers it measured (JSON-serialisable), e.g. ``{"n_k_final": 41}``.
    parts : sequence of Part
        The thesis's claims checked, each with the thesis's value, ours and the band
        (:mod:`commflock.orchestrator.experiments.verdict`); at least one.
    note : str
        One or two sentences: what was measured against what the thesis reports, and
        why it differs when it does.
    csv_header : sequence of str, optional
        Column names of the time series, when there is one.
    csv_rows : sequence of sequences, optional
        The rows of the time series.
    """

    figures: dict[str, Any]
    parts: Sequence[Part]
    note: str
    csv_header: Sequence[str] = ()
    csv_rows: Sequence[Sequence[Any]] = field(default=())

    def __post_init__(self) -> None:
        if not self.parts or not all(isinstance(p, Part) for p in self.parts):
            raise ValueError("a reproduction result needs at least one Part")


@dataclass(frozen=True)
class Reproduction:
    """A registered reproduction: its id, a title, the thesis's claim, the function, how it runs.

    ``ran_as`` is ``"processes"`` (a run of the swarm over zenoh, measured from its log)
    or ``"library"`` (the library functions called in-process); ``extension`` marks a
    row that checks something of the project's, not a claim of the thesis.
    """

    id: str
    title: str
    thesis: str
    run: Callable[[Path], ReproductionResult]
    ran_as: str = "library"
    extension: bool = False

    def verdict(self, result: ReproductionResult) -> Verdict:
        """The verdict of ``result`` under the policy (:func:`judge`)."""
        return judge(result.parts, extension=self.extension)


_REGISTRY: dict[str, Reproduction] = {}
_LOADED = False


def register(repro_id: str, *, title: str, thesis: str, ran_as: str = "library",
             extension: bool = False) -> Callable:
    """Register ``fn(out_dir) -> ReproductionResult`` under ``repro_id``.

    Parameters
    ----------
    repro_id : str
        The thesis's figure or proposition id, e.g. ``"fig4.7"``.
    title : str
        A short title for listings and the report.
    thesis : str
        What the thesis shows or states, in a sentence with its § or figure, for the
        report's comparison.
    ran_as : {"library", "processes"}
        How the reproduction runs.
    extension : bool, default False
        The row is the project's addition, not a claim of the thesis.
    """
    if ran_as not in RAN_AS:
        raise ValueError(f"reproduction {repro_id!r}: ran_as must be one of {RAN_AS}, got {ran_as!r}")

    def decorator(fn: Callable[[Path], ReproductionResult]) -> Callable[[Path], ReproductionResult]:
        if repro_id in _REGISTRY:
            raise ValueError(f"reproduction {repro_id!r} registered twice")
        _REGISTRY[repro_id] = Reproduction(repro_id, title, thesis, fn, ran_as, extension)
        return fn

    return decorator


def registry() -> dict[str, Reproduction]:
    """All registered reproductions, by id, in a natural order (fig2.7 before fig2.11)."""
    global _LOADED
    if not _LOADED:
        from commflock.orchestrator.experiments import reproductions

        for info in pkgutil.iter_modules(reproductions.__path__):
            importlib.import_module(f"{reproductions.__name__}.{info.name}")
        _LOADED = True
    return dict(sorted(_REGISTRY.items(), key=lambda kv: _natural_key(kv[0])))


def _natural_key(repro_id: str) -> tuple:
    parts: list[Any] = []
    token = ""
    for ch in repro_id:
        if ch.isdigit():
            token += ch
        else:
            if token:
                parts.append((0, int(token)))
                token = ""
            parts.append((1, ch))
    if token:
        parts.append((0, int(token)))
    return tuple(parts)


def run_reproduction(repro: Reproduction, out_dir: Path) -> ReproductionResult:
    """Run one reproduction and write its ``.json`` (and ``.csv``) next to its picture."""
    out_dir.mkdir(parents=True, exist_ok=True)
    result = repro.run(out_dir)
    verdict = repro.verdict(result)
    payload = {
        "id": repro.id,
        "title": repro.title,
        "thesis": repro.thesis,
        "ran_as": repro.ran_as,
        "verdict": verdict.kind,
        "verdict_text": str(verdict),
        "parts": [p.to_json() for p in result.parts],
        "note": result.note,
        "figures": result.figures,
    }
    (out_dir / f"{repro.id}.json").write_text(json.dumps(payload, indent=2, default=_jsonable) + "\n")
    if result.csv_header:
        with open(out_dir / f"{repro.id}.csv", "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(result.csv_header)
            writer.writerows(result.csv_rows)
    return result


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")


def pyplot() -> Any:
    """matplotlib's pyplot on the file backend (no display on the machines rows run on)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def run_unless_finished(scenario: Any, folder: Path) -> Path:
    """Run ``scenario`` (a :class:`~commflock.bus.scenario.Scenario`) into ``folder`` unless a finished run is there.

    A run is finished when its ``summary.json`` is written; rows that share a run, and a
    row run again, read the one already there. Returns ``folder``.
    """
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    if not (folder / "summary.json").exists():
        run_scenario(scenario, RunOptions(out_dir=folder, quiet=True))
    return folder


def save_figure(fig: Any, out_dir: Path, repro_id: str) -> Path:
    """Save a matplotlib figure as ``out_dir/<repro_id>.png`` and close it."""
    import matplotlib.pyplot as plt

    path = out_dir / f"{repro_id}.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
