"""The plot messages of the Foxglove channels: one frozen struct each, its JSON schema beside it.

Foxglove's Plot and State Transitions panels read any JSON channel with a JSON schema
(encoding ``jsonschema``); these are the run's time series as such channels. Each struct
is encoded with :func:`msgspec.json.encode` and its schema is made from the struct by
:func:`msgspec.json.schema`, so the two cannot disagree. Units are in each field's
description (and so in the schema Foxglove shows).
"""

from __future__ import annotations

import json
from typing import Annotated

import msgspec

__all__ = ["AgentStatusPlot", "AgentLinkPlot", "SwarmPlot", "PLOT_TYPES", "schema_name", "plot_schema"]


def _doc(text: str) -> msgspec.Meta:
    return msgspec.Meta(description=text)


Seconds = Annotated[float, _doc("simulated time of the tick [s]")]
Tick = Annotated[int, _doc("tick k")]


class AgentStatusPlot(msgspec.Struct, frozen=True, kw_only=True):
    """One agent's state at tick k, from its ``status``."""

    t: Seconds
    k: Tick
    buffer_bytes: Annotated[int, _doc("bytes held in the agent's data buffer [bytes]")]
    lag_m: Annotated[float, _doc("tracking lag (Delta) [m]")]
    mode: Annotated[str, _doc("the behavior's mode (for the State Transitions panel)")]
    behavior: Annotated[str, _doc("the behavior's name")]
    offered_bytes: Annotated[int, _doc("bytes offered to the radio this tick [bytes]")]


class AgentLinkPlot(msgspec.Struct, frozen=True, kw_only=True):
    """One agent's radio link at tick k, from its ``link``."""

    t: Seconds
    k: Tick
    rssi_dbm: Annotated[float | None, _doc("measured RSSI [dBm]; null: no link")]
    snr_db: Annotated[float, _doc("signal-to-noise ratio [dB]")]
    prr: Annotated[float, _doc("packet reception ratio [0..1]")]
    capacity_bps: Annotated[float, _doc("link capacity [bit/s]")]
    delivered_bytes: Annotated[int, _doc("bytes delivered to the base station this tick [bytes]")]


class SwarmPlot(msgspec.Struct, frozen=True, kw_only=True):
    """The whole swarm at tick k, from ``world/state``."""

    t: Seconds
    k: Tick
    alive: Annotated[int, _doc("agents alive")]
    nearest_neighbour_mean_m: Annotated[float | None, _doc(
        "mean over the living agents of the distance to the nearest living agent, centre to centre [m]; "
        "null with fewer than two")]
    nearest_neighbour_min_m: Annotated[float | None, _doc(
        "smallest centre-to-centre distance between two living agents [m]; null with fewer than two")]
    min_gap_m: Annotated[float, _doc("smallest surface gap between two bodies this tick [m]")]
    contacts_agent_agent: Annotated[int, _doc("agent-agent contacts so far (cumulative)")]
    contacts_agent_obstacle: Annotated[int, _doc("agent-obstacle contacts so far (cumulative)")]


PLOT_TYPES: tuple[type[msgspec.Struct], ...] = (AgentStatusPlot, AgentLinkPlot, SwarmPlot)


def schema_name(cls: type[msgspec.Struct]) -> str:
    """The schema's name on its channel, e.g. ``commflock.SwarmPlot``."""
    return f"commflock.{cls.__name__}"


def plot_schema(cls: type[msgspec.Struct]) -> dict:
    """The JSON schema of ``cls``: an object schema with every field required.

    msgspec writes the struct as a ``$ref`` into ``$defs``; Foxglove wants an object at
    the top, so the one definition is lifted up (the structs are flat: no other refs).
    """
    generated = msgspec.json.schema(cls)
    name = generated["$ref"].rsplit("/", 1)[-1]
    schema = dict(generated["$defs"][name])
    schema["title"] = schema_name(cls)
    if "$ref" in json.dumps(schema):
        raise TypeError(f"{cls.__name__} must be flat: its JSON schema refers to another definition")
    return schema
