"""A router's session limits and the open-files limit grow with the run's processes."""

import resource

import pytest

from commflock.bus.errors import CommflockError
from commflock.bus.proc import raise_open_files
from commflock.bus.session import ROUTER_ACCEPT_TIMEOUT_MS, BusConfig, router_limits, zenoh_config


def test_limits_never_fall_below_zenohs_defaults_and_grow_with_the_clients():
    small = dict(router_limits(10))
    assert small["transport/unicast/max_sessions"] == "1000" and small["transport/unicast/accept_pending"] == "1000"
    big = dict(router_limits(1004))  # 1000 agents, world, recorder, radio, viewer
    assert int(big["transport/unicast/max_sessions"]) > 1004
    assert int(big["transport/unicast/accept_pending"]) > 1004  # all of them may handshake at once
    assert big["transport/unicast/accept_timeout"] == str(ROUTER_ACCEPT_TIMEOUT_MS)


def test_zenoh_takes_the_limits_under_those_keys():
    conf = zenoh_config(BusConfig(mode="router", listen=("tcp/127.0.0.1:0",), extra=router_limits(1500)))
    assert conf.get_json("transport/unicast/max_sessions") == "1564"
    assert conf.get_json("transport/unicast/accept_pending") == "1564"
    assert conf.get_json("transport/unicast/accept_timeout") == str(ROUTER_ACCEPT_TIMEOUT_MS)


def test_open_files_are_raised_never_lowered_and_refused_past_the_hard_limit():
    before = resource.getrlimit(resource.RLIMIT_NOFILE)
    try:
        soft, hard = before
        assert raise_open_files(1) == soft  # never lowered
        if hard != resource.RLIM_INFINITY:
            if soft > 64:
                resource.setrlimit(resource.RLIMIT_NOFILE, (64, hard))
                assert raise_open_files(min(hard, 128)) == min(hard, 128)
                assert resource.getrlimit(resource.RLIMIT_NOFILE)[0] == min(hard, 128)
            with pytest.raises(CommflockError, match="hard limit"):
                raise_open_files(hard + 1)
    finally:
        resource.setrlimit(resource.RLIMIT_NOFILE, before)
