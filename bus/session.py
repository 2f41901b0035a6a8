"""Zenoh session setup shared by every process.

Loopback by default, multicast scouting off, shared-memory transport off (a SIGKILLed
publisher leaks its shared-memory segment in the router), and a lease of 5 s (how long a
silent session is kept alive). The lease need not be short: a frozen agent is found in
about a second by its missed deadlines (:mod:`commflock.world.responsiveness`), and a
killed process's sockets close at once. It must be long enough that a process starved of
CPU on a loaded machine is not dropped, which 0.8 s was not (a live agent counted dead
while two busy loops held both cores); a frozen world, radio or recorder is found by the
lease alone. ``$COMMFLOCK_LEASE_MS`` sets it for every process of a run; sessions on the
low-latency transport (the local agents and their router) take at least
:data:`LOW_LATENCY_LEASE_MS`, as that transport keeps alive on a timer.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field, replace
from typing import Sequence

import zenoh

from commflock.bus.errors import CommflockError

__all__ = ["BusConfig", "zenoh_config", "free_loopback_endpoint", "BLOCK", "LOW_LATENCY", "LOW_LATENCY_MAX_AGENTS",
           "ONE_RUNTIME", "RUNTIME_ENV", "low_latency", "one_runtime", "router_limits", "router_lease_ms",
           "default_lease_ms", "LOW_LATENCY_LEASE_MS"]

BLOCK = zenoh.CongestionControl.BLOCK
DEFAULT_LEASE_MS = 5000
LEASE_ENV = "COMMFLOCK_LEASE_MS"


#: Zenoh's low-latency unicast transport: no transmission pipeline, a put is written to
#: the socket by the thread that makes it (QoS off: that transport has no priorities).
#: The agents of a local run use it on their link to the run's router, which enables it
#: too; a session without it (the world, the recorder, the radio, a remote agent) gets
#: the ordinary transport on its own link, as the link's two ends negotiate. Measured on
#: this 2-core machine, 20 agents flocking, 7 interleaved pairs: the agents' CPU per tick
#: 10.7 -> 9.1 ms (median), RTF 8.9 -> 9.8 (ahead in 5 of 7); at 100 agents the agents'
#: CPU fell 8 % and the router's rose (it writes every agent's sense itself), the RTF
#: about the same. An agent's own tx thread had cost 42 us a tick for its one status.
LOW_LATENCY = (("transport/unicast/lowlatency", "true"), ("transport/unicast/qos/enabled", "false"))

#: That transport cannot fragment: a message must fit one 64 KiB batch. An agent's
#: messages grow with its neighbours (a sense lists each, about 45 bytes), so runs of
#: more agents than this keep the ordinary transport (a sense of 999 neighbours: ~45 KB).
LOW_LATENCY_MAX_AGENTS = 1000


#: zenoh's runtimes (ZENOH_RUNTIME, RON) for a process of one session and one message a tick
#: each way: every runtime handed over to ``rx``, which has one worker thread. zenoh's
#: default is five runtimes, ``rx`` with two workers, and one sense read wakes both rx
#: workers and an app thread (tokio wakes an idle worker to steal the task), two more
#: context switches a tick than the one read and one put need (bench/README.md, "An
#: agent's zenoh threads"): a client answering a router's 400-byte message, 111 -> 94 us of
#: CPU a round; 100 agents holding, 25.1 -> 22.6 ms of the agents' CPU a tick.
ONE_RUNTIME = ("(rx: (worker_threads: 1), tx: (handover: rx), app: (handover: rx), net: (handover: rx), "
               "acc: (handover: rx))")
RUNTIME_ENV = "ZENOH_RUNTIME"


def one_runtime() -> None:
    """Give this process :data:`ONE_RUNTIME` unless ``$ZENOH_RUNTIME`` says otherwise.

    zenoh reads the variable as its runtimes start, at the process's first session, so
    this must run before ``zenoh.open`` (a forked child whose parent opened none: the
    fork server's children)."""
    os.environ.setdefault(RUNTIME_ENV, ONE_RUNTIME)


#: The lease of a session on the low-latency transport [ms], an agent's and the run's
#: router's: how long the other end keeps it while it is silent. That transport sends a
#: keep-alive every quarter of its own lease whether or not data flows (the ordinary one
#: only when idle), so a 5 s lease had every agent and the router write 0.8 a second on
#: each agent's link: at N = 1000 (0.6 s a tick) about 480 each way a tick, each waking a
#: zenoh thread of the agent (bench/README.md, "Many agents"). A killed process's sockets
#: close at once, and a frozen agent is found by its missed deadlines
#: (:mod:`commflock.world.responsiveness`), so only a frozen agent's token outlives it
#: longer; the world, recorder and radio keep the ordinary lease, which times their freezes.
LOW_LATENCY_LEASE_MS = 60_000

#: Sessions a router holds beyond its run's own processes: operators' commands (``kill``,
#: ``watch``, ``steer``), a restarted process whose old session is not yet gone, sites.
ROUTER_SPARE_SESSIONS = 64

#: How long a router gives a connection to finish its handshake [ms] (zenoh's default is
#: 10 s): with a thousand processes starting on two cores a client's half can wait for
#: the CPU that long; a start-up that truly hangs is named by the run's ``launch_stall_s``.
ROUTER_ACCEPT_TIMEOUT_MS = 60_000


def router_limits(clients: int) -> tuple[tuple[str, str], ...]:
    """A router's ``transport/unicast`` limits for ``clients`` sessions, all starting at once.

    zenoh's router admits 1000 sessions, 100 of them in their handshake at a time, each
    within 10 s. A run of N agents holds N + 3 sessions (world, recorder, radio) and
    opens them together, so both counts grow with ``clients`` (never below zenoh's own).

    Examples
    --------
    >>> dict(router_limits(1003))["transport/unicast/max_sessions"]
    '1067'
    """
    sessions = max(1000, int(clients) + ROUTER_SPARE_SESSIONS)
    return (("transport/unicast/max_sessions", str(sessions)), ("transport/unicast/accept_pending", str(sessions)),
            ("transport/unicast/accept_timeout", str(ROUTER_ACCEPT_TIMEOUT_MS)))


def low_latency(bus: "BusConfig") -> "BusConfig":
    """``bus`` with :data:`LOW_LATENCY` added to its settings and a lease of at least
    :data:`LOW_LATENCY_LEASE_MS` (that transport sends a keep-alive every quarter lease)."""
    return replace(bus, extra=(*bus.extra, *LOW_LATENCY), lease_ms=max(bus.lease_ms, LOW_LATENCY_LEASE_MS))


def router_lease_ms(low_latency_agents: bool) -> int:
    """The lease of a run's router [ms]: :data:`LOW_LATENCY_LEASE_MS` if its agents use the
    low-latency transport, $COMMFLOCK_LEASE_MS if longer or if they do not."""
    return max(LOW_LATENCY_LEASE_MS if low_latency_agents else 0, default_lease_ms())


def default_lease_ms() -> int:
    """The session lease [ms]: ``$COMMFLOCK_LEASE_MS`` if set, else :data:`DEFAULT_LEASE_MS`.

    Raises
    ------
    CommflockError
        If the variable is not a whole number of milliseconds from 100 to 600000.
    """
    text = os.environ.get(LEASE_ENV, "").strip()
    if not text:
        return DEFAULT_LEASE_MS
    try:
        value = int(text)
    except ValueError:
        raise CommflockError(f"{LEASE_ENV}={text!r}: expected a whole number of milliseconds") from None
    if not 100 <= value <= 600_000:
        raise CommflockError(f"{LEASE_ENV}={value}: must be from 100 to 600000 ms")
    return value


@dataclass(frozen=True)
class BusConfig:
    """How one process joins the bus.

    Attributes
    ----------
    mode : str
        ``router``, ``client`` or ``peer``.
    connect : tuple of str
        Endpoints to connect to, e.g. ``("tcp/127.0.0.1:7447",)``.
    listen : tuple of str
        Endpoints to listen on (a router's default is a free loopback port).
    lease_ms : int
        Session lease [ms]: how soon a frozen peer is declared gone.
    extra : tuple of (str, str)
        Further ``(key, json5 value)`` settings, e.g. TLS or access control.
    """

    mode: str = "client"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    lease_ms: int = field(default_factory=default_lease_ms)
    extra: tuple[tuple[str, str], ...] = field(default=())

    def __post_init__(self) -> None:
        if self.mode not in ("router", "client", "peer"):
            raise ValueError(f"mode must be router, client or peer, got {self.mode!r}")
        if self.mode == "client" and not self.connect:
            raise ValueError("a client needs at least one --connect endpoint")


def zenoh_config(bus: BusConfig) -> zenoh.Config:
    """A :class:`zenoh.Config` for ``bus``: never listens beyond what it is told."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(bus.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false" if bus.mode == "client" else "true")
    conf.insert_json5("transport/shared_memory/enabled", "false")
    conf.insert_json5("transport/link/tx/lease", str(int(bus.lease_ms)))
    conf.insert_json5("connect/endpoints", json.dumps(list(bus.connect)))
    conf.insert_json5("listen/endpoints", json.dumps(list(bus.listen)))
    for key, value in bus.extra:
        conf.insert_json5(key, value)
    return conf


def free_loopback_endpoint() -> str:
    """A TCP endpoint on 127.0.0.1 with a port that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    return f"tcp/127.0.0.1:{port}"


#: zenoh link protocols whose address is ``host:port``
_HOST_PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
_OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "vsock", "serial")


def check_endpoint(text: str) -> str:
    """``text`` if it is a zenoh endpoint ``<protocol>/<address>``, else a one-line ValueError.

    For the IP protocols the address must be ``host:port`` with a port in 0..65535 (an IPv6
    host in brackets). Metadata (``?...``) and config (``#...``) suffixes are left to zenoh.
    """
    protocol, slash, address = text.partition("/")
    if not slash or not address:
        raise ValueError(f"{text!r} is not an endpoint: expected <protocol>/<address>, e.g. tcp/127.0.0.1:7447")
    if protocol not in _HOST_PORT_PROTOCOLS + _OTHER_PROTOCOLS:
        known = ", ".join(_HOST_PORT_PROTOCOLS + _OTHER_PROTOCOLS)
        raise ValueError(f"{text!r}: unknown protocol {protocol!r} (one of {known})")
    if protocol in _HOST_PORT_PROTOCOLS:
        hostport = address.split("?", 1)[0].split("#", 1)[0]
        host, colon, port = hostport.rpartition(":")
        if not colon or not host or not port.isdigit() or int(port) > 65535:
            raise ValueError(f"{text!r}: the address must be host:port with a port from 0 to 65535")
    return text


def split_endpoints(values: Sequence[str] | None) -> tuple[str, ...]:
    """``["a,b", "c"]`` -> ``("a", "b", "c")`` (CLI options may repeat or use commas)."""
    out: list[str] = []
    for value in values or ():
        out.extend(v.strip() for v in value.split(",") if v.strip())
    return tuple(out)
