"""Counting access-control refusals from zenoh's trace lines (lines as the 1.10 wheel prints them)."""

from __future__ import annotations

from commflock.bus.acl_trace import AclTraceCounter, key_family

ZID = "bc8298278b3b829a274ea062865839c6"
HEAD = "\x1b[2m2026-12-23T21:33:25.1Z\x1b[0m \x1b[35mTRACE\x1b[0m rx-0 ThreadId(08) " \
       "\x1b[2mzenoh::net::routing::interceptor::access_control\x1b[0m\x1b[2m:\x1b[0m "
SUBJECT = f"Interface(lo)+Username(agent-0)+Transport(Tcp)+{ZID}"
EVALUATED = ("Query", "Reply", "Put", "Delete", "Declare/Undeclare Subscriber", "Declare/Undeclare Queryable",
             "Declare/Undeclare Liveliness Token", "Liveliness Query", "Declare Liveliness Subscriber")


def _line(verdict: str, label: str, key: str, *, flow: str = "ingress", head: str = HEAD) -> str:
    return f"{head}{ZID} on {SUBJECT} is {verdict} to {label} ({flow}) on {key}\n"


def _cached(verdict: str, label: str, key: str, head: str = HEAD) -> str:
    return f"{head}Using cached result: {ZID} is {verdict} to {label} (ingress) on {key}\n"


def _evaluation(key: str, flow: str = "ingress", head: str = HEAD) -> list[str]:
    """What a router prints when ``key`` is declared: nine evaluations, most of them refusals."""
    lines = [f"{head}ACL ({flow}): caching permissions for `{key}` ...\n"]
    return lines + [_line("unauthorized" if label != "Liveliness Query" else "authorized", label, key, flow=flow,
                          head=head) for label in EVALUATED]


def _counted(lines: list[str]) -> dict:
    counter = AclTraceCounter("r1")
    for line in [f"{HEAD}Access control is enabled\n", *lines]:
        counter.feed(line)
    assert counter.live
    return {(r["login"], r["kind"], r["flow"], r["key_family"]): r["count"] for r in counter.summary()["rows"]}


def test_each_refused_message_is_counted_by_login_kind_and_family():
    lines = [_line("unauthorized", "Put", "commflock/r1/agent/1/status"),
             _line("unauthorized", "Put", "commflock/r1/agent/2/status"),
             _line("authorized", "Put", "commflock/r1/agent/0/status"),
             _line("unauthorized", "Declare Subscriber", "other/**"),
             _line("unauthorized", "Query", "other/x")]
    assert _counted(lines) == {("agent-0", "put", "ingress", "agent/*/status"): 2,
                               ("agent-0", "declare_subscriber", "ingress", "(outside the run)"): 1,
                               ("agent-0", "query", "ingress", "(outside the run)"): 1}


def test_a_cache_evaluation_is_not_a_refusal_but_its_cached_verdicts_are():
    key = "commflock/r1/alive/agent/2"
    lines = (_evaluation(key) + _evaluation(key, "egress")
             + [_cached("unauthorized", "Liveliness Token", key), _cached("authorized", "Put", key)])
    # the login of the cached line (which names only the zid) comes from the evaluation's lines
    assert _counted(lines) == {("agent-0", "liveliness_token", "ingress", "alive/agent/*"): 1}


def test_a_real_decision_right_after_an_evaluation_is_counted():
    key = "commflock/r1/agent/2/status"
    # the same kind again on the same key and thread cannot be part of the evaluation
    lines = _evaluation(key)[:4] + [_line("unauthorized", "Put", key)]
    assert _counted(lines) == {("agent-0", "put", "ingress", "agent/*/status"): 1}


def test_evaluations_on_other_threads_do_not_hide_refusals():
    other = HEAD.replace("ThreadId(08)", "ThreadId(09)")
    key = "commflock/r1/agent/2/status"
    lines = _evaluation(key, head=other)[:3] + [_line("unauthorized", "Put", key)] + _evaluation(key, head=other)[3:]
    assert _counted(lines) == {("agent-0", "put", "ingress", "agent/*/status"): 1}


def test_other_lines_are_ignored_and_a_counter_without_the_router_start_is_not_live():
    counter = AclTraceCounter("r1")
    counter.feed("2026 INFO ThreadId(01) zenoh::net::runtime: is unauthorized to Put (ingress) on x\n")
    counter.feed("not a trace line at all\n")
    assert counter.summary() == {"total": 0, "rows": []} and not counter.live


def test_key_family():
    assert key_family("commflock/r1/agent/12/status", "r1") == "agent/*/status"
    assert key_family("commflock/r1/control/stop", "r1") == "control/stop"
    assert key_family("commflock/r2/control/stop", "r1") == "(outside the run)"
