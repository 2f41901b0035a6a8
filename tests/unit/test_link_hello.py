"""The local links' hello: an agent proves its id with its own key, and nothing else passes."""

import secrets

import pytest

from commflock.bus.local_links import hello, link_key, read_hello

SECRET = bytes(range(32))  # fixed: the parameters' ids must be the same in every xdist worker


def test_an_agents_own_key_proves_its_id():
    assert read_hello(hello(7, link_key(SECRET, 7)), SECRET, 10) == 7


@pytest.mark.parametrize("packet, problem", [
    (hello(7, link_key(SECRET, 6)), "agent 7: wrong key"),       # another agent's key
    (hello(7, link_key(b"x" * 32, 7)), "agent 7: wrong key"),    # another run's key
    (hello(12, link_key(SECRET, 12)), "agent 12: the run has 10"),
    (b"7", "hello of 1 bytes"),
    (hello(7, link_key(SECRET, 7)) + b"\0", "hello of 37 bytes"),
], ids=["another-agents-key", "another-runs-key", "no-such-agent", "short", "long"])
def test_a_hello_that_proves_nothing_is_refused_by_name(packet, problem):
    with pytest.raises(ValueError, match=problem):
        read_hello(packet, SECRET, 10)


def test_keys_differ_by_agent_and_by_run():
    keys = {link_key(SECRET, i) for i in range(100)} | {link_key(secrets.token_bytes(32), 0)}
    assert len(keys) == 101 and all(len(k) == 32 for k in keys)
