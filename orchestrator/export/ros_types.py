"""The ROS 2 message types of the bag: the standard ones, and commflock's own two.

Poses, transforms, markers and the clock use the standard types of ROS 2 Jazzy (named, not
"latest", so a rosbags upgrade cannot change the bag; Humble's definitions of these types
are the same). What has no standard type (a behavior's mode and
buffer, a radio link's figures) is one of two commflock types declared here in ``.msg``
text; the bag stores that text with every dependency as its schema, so a reader without
commflock (``ros2 bag``, Foxglove, PlotJuggler, mcap-ros2-support) can decode them.
"""

from __future__ import annotations

from functools import lru_cache

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

__all__ = ["AGENT_STATUS", "LINK_QUALITY", "CUSTOM_MSGS", "typestore", "message_definition"]

AGENT_STATUS = "commflock_msgs/msg/AgentStatus"
LINK_QUALITY = "commflock_msgs/msg/LinkQuality"

#: the .msg text of each custom type
CUSTOM_MSGS: dict[str, str] = {
    AGENT_STATUS: """\
# What an agent decided at tick k: its command and the behavior state behind it.
std_msgs/Header header
uint32 agent
int64 k
string behavior
string mode
# velocity (vx, vy [m/s]) | unicycle (v [m/s], omega [rad/s]) | car (v [m/s], steering [rad]) | accel (a [m/s^2], steering [rad])
string cmd_kind
float64[2] u
# last tick it stands still yielding; -1 if it does not yield
int64 yield_until_k
# bytes offered to the radio this tick, and in its buffer
int64 offered_bytes
int64 buffer_bytes
# lag behind its waypoint [m]
float64 lag_m
# the waypoint [m] in the header's frame, when has_waypoint
bool has_waypoint
geometry_msgs/Point waypoint
""",
    LINK_QUALITY: """\
# The radio's measurement of an agent's link to the base station at tick k.
std_msgs/Header header
uint32 agent
int64 k
# false: no link (rssi_dbm is then 0)
bool connected
int16 rssi_dbm
float64 snr_db
# packet reception ratio [0, 1]
float64 prr
float64 capacity_bit_per_s
# bytes delivered to the base station in the last tick
int64 delivered_bytes
""",
}


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Jazzy's type store with commflock's types registered (built once)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in CUSTOM_MSGS.items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


def message_definition(msgtype: str) -> tuple[str, str]:
    """The schema text a bag stores for ``msgtype`` and its RIHS01 type hash.

    A custom type's text is its own ``.msg`` with the comments that give its units; the
    definitions of the types it uses follow, as ROS 2 concatenates them.
    """
    store = typestore()
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    own = CUSTOM_MSGS.get(msgtype)
    if own is not None:
        separator = "=" * 80 + "\n"
        _, _, dependencies = text.partition(separator)
        text = own + (separator + dependencies if dependencies else "")
    return text, store.hash_rihs01(msgtype)
