"""The agent's zenoh side: which links and headings an agent hears, over real sessions."""


def test_an_agent_hears_links_and_headings_only_if_its_behavior_reads_them():
    """A behavior that reads neither sees None there in the run, as its replay does."""
    import time

    import zenoh

    from commflock.agents.process import AgentIO
    from commflock.bus import keys
    from commflock.bus.messages import FormationHeading, Link, encode
    from commflock.bus.session import BLOCK, BusConfig, free_loopback_endpoint, zenoh_config
    from common import open_client

    endpoint = free_loopback_endpoint()
    with zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,)))) as router, \
            open_client(endpoint) as deaf_session, open_client(endpoint) as hearing_session:
        deaf = AgentIO("io-test", 1, deaf_session, radio=False, heading=False)
        hearing = AgentIO("io-test", 1, hearing_session, radio=True, heading=True)
        deadline = time.monotonic() + 30.0
        k = 0
        # put until the hearing agent has both (its declarations take a moment to reach
        # the router): the deaf one was connected all that time
        while (hearing.heading is None or not hearing.links) and time.monotonic() < deadline:
            router.put(keys.link("io-test", 1), encode(Link(seq=k, k=k, t=0.1 * k, id=1, rssi_dbm=-60, snr_db=30.0,
                                                                prr=1.0, capacity_bps=2.5e5, delivered_bytes=0)),
                       congestion_control=BLOCK)
            router.put(keys.operator_heading("io-test"), encode(FormationHeading(seq=k, alpha=1.25)),
                       congestion_control=BLOCK)
            k += 1
            time.sleep(0.02)
        last = max(hearing.links)
        assert hearing.heading == 1.25 and hearing.link_for(last, wait=False).rssi_dbm == -60
        assert deaf.heading is None and deaf.link_for(last, wait=False) is None and deaf.links == {}
        deaf.close()
        hearing.close()


def _sense(agent_id, k):
    from commflock.bus.messages import Sense

    return Sense(seq=k, k=k, t=0.1 * k, id=agent_id, pose=(1.0, 2.0, 0.0), velocity=(0.0, 0.0, 0.0),
                 neighbor_ids=(), neighbor_positions=(), neighbor_radii=())


def test_an_agent_takes_the_newest_valid_sense_received_and_a_stop_ends_its_wait():
    """Senses received together: the newest valid one is planned, a malformed one counted;
    a Stop wakes an agent waiting for its next sense (the main thread's ``recv``)."""
    import threading

    import zenoh

    from commflock.agents.process import AgentIO
    from commflock.bus import keys
    from commflock.bus.messages import Stop, encode
    from commflock.bus.session import BusConfig, zenoh_config

    # one peer session, nothing to connect to: its own puts reach its subscribers at once
    with zenoh.open(zenoh_config(BusConfig(mode="peer"))) as session:
        io = AgentIO("io-test", 3, session, radio=False, heading=False)
        key = keys.sense("io-test", 3)
        for payload in (encode(_sense(3, 5)), b"\x93not a sense", encode(_sense(3, 7)), encode(_sense(4, 9)),
                        encode(_sense(3, 6))):
            session.put(key, payload)
        newest = io.next_sense()
        assert newest is not None and newest.k == 7
        assert io.rejected.total == 1  # the malformed one; agent 4's sense is only skipped

        got = []
        waiting = threading.Thread(target=lambda: got.append(io.next_sense()))
        waiting.start()
        session.put(keys.control_stop("io-test"), encode(Stop(seq=0)))
        waiting.join(30.0)
        assert not waiting.is_alive() and got == [None] and io.stop
        io.close()
