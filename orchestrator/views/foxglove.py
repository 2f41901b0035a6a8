"""``commflock export LOG --foxglove OUT.mcap``: a run for Foxglove, written through its SDK.

Every recorded ``world/state``, ``status`` and ``link`` goes through
:class:`commflock.orchestrator.views.foxglove_scene.SceneBuilder` (the channels and their
schemas are listed there) and out through the SDK's MCAP writer
(:func:`foxglove.open_mcap`), in simulated-time order, each message stamped with the
simulated time of its tick. The source log's metadata (with the scenario) is copied as
the metadata record ``run``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from commflock.bus.errors import CommflockError

__all__ = ["ExportSummary", "export_foxglove"]


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_foxglove` wrote: the file, ticks, agents, messages per topic."""

    out: Path
    ticks: int
    agents: int
    messages: dict[str, int] = field(default_factory=dict)


def export_foxglove(log_path: Path, out: Path) -> ExportSummary:
    """Write the run recorded in ``log_path`` to ``out`` for Foxglove.

    Parameters
    ----------
    log_path : Path
        A commflock log (``log.mcap``); it must carry its scenario, as every run's does.
    out : Path
        The ``.mcap`` file to write (overwritten).

    Returns
    -------
    ExportSummary
        The output path, ticks, agents and how many messages each channel got (channels
        that got none are left out).

    Raises
    ------
    CommflockError
        If ``out`` is not an ``.mcap`` path or is the log itself or cannot be written, or
        the log cannot be read, has no scenario or no ``world/state`` messages.
    """
    import foxglove
    from foxglove.mcap import MCAPCompression, MCAPWriteOptions

    from commflock.bus.log import read_log
    from commflock.bus.scenario import scenario_from_dict
    from commflock.orchestrator.views.foxglove_channels import RunChannels
    from commflock.orchestrator.views.foxglove_scene import BODIES, SceneBuilder

    log_path, out = Path(log_path), Path(out)
    if out.suffix.lower() != ".mcap":
        raise CommflockError(f"{out}: the Foxglove export is an MCAP file; give a name ending in .mcap")
    if out.exists() and log_path.exists() and out.resolve() == log_path.resolve():
        raise CommflockError(f"{out}: that is the log being exported; choose another output file")
    log = read_log(log_path)
    text = log.metadata.get("scenario_json")
    if not text:
        raise CommflockError(f"{log_path}: the log does not carry its scenario; cannot draw the map")
    builder = SceneBuilder(scenario_from_dict(json.loads(text)))
    items = builder.static()
    for rec in log.records:
        items.extend(builder.message(rec.key, rec.payload))
    ticks = {item.t_ns for item in items if item.topic == BODIES}
    if not ticks:
        raise CommflockError(f"{log_path}: no world/state messages to draw")
    items.sort(key=lambda item: item.t_ns)  # stable: the map, then each tick's messages as recorded
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fh = open(out, "wb")
    except OSError as exc:
        raise CommflockError(f"{out}: cannot write the Foxglove export ({exc.strerror}); choose another file") from None
    context = foxglove.Context()  # this export's own: no other sink sees its channels
    options = MCAPWriteOptions(compression=MCAPCompression.Lz4, profile="")
    with fh, foxglove.open_mcap(fh, context=context, writer_options=options) as writer:
        channels = RunChannels(builder.scenario, context)
        if log.metadata:
            writer.write_metadata("run", {str(k): str(v) for k, v in log.metadata.items()})
        for item in items:
            channels.log(item)
        channels.close()
    return ExportSummary(out=out, ticks=len(ticks), agents=builder.scenario.agent_count,
                         messages={t: n for t, n in channels.counts.items() if n})
