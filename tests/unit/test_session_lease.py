"""The session lease: a default, $COMMFLOCK_LEASE_MS for machines shared with other work; an
agent's zenoh runtimes."""


import os

import pytest

from commflock.bus.errors import CommflockError
from commflock.bus.session import (DEFAULT_LEASE_MS, LOW_LATENCY_LEASE_MS, BusConfig, default_lease_ms, low_latency,
                                   router_lease_ms, zenoh_config)


def test_the_default_lease_and_the_environment(monkeypatch):
    monkeypatch.delenv("COMMFLOCK_LEASE_MS", raising=False)
    assert BusConfig(mode="router").lease_ms == DEFAULT_LEASE_MS
    monkeypatch.setenv("COMMFLOCK_LEASE_MS", "3000")
    bus = BusConfig(mode="client", connect=("tcp/127.0.0.1:7447",))
    assert bus.lease_ms == 3000
    assert zenoh_config(bus).get_json("transport/link/tx/lease") == "3000"
    assert BusConfig(mode="router", lease_ms=500).lease_ms == 500  # an explicit value wins


def test_low_latency_sessions_keep_alive_rarely(monkeypatch):
    """The agents' low-latency sessions and their router take the long lease; the others
    (world, recorder, radio, a router of ordinary links) keep the session default."""
    monkeypatch.delenv("COMMFLOCK_LEASE_MS", raising=False)
    agent = low_latency(BusConfig(mode="client", connect=("tcp/127.0.0.1:7447",)))
    assert agent.lease_ms == LOW_LATENCY_LEASE_MS > DEFAULT_LEASE_MS
    assert zenoh_config(agent).get_json("transport/link/tx/lease") == str(LOW_LATENCY_LEASE_MS)
    assert (router_lease_ms(True), router_lease_ms(False)) == (LOW_LATENCY_LEASE_MS, DEFAULT_LEASE_MS)
    monkeypatch.setenv("COMMFLOCK_LEASE_MS", str(2 * LOW_LATENCY_LEASE_MS))  # a longer one wins
    assert router_lease_ms(True) == low_latency(BusConfig(mode="client", connect=("tcp/127.0.0.1:7447",))).lease_ms \
        == 2 * LOW_LATENCY_LEASE_MS


@pytest.mark.parametrize("text, problem", [("soon", "whole number"), ("50", "from 100"), ("1e3", "whole number")])
def test_a_bad_lease_is_named(monkeypatch, text, problem):
    monkeypatch.setenv("COMMFLOCK_LEASE_MS", text)
    with pytest.raises(CommflockError, match=problem):
        default_lease_ms()


def test_an_agent_process_gets_one_zenoh_runtime_unless_the_environment_names_one(monkeypatch):
    from commflock.bus.session import ONE_RUNTIME, RUNTIME_ENV, one_runtime

    monkeypatch.delenv(RUNTIME_ENV, raising=False)
    one_runtime()
    assert os.environ[RUNTIME_ENV] == ONE_RUNTIME
    monkeypatch.setenv(RUNTIME_ENV, "(rx: (worker_threads: 2))")
    one_runtime()
    assert os.environ[RUNTIME_ENV] == "(rx: (worker_threads: 2))"
