"""Security settings without a session: the access-control policy and the checks on inputs."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from commflock.bus import keys
from commflock.bus.errors import CommflockError
from commflock.bus.log import key_matches
from commflock.bus.security import (
    access_control_policy,
    access_control_settings,
    merge_settings,
    tls_connect_settings,
    tls_listen_settings,
)
from commflock.world.inbox import wake_key
from commflock.orchestrator.runtime.security_options import SecurityOptions, client_setup, router_setup

RUN = "sec-1"


def test_policy_lets_each_agent_put_only_on_its_own_keys():
    policy = access_control_policy(RUN, [4, 3, 3])
    assert policy["enabled"] is True and policy["default_permission"] == "deny"
    rules = {r["id"]: r for r in policy["rules"]}
    assert len(rules) == len(policy["rules"]), "rule ids must be unique"
    assert rules["agent-3-put"] == {"id": "agent-3-put", "permission": "allow", "flows": ["ingress"],
                                    "messages": ["put"],
                                    "key_exprs": [keys.status(RUN, 3)]}
    assert rules["agent-3-token"]["key_exprs"] == [keys.alive(RUN, "agent", 3)]
    assert rules["agent-3-stats"]["key_exprs"] == [keys.stats(RUN, "agent", 3)]  # its CPU and reject counts
    subjects = {s["id"]: s for s in policy["subjects"]}
    assert subjects["agent-3"] == {"id": "agent-3", "usernames": ["agent-3"]}
    by_subject: dict[str, set[str]] = {}
    for pol in policy["policies"]:
        for s in pol["subjects"]:
            by_subject.setdefault(s, set()).update(pol["rules"])
    assert by_subject["agent-3"] == {"agent-3-put", "agent-3-token", "agent-3-stats", "members-declare",
                                     "members-receive", "members-query"}
    puts = {r["id"] for r in policy["rules"] if "put" in r["messages"] and "ingress" in r["flows"]}
    assert puts == {"agent-3-put", "agent-4-put", "world-put", "radio-put", "orchestrator-put", "operator-put",
                    "agent-3-stats", "agent-4-stats", "world-stats", "radio-stats", "recorder-stats"}
    assert all(k.startswith(f"commflock/{RUN}/") for r in policy["rules"] for k in r["key_exprs"])
    json.loads(access_control_settings(RUN, [3])[0][1])  # serialisable


def _may_put(policy: dict, key: str) -> set[str]:
    """The subjects whose policies allow an ingress put on ``key`` (the policy has one deny,
    the routers', which never covers a control or operator key)."""
    allowed = {r["id"] for r in policy["rules"] if r["permission"] == "allow" and "ingress" in r["flows"]
               and "put" in r["messages"] and any(key_matches(key, expr) for expr in r["key_exprs"])}
    return {s for pol in policy["policies"] if allowed & set(pol["rules"]) for s in pol["subjects"]}


@pytest.mark.parametrize("key,who", [
    (keys.control_stop(RUN), {"role-orchestrator"}),
    (keys.control_stop_recorder(RUN), {"role-orchestrator"}),
    (keys.control_resume(RUN), {"role-orchestrator"}),
    (keys.events(RUN), {"role-orchestrator"}),
    (keys.operator_fault(RUN), {"role-operator"}),
    (keys.operator_heading(RUN), {"role-operator"}),
    (keys.world_log(RUN), {"role-world"}),  # the recorder's copy of the senses and statuses
    (wake_key(RUN), set()),  # the world's own wake-ups (session-local): no agent's key
    (f"commflock/{RUN}/agent/3/uplink", set()),  # retired: nobody publishes them
    (f"commflock/{RUN}/agent/3/yield", set()),
    (f"commflock/{RUN}/control", set()),
])
def test_only_the_orchestrator_controls_and_only_the_operator_requests(key, who):
    assert _may_put(access_control_policy(RUN, [3, 4]), key) == who


def test_the_operator_is_no_process_of_the_run():
    """Its live commands put requests; they declare no token and report no stats."""
    policy = access_control_policy(RUN, [3])
    ids = {r["id"] for r in policy["rules"]}
    assert "operator-put" in ids and not {"operator-token", "operator-stats"} & ids
    assert next(p for p in policy["policies"] if p["id"] == "role-operator")["rules"] == ["operator-put"]


def test_policy_identities_and_routers():
    both = access_control_policy(RUN, [3], match="both", routers=["site-a"])
    subjects = {s["id"]: s for s in both["subjects"]}
    assert subjects["agent-3"] == {"id": "agent-3", "usernames": ["agent-3"], "cert_common_names": ["agent-3"]}
    assert subjects["router-0"] == {"id": "router-0", "cert_common_names": ["site-a"]}
    deny = [r for r in both["rules"] if r["permission"] == "deny"]
    assert [r["id"] for r in deny] == ["router-no-spoof"]
    assert keys.status(RUN, 3) in deny[0]["key_exprs"] and keys.sense(RUN, 3) not in deny[0]["key_exprs"]
    with pytest.raises(CommflockError, match="more than one"):
        access_control_policy(RUN, [3], routers=["agent-3"])
    with pytest.raises(CommflockError, match="run name"):
        access_control_policy("bad/run", [3])


def test_settings_check_their_inputs(tmp_path):
    with pytest.raises(CommflockError, match="security-init"):
        tls_listen_settings(tmp_path / "missing.pem", tmp_path / "missing.key")
    with pytest.raises(CommflockError, match="both"):
        tls_connect_settings(__file__, cert=__file__)
    with pytest.raises(CommflockError, match="one value"):
        merge_settings([("transport/link/tls/root_ca_certificate", '"a"')],
                       [("transport/link/tls/root_ca_certificate", '"b"')])
    with pytest.raises(CommflockError, match="needs --usrpwd-dict"):
        router_setup(SecurityOptions(acl_run=RUN, acl_agents=(3,)), ("tcp/127.0.0.1:1",), ())
    pw = tmp_path / "pw"
    pw.write_text("secret\n")
    with pytest.raises(CommflockError, match="needs --tls-ca"):
        client_setup(SecurityOptions(user="agent-3", password_file=pw), ("tls/127.0.0.1:1",))
    with pytest.raises(CommflockError, match="no effect"):
        client_setup(SecurityOptions(tls_ca=Path(__file__)), ("tcp/127.0.0.1:1",))
    assert router_setup(SecurityOptions(), ("tcp/127.0.0.1:1",), ()).extra == ()  # off unless asked


def test_the_viewer_may_only_subscribe_and_receive():
    policy = access_control_policy(RUN, [3])
    subjects = {s["id"]: s for s in policy["subjects"]}
    assert subjects["role-viewer"] == {"id": "role-viewer", "usernames": ["viewer"]}
    granted = {r for pol in policy["policies"] if "role-viewer" in pol["subjects"] for r in pol["rules"]}
    assert granted == {"members-declare", "members-receive"}
    rules = {r["id"]: r for r in policy["rules"]}
    ingress = {m for r in granted for m in rules[r]["messages"] if "ingress" in rules[r]["flows"]}
    assert ingress == {"declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"}
    with pytest.raises(CommflockError, match="more than one"):
        access_control_policy(RUN, [3], routers=["viewer"])
