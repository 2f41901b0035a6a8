"""SequencedPublishers numbers every key on its own; the recorder's loss count sees a gap on any key."""

from commflock.bus import keys
from commflock.bus.messages import Event, FaultRequest, Resume, Stop, decode
from commflock.bus.publish import SequencedPublishers
from commflock.orchestrator.runtime.recorder import SequenceTracker, payload_times

RUN = "pub-1"


class _Session:
    """What SequencedPublishers asks of a zenoh session: publishers that keep what they put."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []
        self.undeclared: list[str] = []

    def declare_publisher(self, key: str, **options: object) -> "_Publisher":
        return _Publisher(self, key)


class _Publisher:
    def __init__(self, session: _Session, key: str) -> None:
        self.session, self.key = session, key

    def put(self, payload: bytes) -> None:
        self.session.sent.append((self.key, payload))

    def undeclare(self) -> None:
        self.session.undeclared.append(self.key)


def _publish(session: _Session) -> None:
    with SequencedPublishers(session) as pubs:  # type: ignore[arg-type]
        pubs.declare(keys.control_stop(RUN))
        for k in (5, 10, 20):
            assert pubs.put(keys.control_resume(RUN), Resume, k=k, dead=(1,)) == [5, 10, 20].index(k)
        pubs.put(keys.operator_fault(RUN), FaultRequest, action="kill", target="agent/2")
        sent = pubs.put_message(keys.events(RUN), Event(seq=99, wall_s=0.0, k=0, kind="launch", target="world/0"))
        assert sent.seq == 0  # the key's number, not the one given
        ahead = Event(seq=pubs.next_seq(keys.events(RUN)), wall_s=0.0, k=0, kind="launch", target="world/1")
        assert ahead.seq == 1 and pubs.put_message(keys.events(RUN), ahead) is ahead  # built with its number: as is
        pubs.put(keys.control_stop(RUN), Stop)


def test_each_key_is_numbered_from_zero_by_its_publisher():
    session = _Session()
    _publish(session)
    by_key: dict[str, list[int]] = {}
    for key, payload in session.sent:
        by_key.setdefault(key, []).append(decode(payload).seq)
    assert by_key == {keys.control_resume(RUN): [0, 1, 2], keys.operator_fault(RUN): [0],
                      keys.events(RUN): [0, 1], keys.control_stop(RUN): [0]}
    assert sorted(session.undeclared) == sorted(by_key)  # every publisher, the one declared ahead included


def test_a_control_message_lost_in_transport_is_counted():
    session = _Session()
    _publish(session)
    resume = keys.control_resume(RUN)
    arrived = [(key, payload) for key, payload in session.sent
               if not (key == resume and decode(payload).seq == 1)]  # the second resume never arrives
    tracker = SequenceTracker()
    for key, payload in arrived:
        tracker.see(key, payload_times(payload)[0])
    assert tracker.lost == 1
