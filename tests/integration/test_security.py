"""Security for deployments across machines: TLS, logins and the run's access control.

Real zenoh sessions on loopback. A router enforces the policy of ``commflock.bus.security``; the
world's identity subscribes; agents 3 and 4 connect as clients. Every "must not arrive"
check is ordered: the forbidden message is sent first, then a permitted sentinel on the
same session, and the check runs once the sentinel has arrived (zenoh keeps one
session's messages in order), so nothing waits on a sleep.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import zenoh

from commflock.bus import keys
from commflock.bus.pki import make_throwaway_pki, openssl_available
from commflock.bus.security import (
    access_control_settings,
    merge_settings,
    tls_connect_settings,
    tls_listen_settings,
    usrpwd_client_settings,
    usrpwd_router_settings,
    write_usrpwd_dictionary,
)
from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config
from commflock.orchestrator.runtime.security_options import SecurityOptions, client_setup

RUN = "sec-1"
WAIT_S = 20.0  # bounded waits for what must arrive (only a failure waits this long)
PASSWORDS = {"agent-3": "pw-three", "agent-4": "pw-four", "agent-5": "pw-five", "world": "pw-world",
             "recorder": "pw-rec", "radio": "pw-radio", "orchestrator": "pw-orch"}
needs_openssl = pytest.mark.skipif(not openssl_available(), reason="openssl not installed: TLS tests skipped")


_HELD: list = []


def keep(entity):
    """Hold a subscriber or token for the test: zenoh undeclares one that is dropped."""
    _HELD.append(entity)
    return entity


@pytest.fixture(autouse=True)
def _release_held():
    yield
    _HELD.clear()


class Inbox:
    """Samples of one subscriber, with a bounded wait for a given payload."""

    def __init__(self) -> None:
        self.items: list[tuple[str, bytes]] = []
        self.cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.cond:
            self.items.append((str(sample.key_expr), sample.payload.to_bytes()))
            self.cond.notify_all()

    def wait_for(self, payload: bytes, timeout: float = WAIT_S) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: any(p == payload for _, p in self.items), timeout)

    def payloads(self) -> set[bytes]:
        with self.cond:
            return {p for _, p in self.items}


class Tokens:
    """Liveliness keys seen alive by one liveliness subscriber."""

    def __init__(self) -> None:
        self.alive: set[str] = set()
        self.cond = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(str(sample.key_expr))
            else:
                self.alive.discard(str(sample.key_expr))
            self.cond.notify_all()

    def wait_for(self, key: str, timeout: float = WAIT_S) -> bool:
        with self.cond:
            return self.cond.wait_for(lambda: key in self.alive, timeout)


def open_bus(mode: str, *, listen=(), connect=(), extra=()) -> zenoh.Session:
    return zenoh.open(zenoh_config(BusConfig(mode=mode, listen=tuple(listen), connect=tuple(connect),
                                             extra=tuple(extra))))


def wait_token(session: zenoh.Session, key: str, timeout: float = WAIT_S) -> bool:
    """Poll liveliness until ``key`` is alive (each query itself is bounded)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        replies = session.liveliness().get(key, timeout=1.0)
        if any(r.ok is not None and str(r.ok.key_expr) == key for r in replies):
            return True
    return False


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    if not openssl_available():
        pytest.skip("openssl not installed: TLS tests skipped")
    base = tmp_path_factory.mktemp("pki")
    main = make_throwaway_pki(base / "main", ["router", "site-a", "site-b", "agent-3", "agent-4", "agent-5",
                                              "world", "recorder"])
    other = make_throwaway_pki(base / "other", ["agent-3"], ca_name="some-other-ca")
    return main, other


@pytest.fixture(scope="module")
def dictionary(tmp_path_factory):
    return write_usrpwd_dictionary(tmp_path_factory.mktemp("usrpwd") / "usrpwd.txt", PASSWORDS)


# ---- the policy as a pure function ------------------------------------------------------


# ---- one router: logins, mTLS and the access control --------------------------------------


def _router_extra(kind: str, pki, dictionary):
    """Router settings for ``kind``: usrpwd over tcp, usrpwd over mTLS, cert over mTLS, both."""
    extra = []
    match = {"usrpwd-tcp": "username", "usrpwd-mtls": "username", "cert-mtls": "cert", "both-mtls": "both"}[kind]
    if kind.endswith("mtls"):
        ca, cert = pki[0].ca, pki[0]["router"]
        extra.append(tls_listen_settings(cert.cert, cert.key, client_ca=ca.cert))
    if kind != "cert-mtls":
        extra.append(usrpwd_router_settings(dictionary))
    extra.append(access_control_settings(RUN, [3, 4], match=match))
    return merge_settings(*extra)


def _client_extra(kind: str, pki, name: str | None, *, cert_name: str | None = None):
    extra = []
    if kind.endswith("mtls"):
        main = pki[0]
        cert = main[cert_name or name] if (cert_name or name) else None
        extra.append(tls_connect_settings(main.ca.cert, cert=cert.cert if cert else None,
                                          key=cert.key if cert else None))
    if kind != "cert-mtls" and name is not None:
        extra.append(usrpwd_client_settings(name, PASSWORDS[name]))
    return merge_settings(*extra)


@pytest.fixture(params=["usrpwd-tcp", "usrpwd-mtls", "cert-mtls", "both-mtls"])
def secured_router(request, dictionary):
    kind = request.param
    pki = request.getfixturevalue("pki") if kind.endswith("mtls") else None
    endpoint = free_loopback_endpoint()
    if kind.endswith("mtls"):
        endpoint = endpoint.replace("tcp/", "tls/")
    router = open_bus("router", listen=[endpoint], extra=_router_extra(kind, pki, dictionary))
    yield kind, pki, endpoint
    router.close()


def test_only_agent_3_moves_agent_3(secured_router):
    kind, pki, endpoint = secured_router
    sessions = []

    def client(name, **kw):
        s = open_bus("client", connect=[endpoint], extra=_client_extra(kind, pki, name, **kw))
        sessions.append(s)
        return s

    try:
        world = client("world")
        cmds, tokens = Inbox(), Tokens()
        keep(world.declare_subscriber(f"commflock/{RUN}/agent/*/status", cmds))
        keep(world.liveliness().declare_subscriber(f"commflock/{RUN}/alive/agent/*", tokens, history=True))
        keep(world.liveliness().declare_token(keys.alive(RUN, "world", 0)))  # after the subscriptions

        agent3 = client("agent-3")
        at3 = Inbox()  # one subscription, so its callbacks keep the router's order
        keep(agent3.declare_subscriber(f"commflock/{RUN}/agent/**", at3))
        keep(agent3.liveliness().declare_token(keys.alive(RUN, "agent", 3)))
        assert wait_token(agent3, keys.alive(RUN, "world", 0)), "agent 3 never saw the world"
        assert tokens.wait_for(keys.alive(RUN, "agent", 3)), "the world never saw agent 3's token"
        for i in range(10):
            agent3.put(keys.status(RUN, 3), b"legit-%d" % i)
        assert cmds.wait_for(b"legit-9")
        assert {b"legit-%d" % i for i in range(10)} <= cmds.payloads()  # 10/10 delivered
        world.put(keys.sense(RUN, 3), b"sense-3")
        assert at3.wait_for(b"sense-3"), "the world's sense did not reach agent 3"

        # agent-4 is authenticated, but agent 3's keys (and the world's) are not its own
        agent4 = client("agent-4")
        assert wait_token(agent4, keys.alive(RUN, "world", 0))
        for i in range(10):
            agent4.put(keys.status(RUN, 3), b"spoof-%d" % i)
        agent4.put(keys.sense(RUN, 3), b"spoof-sense")
        keep(agent4.liveliness().declare_token(keys.alive(RUN, "agent", 5)))  # not its token either
        agent4.put(keys.status(RUN, 4), b"sentinel-4")  # reaches the world and agent 3 behind the spoofs
        keep(agent4.liveliness().declare_token(keys.alive(RUN, "agent", 4)))
        assert cmds.wait_for(b"sentinel-4"), "agent 4's own command was not delivered to the world"
        assert at3.wait_for(b"sentinel-4")
        assert not any(p.startswith(b"spoof") for p in cmds.payloads()), "a spoofed command was delivered"
        assert not any(p.startswith(b"spoof") for p in at3.payloads()), "a spoofed message reached agent 3"
        assert tokens.wait_for(keys.alive(RUN, "agent", 4))
        assert keys.alive(RUN, "agent", 5) not in tokens.alive
    finally:
        for s in reversed(sessions):
            s.close()


def test_a_client_without_the_right_login_cannot_connect(secured_router):
    kind, pki, endpoint = secured_router
    if kind == "cert-mtls":
        # no login required: identity is the certificate; one from another CA is refused
        with pytest.raises(zenoh.ZError):
            open_bus("client", connect=[endpoint],
                     extra=tls_connect_settings(pki[0].ca.cert, cert=pki[1]["agent-3"].cert,
                                                key=pki[1]["agent-3"].key))
        return
    with pytest.raises(zenoh.ZError):  # measured: the session is refused when it opens
        open_bus("client", connect=[endpoint], extra=_client_extra(kind, pki, None, cert_name="agent-3"))
    wrong = [(k, json.dumps("not-the-password") if k.endswith("/password") else v)
             for k, v in _client_extra(kind, pki, "agent-3")]
    with pytest.raises(zenoh.ZError):
        open_bus("client", connect=[endpoint], extra=wrong)


def test_identity_must_match_on_both_counts(pki, dictionary):
    """With ``match="both"`` a login as agent-3 with agent-4's certificate is no-one."""
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    router = open_bus("router", listen=[endpoint], extra=_router_extra("both-mtls", pki, dictionary))
    sessions = []
    try:
        world = open_bus("client", connect=[endpoint], extra=_client_extra("both-mtls", pki, "world"))
        sessions.append(world)
        cmds = Inbox()
        keep(world.declare_subscriber(f"commflock/{RUN}/agent/*/status", cmds))
        keep(world.liveliness().declare_token(keys.alive(RUN, "world", 0)))
        mixed = open_bus("client", connect=[endpoint],
                         extra=_client_extra("both-mtls", pki, "agent-3", cert_name="agent-4"))
        sessions.append(mixed)
        mixed.put(keys.status(RUN, 3), b"mixed-3")
        mixed.put(keys.status(RUN, 4), b"mixed-4")
        agent4 = open_bus("client", connect=[endpoint], extra=_client_extra("both-mtls", pki, "agent-4"))
        sessions.append(agent4)
        assert wait_token(agent4, keys.alive(RUN, "world", 0))
        agent4.put(keys.status(RUN, 4), b"sentinel")
        assert cmds.wait_for(b"sentinel"), "the genuine agent 4 was not delivered"
        # the mixed session may send nothing at all, so no sentinel can follow its puts on
        # the same session: a short bounded wait for what must not arrive
        assert not cmds.wait_for(b"mixed-4", timeout=0.5)
        assert not {b"mixed-3", b"mixed-4"} & cmds.payloads()
    finally:
        for s in reversed(sessions):
            s.close()
        router.close()


@needs_openssl
def test_tls_client_that_does_not_trust_the_ca_cannot_connect(pki):
    main, other = pki
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    router = open_bus("router", listen=[endpoint],
                      extra=tls_listen_settings(main["router"].cert, main["router"].key))  # TLS, no mTLS
    try:
        ok = open_bus("client", connect=[endpoint], extra=tls_connect_settings(main.ca.cert))
        ok.close()
        with pytest.raises(zenoh.ZError):
            open_bus("client", connect=[endpoint], extra=tls_connect_settings(other.ca.cert))
        with pytest.raises(zenoh.ZError):  # and without a CA only the public web CAs are trusted
            open_bus("client", connect=[endpoint])
    finally:
        router.close()
    mtls = open_bus("router", listen=[endpoint],
                    extra=tls_listen_settings(main["router"].cert, main["router"].key, client_ca=main.ca.cert))
    try:
        with pytest.raises(zenoh.ZError):  # mTLS: a client without a certificate is refused
            open_bus("client", connect=[endpoint], extra=tls_connect_settings(main.ca.cert))
    finally:
        mtls.close()


def test_only_the_radio_answers_radio_queries(dictionary):
    """declare_queryable and reply are the radio's; an agent's look-alike queryable is never asked."""
    endpoint = free_loopback_endpoint()
    router = open_bus("router", listen=[endpoint], extra=_router_extra("usrpwd-tcp", None, dictionary))
    sessions = []
    try:
        def client(name):
            sessions.append(open_bus("client", connect=[endpoint], extra=usrpwd_client_settings(name, PASSWORDS[name])))
            return sessions[-1]

        radio, agent4, tool = client("radio"), client("agent-4"), client("orchestrator")
        keep(radio.declare_queryable(keys.radio_rssi(RUN), lambda q: q.reply(keys.radio_rssi(RUN), b"rssi")))
        keep(radio.liveliness().declare_token(keys.alive(RUN, "radio", 0)))
        keep(agent4.declare_queryable(keys.radio_rssi(RUN), lambda q: q.reply(keys.radio_rssi(RUN), b"fake")))
        keep(agent4.liveliness().declare_token(keys.alive(RUN, "agent", 4)))  # after its queryable
        assert wait_token(tool, keys.alive(RUN, "radio", 0)) and wait_token(tool, keys.alive(RUN, "agent", 4))
        answers = [r.ok.payload.to_bytes() for r in tool.get(keys.radio_rssi(RUN), timeout=5.0) if r.ok is not None]
        assert answers == [b"rssi"]
    finally:
        for s in reversed(sessions):
            s.close()
        router.close()


# ---- two sites linked over mTLS -------------------------------------------------------------


def test_two_sites_over_mtls_with_access_control_at_the_agents_site(pki, dictionary):
    """Site A: the world, a router with mTLS for sites. Site B: agents 3, 4 behind a router
    with logins + access control, linked to A over mTLS and trusting it as ``site-a``."""
    main = pki[0]
    a_local, a_sites = free_loopback_endpoint(), free_loopback_endpoint().replace("tcp/", "tls/")
    b_agents = free_loopback_endpoint().replace("tcp/", "tls/")
    site_a = open_bus("router", listen=[a_local, a_sites],
                      extra=tls_listen_settings(main["site-a"].cert, main["site-a"].key, client_ca=main.ca.cert))
    site_b = open_bus("router", listen=[b_agents], connect=[a_sites], extra=merge_settings(
        tls_listen_settings(main["site-b"].cert, main["site-b"].key, client_ca=main.ca.cert),
        tls_connect_settings(main.ca.cert, cert=main["site-b"].cert, key=main["site-b"].key),
        usrpwd_router_settings(dictionary),
        access_control_settings(RUN, [3, 4], routers=["site-a"])))
    sessions = []
    try:
        world = open_bus("client", connect=[a_local])  # local to site A: plain loopback
        sessions.append(world)
        cmds = Inbox()
        keep(world.declare_subscriber(f"commflock/{RUN}/agent/*/status", cmds))
        keep(world.liveliness().declare_token(keys.alive(RUN, "world", 0)))

        def agent(name):
            s = open_bus("client", connect=[b_agents], extra=_client_extra("usrpwd-mtls", pki, name))
            sessions.append(s)
            return s

        agent3, agent4 = agent("agent-3"), agent("agent-4")
        recorder_b = agent("recorder")  # a listener at site B
        seen_at_b = Inbox()
        keep(recorder_b.declare_subscriber(f"commflock/{RUN}/agent/3/*", seen_at_b))
        keep(recorder_b.liveliness().declare_token(keys.alive(RUN, "recorder", 0)))
        senses = Inbox()
        keep(agent3.declare_subscriber(keys.sense(RUN, 3), senses))
        keep(agent3.liveliness().declare_token(keys.alive(RUN, "agent", 3)))
        for s in (agent3, agent4):
            assert wait_token(s, keys.alive(RUN, "world", 0)), "site B never saw the world of site A"
        assert wait_token(world, keys.alive(RUN, "agent", 3)) and wait_token(world, keys.alive(RUN, "recorder", 0))

        agent3.put(keys.status(RUN, 3), b"legit")
        assert cmds.wait_for(b"legit") and seen_at_b.wait_for(b"legit")
        world.put(keys.sense(RUN, 3), b"sense-3")  # A -> B: accepted from the router named site-a
        assert senses.wait_for(b"sense-3") and seen_at_b.wait_for(b"sense-3")

        agent4.put(keys.status(RUN, 3), b"spoof")
        agent4.put(keys.status(RUN, 4), b"sentinel")
        assert cmds.wait_for(b"sentinel")
        assert b"spoof" not in cmds.payloads()
        # from site A's side, a put on agent 3's key is refused by site B: its agents' keys
        # can only come from its own agents. The sentinel takes the same way behind it.
        world.put(keys.status(RUN, 3), b"spoof-from-a")
        world.put(keys.sense(RUN, 3), b"sense-3b")
        assert seen_at_b.wait_for(b"sense-3b")
        assert not {b"spoof", b"spoof-from-a"} & seen_at_b.payloads()
    finally:
        for s in reversed(sessions):
            s.close()
        site_b.close()
        site_a.close()


# ---- the CLI: commflock router with the flags of docs/security.md -------------------------


def test_cli_router_enforces_the_policy(pki, dictionary, tmp_path):
    main = pki[0]
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    router = subprocess.Popen(
        [sys.executable, "-m", "commflock.orchestrator.cli", "router", "--listen", endpoint,
         "--tls-ca", str(main.ca.cert), "--tls-cert", str(main["router"].cert), "--tls-key", str(main["router"].key),
         "--usrpwd-dict", str(dictionary), "--acl-run", RUN, "--acl-agents", "3-4"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[2])
    sessions = []
    try:
        first = router.stdout.readline()  # printed once the router is open (no upstream to wait for)
        assert first.startswith("router listening on"), first + router.stderr.read()
        security = [router.stdout.readline() for _ in range(3)]
        assert any("mTLS" in line for line in security) and any("access control" in line for line in security)
        pw = tmp_path / "pw"
        pw.write_text(PASSWORDS["agent-4"] + "\n")
        agent_opts = SecurityOptions(tls_ca=main.ca.cert, tls_cert=main["agent-4"].cert,
                                     tls_key=main["agent-4"].key, user="agent-4", password_file=pw)
        world = open_bus("client", connect=[endpoint], extra=_client_extra("usrpwd-mtls", pki, "world"))
        sessions.append(world)
        cmds = Inbox()
        keep(world.declare_subscriber(f"commflock/{RUN}/agent/*/status", cmds))
        keep(world.liveliness().declare_token(keys.alive(RUN, "world", 0)))
        agent4 = open_bus("client", connect=[endpoint], extra=client_setup(agent_opts, [endpoint]).extra)
        sessions.append(agent4)
        assert wait_token(agent4, keys.alive(RUN, "world", 0))
        agent4.put(keys.status(RUN, 3), b"spoof")
        agent4.put(keys.status(RUN, 4), b"sentinel")
        assert cmds.wait_for(b"sentinel") and b"spoof" not in cmds.payloads()
    finally:
        for s in reversed(sessions):
            s.close()
        router.terminate()
        try:
            _, err = router.communicate(timeout=30)  # drains the pipes while it stops
        except subprocess.TimeoutExpired:
            router.kill()
            _, err = router.communicate()
    assert router.returncode == 0, err


# ---- a whole run across two sites with the commands of docs/security.md --------------------


def _cli(*args: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=Path(__file__).resolve().parents[2])


@pytest.mark.integration
def test_secure_two_site_run(pki, dictionary, tmp_path):
    """The commands of docs/security.md: the run's router at site A (loopback), a gateway
    router at A with mTLS, site B's router with mTLS + logins + access control (certificate
    and login must both name the agent) linked to it, agents 4 and 5 at B over mTLS with
    their logins: the run completes with every command of the remote agents."""
    from commflock.bus.log import read_log
    from commflock.bus.messages import Status, decode_as
    from common import sites_scenario
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    main = pki[0]
    run_name = "secure-sites"
    run_router = free_loopback_endpoint()
    gateway = free_loopback_endpoint().replace("tcp/", "tls/")
    site_b = free_loopback_endpoint().replace("tcp/", "tls/")
    scenario, scenario_file = sites_scenario(tmp_path)
    tls = lambda name: ("--tls-ca", str(main.ca.cert), "--tls-cert", str(main[name].cert),  # noqa: E731
                        "--tls-key", str(main[name].key))
    procs = [_cli("router", "--listen", gateway, "--connect", run_router, *tls("site-a")),
             _cli("router", "--listen", site_b, "--connect", gateway, *tls("site-b"), "--usrpwd-dict",
                  str(dictionary), "--acl-run", run_name, "--acl-agents", "4,5", "--acl-routers", "site-a",
                  "--acl-match", "both")]
    for p in procs:
        line = p.stdout.readline()
        assert line.startswith("router listening"), line + p.stderr.read()
    for agent in (4, 5):
        pw = tmp_path / f"agent-{agent}.password"
        pw.write_text(PASSWORDS[f"agent-{agent}"] + "\n")
        procs.append(_cli("agent", "--connect", site_b, "--run", run_name, "--id", str(agent), "--scenario",
                          str(scenario_file), *tls(f"agent-{agent}"), "--user", f"agent-{agent}",
                          "--password-file", str(pw)))
    errors = {}
    try:
        result = run_scenario(scenario, RunOptions(out_dir=tmp_path / "out", quiet=True, listen=(run_router,),
                                                   run_name=run_name, remote_agents=(4, 5), launch_timeout_s=60))
        for p in procs[2:]:
            p.wait(20)  # remote agents end when the run tells everyone to stop
    finally:
        for i, p in enumerate(procs):
            if p.poll() is None:
                p.terminate()
            try:
                errors[i] = p.communicate(timeout=30)[1]
            except subprocess.TimeoutExpired:
                p.kill()
                errors[i] = p.communicate()[1]
    assert result.summary["agents"]["alive_at_end"] == 6, errors
    log = read_log(tmp_path / "out" / "log.mcap")
    for agent in range(6):
        ticks = {decode_as(r.payload, Status).k for r in log.iter_messages(keys.status(run_name, agent))}
        assert set(range(30)) <= ticks, f"agent {agent} missed ticks"
    assert result.summary["deadline_misses"] == 0
    assert all(p.returncode == 0 for p in procs[2:]), errors


def test_security_init_writes_what_the_commands_need(tmp_path):
    if not openssl_available():
        pytest.skip("openssl not installed")
    from commflock.orchestrator.cli import main

    assert main(["security-init", str(tmp_path / "s"), "--agents", "4-5", "--sites", "site-a,site-b"]) == 0
    s = tmp_path / "s"
    for name in ("ca", "site-a", "site-b", "agent-4", "agent-5"):
        assert (s / f"{name}.pem").is_file() and (s / f"{name}.key").stat().st_mode & 0o077 == 0
    users = dict(line.split(":", 1) for line in (s / "usrpwd.txt").read_text().splitlines())
    assert {"agent-4", "agent-5", "world", "radio", "orchestrator", "recorder"} <= set(users)
    assert (s / "passwords" / "agent-4").read_text().strip() == users["agent-4"]
    endpoint = free_loopback_endpoint().replace("tcp/", "tls/")
    router = open_bus("router", listen=[endpoint], extra=merge_settings(
        tls_listen_settings(s / "site-b.pem", s / "site-b.key", client_ca=s / "ca.pem"),
        usrpwd_router_settings(s / "usrpwd.txt")))
    try:
        agent = open_bus("client", connect=[endpoint], extra=merge_settings(
            tls_connect_settings(s / "ca.pem", cert=s / "agent-4.pem", key=s / "agent-4.key"),
            usrpwd_client_settings("agent-4", users["agent-4"])))
        agent.close()
    finally:
        router.close()
