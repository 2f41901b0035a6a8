"""The run's Foxglove channels in one SDK context, whatever sink (an MCAP file, a WebSocket server) is on it.

Scenes and frames go on the SDK's typed channels (``SceneUpdateChannel``,
``FrameTransformsChannel``: protobuf, with the schema the SDK ships); plots on JSON
channels declared with their JSON schema (:mod:`commflock.orchestrator.views.foxglove_plots`).
Every channel of the run is opened at once, so a WebSocket client sees them all
advertised before the first tick.
"""

from __future__ import annotations

import json
from typing import Any

import msgspec

from commflock.bus.scenario import Scenario
from commflock.orchestrator.views.foxglove_plots import PLOT_TYPES, plot_schema, schema_name
from commflock.orchestrator.views.foxglove_scene import Item, channel_topics

__all__ = ["RunChannels"]


class RunChannels:
    """Every channel of a run of ``scenario``, opened in ``context``.

    Parameters
    ----------
    scenario : Scenario
        Gives the agents (two plot channels each).
    context : foxglove.Context
        The SDK context the sinks are opened on.
    """

    def __init__(self, scenario: Scenario, context: Any) -> None:
        import foxglove
        from foxglove.channels import FrameTransformsChannel, SceneUpdateChannel

        typed = {"foxglove.SceneUpdate": SceneUpdateChannel, "foxglove.FrameTransforms": FrameTransformsChannel}
        plots = {schema_name(cls): foxglove.Schema(name=schema_name(cls), encoding="jsonschema",
                                                   data=json.dumps(plot_schema(cls)).encode())
                 for cls in PLOT_TYPES}
        self.channels: dict[str, Any] = {}
        for topic, name in channel_topics(scenario).items():
            if name in typed:
                self.channels[topic] = typed[name](topic, context=context)
            else:
                self.channels[topic] = foxglove.Channel(topic, schema=plots[name], message_encoding="json",
                                                        context=context)
        self.counts = {topic: 0 for topic in self.channels}

    def log(self, item: Item) -> None:
        """Log ``item`` on its channel at its time (a topic of no channel here is dropped)."""
        channel = self.channels.get(item.topic)
        if channel is None:  # an agent the scenario does not have: nothing to draw it with
            return
        message = item.message
        if isinstance(message, msgspec.Struct):
            message = msgspec.json.encode(message)
        channel.log(message, log_time=item.t_ns)
        self.counts[item.topic] += 1

    def subscribed(self) -> bool:
        """Whether any sink takes any channel (a live server with no client takes none)."""
        return any(channel.has_sinks() for channel in self.channels.values())

    def close(self) -> None:
        for channel in self.channels.values():
            channel.close()
