"""The recorder's subscriptions cover every key a run publishes but the senses and statuses.

:func:`commflock.bus.keys.recorded` lists its key expressions by hand (the senses and
statuses reach the recorder inside ``world/log``), so a key function added to
:mod:`commflock.bus.keys` without a matching entry there would go unrecorded: this test
walks every key function of the module.
"""

from __future__ import annotations

import inspect

import zenoh

from commflock.bus import keys

RUN = "r1"
#: not data keys: names, patterns and parsers, liveliness tokens (zenoh's liveliness, not puts)
NOT_PUBLISHED = {"validate_run_name", "run_prefix", "all_keys", "recorded", "agent_of", "parse_alive",
                 "alive", "alive_all", "alive_role", "operator_all", "control_all"}
#: the world's world/log carries their copies
FROM_THE_WORLD = {"sense", "status"}


def _key_of(name: str) -> str:
    fn = getattr(keys, name)
    args = {"run": RUN, "agent_id": 7, "role": "agent", "ident": 7}
    return fn(**{p: args[p] for p in inspect.signature(fn).parameters})


def _recorded(key: str) -> bool:
    return any(zenoh.KeyExpr(key).intersects(zenoh.KeyExpr(expr)) for expr in keys.recorded(RUN))


def _key_functions() -> list[str]:
    return [name for name in keys.__all__ if callable(getattr(keys, name)) and name not in NOT_PUBLISHED]


def test_every_published_key_but_senses_and_statuses_is_recorded():
    missing = [name for name in _key_functions() if name not in FROM_THE_WORLD and not _recorded(_key_of(name))]
    assert missing == []


def test_senses_and_statuses_are_not_routed_to_the_recorder():
    assert [name for name in FROM_THE_WORLD if _recorded(_key_of(name))] == []


def test_the_walk_sees_the_module_keys():
    # a rename in keys.__all__ must not make the walk above vacuous
    assert {"clock", "world_state", "world_log", "link", "inbox", "events", "stats", "radio_r2r"} <= set(_key_functions())
