"""The recorder's copy of the senses and statuses: the world sends one world_log a tick, and the
recorder logs every payload in it on its own key, as if it had received each from the router."""

import msgspec

from commflock.bus import keys
from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import Sense, Status, WorldLog, decode_as, encode
from commflock.orchestrator.runtime.recorder import SequenceTracker, _write_world_log
from commflock.orchestrator.scenarios import resolve_scenario
from commflock.world.process import WorldLoop
from test_world_barrier import _Inbox, _Sample
from test_world_first_tick import _status

RUN = "wlog"


class _Wire:
    """Publishers that keep the bytes of each put, as the bus would carry them."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []
        self.seq: dict[str, int] = {}

    def put_payload(self, key, message):
        sent = msgspec.structs.replace(message, seq=self.seq.get(key, 0))
        self.seq[key] = sent.seq + 1
        self.sent.append((key, encode(sent)))
        return sent, self.sent[-1][1]

    def put_message(self, key, message):
        return self.put_payload(key, message)[0]

    def put(self, key, message_type, **fields):
        return self.put_payload(key, message_type(seq=0, **fields))[0].seq

    def logs(self) -> list[WorldLog]:
        return [decode_as(p, WorldLog) for k, p in self.sent if k == keys.world_log(RUN)]


def _ticked_world() -> tuple[WorldLoop, _Wire]:
    """A world that published tick 0, heard every agent's status 0 plus a forged and a garbled one,
    and published tick 1."""
    wire = _Wire()
    loop = WorldLoop(RUN, resolve_scenario("hold"), wire, _Inbox)
    for i in range(loop.n):
        loop.on_alive(_Sample(keys.alive(RUN, "agent", i)))
    loop.publish_tick()
    for i in range(loop.n):
        loop.inbox.put(keys.status(RUN, i), _status(0, i))
    loop.inbox.put(keys.status(RUN, 0), _status(0, 1))  # agent 1's status on agent 0's key
    loop.inbox.put(keys.status(RUN, 2), b"\xc1garbage")
    loop.wait_for_commands(0)
    loop.integrate_tick()
    loop.publish_tick()
    return loop, wire


def test_a_world_log_holds_the_senses_sent_then_every_status_payload_received_and_precedes_the_state():
    loop, wire = _ticked_world()
    (at,) = [i for i, (k, _) in enumerate(wire.sent) if k == keys.world_log(RUN)]
    assert wire.sent[at + 1][0] == keys.world_state(RUN)  # the statuses heard go before the state that heard them
    (logged,) = wire.logs()
    senses = [(k, p) for k, p in wire.sent[:at] if k.endswith("/sense")]
    assert len(senses) == loop.n and [(e.key, e.payload) for e in logged.entries[:loop.n]] == senses
    assert [(e.key, e.payload) for e in logged.entries[loop.n:]] == [
        (keys.status(RUN, i), _status(0, i)) for i in range(loop.n)] + [
        (keys.status(RUN, 0), _status(0, 1)), (keys.status(RUN, 2), b"\xc1garbage")]
    assert loop.rejected.total == 2  # the forged and the garbled one are counted, and logged
    times = [e.wall_ns for e in logged.entries]
    assert times == sorted(times) and logged.k == 1
    loop.log_rest()  # the run ends: tick 1's senses go too
    assert [e.key for e in wire.logs()[-1].entries] == [keys.sense(RUN, i) for i in range(loop.n)]


def test_the_recorder_logs_each_payload_of_a_world_log_on_its_own_key(tmp_path):
    loop, wire = _ticked_world()
    loop.log_rest()
    seqs = SequenceTracker()
    with LogWriter(tmp_path / "log.mcap") as log:
        for payload in (p for k, p in wire.sent if k == keys.world_log(RUN)):
            assert _write_world_log(keys.world_log(RUN), payload, log, seqs, 0.1)
        assert not _write_world_log(keys.world_log(RUN), b"\x80", log, seqs, 0.1)  # not a world_log
    records = read_log(tmp_path / "log.mcap").records
    entries = [e for w in wire.logs() for e in w.entries]
    assert [(r.key, r.payload, r.log_time_ns) for r in records] == [(e.key, e.payload, e.wall_ns) for e in entries]
    sense = next(r for r in records if r.key == keys.sense(RUN, 0) and decode_as(r.payload, Sense).k == 1)
    assert (sense.publish_time_ns, sense.sequence) == (100_000_000, 1)
    status = next(r for r in records if r.key == keys.status(RUN, 3))
    assert decode_as(status.payload, Status).k == 0
    assert seqs.lost == 0 and keys.world_log(RUN) not in {r.key for r in records}
