"""A node's data plane: bounded queues per destination, forwarded along the routes.

Each tick a node (sensor or relay robot)

1. takes in the data that arrived for it: bytes for itself are delivered (it is their
   sink), others join the queue of their destination;
2. adds what it generated for its destination;
3. sends, within the frames one tick's air holds after its beacon, from each queue that
   has a route, to that route's next hop; the air is shared evenly among those queues
   (whole frames, destinations in id order, a queue's unused share passed on).

The queue of a node holds at most ``queue_bytes`` over all destinations: bytes that do not
fit are dropped and counted (``dropped_queue``); bytes without a route wait. Data frames
carry no acknowledgement (the radio's one try per frame): what the air loses is counted by
the radio, as lost ``data`` frames.
"""

from __future__ import annotations

from dataclasses import dataclass, field

__all__ = ["NodeQueues", "NodeCounts", "forward_step"]


@dataclass(frozen=True)
class NodeQueues:
    """Bytes waiting per destination (never written to: :func:`forward_step` copies)."""

    bytes_for: dict[int, int] = field(default_factory=dict)

    @property
    def total(self) -> int:
        return sum(self.bytes_for.values())


@dataclass(frozen=True)
class NodeCounts:
    """A node's cumulative data counts [B]: generated, delivered to it as sink, forwarded
    (sent on the air, own and others'), received (arrived in data frames, its own and to
    pass on), dropped at a full queue; and the first tick data reached it as a sink (-1: never)."""

    generated: int = 0
    delivered: int = 0
    forwarded: int = 0
    received: int = 0
    dropped_queue: int = 0
    first_delivery_k: int = -1


def _admit(queue: dict[int, int], dest: int, amount: int, capacity: int) -> int:
    """Queue up to ``amount`` bytes for ``dest``; the bytes that did not fit."""
    room = max(0, capacity - sum(queue.values()))
    taken = min(room, amount)
    if taken:
        queue[dest] = queue.get(dest, 0) + taken
    return amount - taken


def forward_step(queues: NodeQueues, counts: NodeCounts, *, k: int, me: int,
                 arrived: tuple[tuple[int, int, int], ...], generated: tuple[int, int] | None,
                 routes: dict[int, tuple[float, int]], air_frames: int, frame_bytes: int,
                 capacity: int) -> tuple[NodeQueues, NodeCounts, tuple[tuple[int, int, int], ...]]:
    """One tick of the data plane.

    Parameters
    ----------
    queues, counts : NodeQueues, NodeCounts
        Before tick k.
    k, me : int
        Tick and this node's id.
    arrived : tuple of (sender, destination, bytes)
        The data that arrived for tick k.
    generated : (destination, bytes) or None
        What the node generated during the tick.
    routes : dict
        destination -> (metric, next hop) (:func:`commflock.agents.tunnel.routing.update_routes`).
    air_frames : int
        Frames it may send this tick (after its beacon).
    frame_bytes : int
        Bytes per frame.
    capacity : int
        ``queue_bytes``: the most its queue holds [B].

    Returns
    -------
    (NodeQueues, NodeCounts, tuple of (next hop, destination, bytes))
        The next queues and counts, and the data to send.

    Examples
    --------
    >>> q, c, out = forward_step(NodeQueues(), NodeCounts(), k=0, me=1, arrived=((0, 1, 50), (0, 7, 30)),
    ...                          generated=(7, 10), routes={7: (2.0, 2)}, air_frames=1, frame_bytes=50,
    ...                          capacity=1000)
    >>> out, c.delivered, q.bytes_for
    (((2, 7, 40),), 50, {7: 0})
    """
    queue = dict(queues.bytes_for)
    delivered = dropped = 0
    for _, dest, b in arrived:
        if dest == me:
            delivered += b
        else:
            dropped += _admit(queue, dest, b, capacity)
    made = 0
    if generated is not None and generated[1] > 0:
        made = generated[1]
        dropped += _admit(queue, generated[0], made, capacity)
    ready = [d for d in sorted(queue) if queue[d] > 0 and d in routes and routes[d][1] != me]
    out, frames_left, sent = [], air_frames, 0
    for i, d in enumerate(ready):
        share = frames_left // (len(ready) - i)
        b = min(queue[d], share * frame_bytes)
        if b > 0:
            out.append((routes[d][1], d, b))
            queue[d] -= b
            sent += b
            frames_left -= -(-b // frame_bytes)
    first = counts.first_delivery_k if counts.first_delivery_k >= 0 or delivered == 0 else k
    return (NodeQueues(queue),
            NodeCounts(generated=counts.generated + made, delivered=counts.delivered + delivered,
                       forwarded=counts.forwarded + sent, received=counts.received + sum(b for _, _, b in arrived),
                       dropped_queue=counts.dropped_queue + dropped,
                       first_delivery_k=first),
            tuple(out))
