"""The message reference (``docs/messages.md``), generated from :mod:`commflock.bus.messages`.

``python -m commflock.bus.reference > docs/messages.md`` rewrites it; a test fails when the file
and the code disagree, so the reference cannot drift.
"""

from __future__ import annotations

from commflock.bus import keys
from commflock.bus.messages import MESSAGE_TYPES, RETIRED_TYPES

__all__ = ["KEY_TABLE", "message_reference"]

#: key (under commflock/<run>/), message type, publisher -> subscribers
KEY_TABLE = [
    (keys.clock("<run>"), "clock", "world -> all"),
    (keys.world_state("<run>"), "world_state", "world -> radio, recorder, orchestrator"),
    (keys.unresponsive("<run>"), "unresponsive", "world -> orchestrator, recorder"),
    (keys.world_log("<run>"), "world_log", "world -> recorder (its copy of the senses and statuses)"),
    (keys.sense("<run>", "<id>"), "sense", "world -> agent"),
    (keys.link("<run>", "<id>"), "link", "radio -> agent"),
    (keys.inbox("<run>", "<id>"), "inbox", "radio -> agent (robot_to_robot = radio)"),
    (keys.status("<run>", "<id>"), "status", "agent -> world"),
    (keys.events("<run>"), "event", "orchestrator, recorder -> recorder"),
    (keys.base_received("<run>"), "base_received", "radio -> recorder"),
    (keys.radio_r2r("<run>"), "r2r_frames", "radio -> recorder (robot_to_robot = radio)"),
    (keys.control_stop("<run>"), "stop", "orchestrator -> agents, world, radio, watch"),
    (keys.control_stop_recorder("<run>"), "stop_recorder", "orchestrator -> recorder"),
    (keys.control_resume("<run>"), "resume", "orchestrator -> world"),
    (keys.operator_fault("<run>"), "fault_request", "operator (commflock kill, ...) -> orchestrator"),
    (keys.operator_heading("<run>"), "formation_heading", "operator (commflock steer) -> agents"),
    (keys.stats("<run>", "<role>", "<id>"), "process_stats", "every process, as it stops -> recorder"),
    (keys.alive("<run>", "<role>", "<id>"), "(liveliness token)", "every process -> orchestrator, world, agents"),
    (keys.radio_rssi("<run>"), "(queryable, msgpack {points} -> {power_dbm})", "tools -> radio"),
]


#: which messages are robot-to-robot, and how ``[radio] robot_to_robot`` delivers them
R2R_CONTRACT = [
    "## Robot-to-robot messages",
    "",
    "What one robot tells another (never the operator's or the world's own messages):",
    "",
    "| family | carried by (sender's status) | to | what a receiver gets |",
    "|---|---|---|---|",
    "| `yield` | `yield_until` (§4.3.3) | its neighbours | the sender yields through that tick |",
    "| `heading` | `heading_out` (alpha [rad], tick set) | its neighbours | the formation's steering heading |",
    "| `relay` | `relay` (to, bytes) | one robot | relayed data, `ceil(bytes / frame_bytes)` frames |",
    "| `snr` | `snr_out` (SNR [dB], tick measured) | its neighbours | the sender's SNR to the base station |",
    "| `beacon` | `beacon_out` ((destination, metric), ...) | its neighbours | one frame per destination: the sender's route metric (-1: none), with the frame's RSSI |",
    "| `data` | `data_out` ((next hop, destination, bytes), ...) | one robot each | routed data, `ceil(bytes / frame_bytes)` frames each |",
    "",
    "The sender of every frame is the agent whose key its status came on (the world refuses a",
    "status whose `id` is another's), never a payload field. With `[radio] robot_to_robot =",
    "\"ideal\"` (the default, the thesis's figures) the world relays yield notices in the next",
    "`sense.neighbor_yielding` of every robot sensing the sender, and `heading_out`, `relay`,",
    "`snr_out`, `beacon_out` and `data_out` are not sent. With `\"radio\"` the world relays the frames of tick k - 1 in `world_state.frames`",
    "and no sense carries a yield; the radio (`radio/r2r.py`) sends each to the robots alive",
    "within the sender's `r_max_m` (a relay or data: to its receiver), each (frame, receiver) arriving",
    "with the PRR of their link at tick k: path loss, the static multipath gain at both ends",
    "(added in dB: two unit-mean gains multiply) and the mean of the shadowing at the two ends,",
    "reciprocal (`radio/robot_links.py`), minus `[radio.params] wall_loss_db` per obstacle wall",
    "the segment between them crosses (the multi-wall model's wall term; default 0: none),",
    "robots at 0 dBm, one uniform draw each from a",
    "generator seeded by (radio seed, k, sender). A sender's frames of a tick go out back to",
    "back, `T_f = 8 frame_bytes / nominal_bps` each (20.8 ms at 50 B and 19.2 kbit/s): the",
    "i-th (from 0) is in the receivers' `inbox` of tick `k + floor((i + 1) T_f / dt)`, the",
    "ideal delivery's tick when they fit in one tick. No collisions, no retries. Every frame",
    "decided is in `radio/r2r` (sender, receiver, PRR, arrival or -1) with the counts per family",
    "that `summary.json` gives (`radio.robot_to_robot.frames`: sent, delivered, lost).",
]


def message_reference() -> str:
    lines = [
        "# Message reference",
        "",
        "Generated by `python -m commflock.bus.reference` from `bus/keys.py` and `bus/messages.py`; do not edit by hand.",
        "",
        "Every payload is a msgpack map `{\"_t\": type, \"_v\": version, ...fields}`; a payload that does not",
        "decode or validate is dropped and counted (`messages.rejected`). `Real` is a float that is not NaN",
        "(nor -inf; an integer is read as a float); `Scalars` maps names to a `Real`, a boolean, a string or None.",
        "",
        "## Keys",
        "",
        "| key | message | from -> to |",
        "|---|---|---|",
    ]
    for key, message, route in KEY_TABLE:
        lines.append(f"| `{key}` | {message} | {route} |")
    lines += ["", "Every publisher numbers its messages per key (`seq` from 0, "
              "`commflock.bus.publish.SequencedPublishers`): the recorder counts a gap as lost in transport.",
              "", "Logs may also hold messages of retired types (" + ", ".join(f"`{t}`" for t in sorted(RETIRED_TYPES))
              + "): readers of a log skip them and `commflock inspect` counts them by type.",
              "", *R2R_CONTRACT, "", "## Message types", ""]
    for name, cls in MESSAGE_TYPES.items():
        lines += [f"### `{name}` (version {cls.VERSION})", "", cls.DOC.strip() + ".", "", "| field | type |", "|---|---|"]
        for name, annotation in _field_annotations(cls):
            lines.append(f"| `{name}` | `{annotation}` |")
        lines.append("")
    return "\n".join(lines)


def _field_annotations(cls: type) -> list[tuple[str, str]]:
    """(name, annotation as written in bus/messages.py) of each wire field after the version."""
    written: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        written.update(getattr(base, "__annotations__", {}))
    return [(name, str(written[name])) for name in cls.__struct_fields__ if name != "_v"]


if __name__ == "__main__":
    print(message_reference())
