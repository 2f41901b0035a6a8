"""A run live in Foxglove: a Foxglove WebSocket server fed by a subscriber on the run's bus.

:class:`LiveServer` serves the channels of
:mod:`commflock.orchestrator.views.foxglove_scene` (the same transcription as the file
export) on the SDK's WebSocket server (:func:`foxglove.start_server`), fed with the
``world/state`` and ``agent/*/link`` messages a zenoh subscriber receives, and every
``agent/*/status`` from the world's ``world/log`` (a status may reach the world on a local
link, never on zenoh). Two things keep it from slowing the lock-step, whose processes share the
machine's cores with it: messages are transcribed only while a client is subscribed to
some channel (a server nobody watches costs the run only the zenoh delivery), and at most
``max_rate_hz`` messages a second per key (wall clock), which is more than a screen shows,
while a lock-step run may tick a hundred times a second; the file export has every tick.
The viewer process also runs at a lower scheduling priority (nice 10) than the swarm. The
map is sent again whenever a client subscribes, so a client that joins late still gets it.

``commflock run --foxglove`` runs :func:`main` as a process of the run (role
``viewer``, logged in with the run's viewer login, which may only subscribe: see
:func:`commflock.bus.security.access_control_policy`); ``commflock replay --foxglove``
feeds a server from the replay's own session.

The server listens on loopback unless told otherwise: the Foxglove WebSocket protocol
has no authentication, so anyone who reaches the port sees the whole run
(:func:`parse_address`).
"""

from __future__ import annotations

import ipaddress
import os
import sys
import threading
import time
from typing import Any, Callable

from foxglove.websocket import ServerListener

from commflock.bus import keys
from commflock.bus.messages import statuses_in_world_log
from commflock.bus.errors import CommflockError
from commflock.bus.scenario import Scenario

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "parse_address", "check_free", "LiveServer", "subscribe", "main"]

DEFAULT_HOST = "127.0.0.1"
#: Foxglove's own default, which its "open connection" dialog proposes
DEFAULT_PORT = 8765
#: most messages a second per key the live server transcribes (wall clock)
MAX_RATE_HZ = 20.0
#: the viewer's scheduling priority: below the swarm's, whose lock-step it must not slow
VIEWER_NICE = 10


def parse_address(text: str | None, *, allow_remote: bool = False, option: str = "--foxglove") -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT``, ``HOST`` or nothing -> ``(host, port)`` (defaults 127.0.0.1:8765).

    Parameters
    ----------
    text : str or None
        The option's value ("" or None: the defaults). An IPv6 host is written in brackets,
        ``[::1]:8765``. Port 0 takes a free port.
    allow_remote : bool
        Accept a host that is not a loopback address (the server has no authentication).
    option : str
        The option's name, for the error message.

    Raises
    ------
    CommflockError
        If the port is not 0..65535 or the host is not loopback and ``allow_remote`` is false.

    Examples
    --------
    >>> parse_address("127.0.0.1:9000")
    ('127.0.0.1', 9000)
    >>> parse_address(None)
    ('127.0.0.1', 8765)
    """
    host, port_text = DEFAULT_HOST, str(DEFAULT_PORT)
    text = (text or "").strip()
    if text.startswith("["):
        inner, _, rest = text[1:].partition("]")
        host = inner or DEFAULT_HOST
        port_text = rest[1:] if rest.startswith(":") else (rest or port_text)
    elif text.count(":") == 1:
        head, port_text = text.split(":")
        host = head or DEFAULT_HOST
    elif text:
        host = text
    try:
        port = int(port_text)
        if not 0 <= port <= 65535:
            raise ValueError
    except ValueError:
        raise CommflockError(f"{option} {text}: the port must be a number 0..65535 (0: any free port)") from None
    if not allow_remote and not _is_loopback(host):
        raise CommflockError(f"{option} {text}: {host} is not a loopback address, and the Foxglove WebSocket "
                             "server has no login: anyone who reaches it sees the whole run; add "
                             "--foxglove-allow-remote to serve there anyway")
    return host, port


def check_free(host: str, port: int, option: str = "--foxglove") -> None:
    """Refuse, in one line, a port something already listens on (before a run starts).

    Raises
    ------
    CommflockError
        If ``host:port`` cannot be bound (port 0 is always free).
    """
    import socket

    if port == 0:
        return
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a server binds: TIME_WAIT is no conflict
        try:
            probe.bind((host, port))
        except OSError as exc:
            raise CommflockError(f"{option} {host}:{port}: cannot listen there ({exc.strerror}); choose another "
                                 "port, or 0 for any free one") from None


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


class LiveServer:
    """A Foxglove WebSocket server with the channels of a run of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (the map, the bodies, the agents' channels).
    host : str
        Address to listen on.
    port : int
        Port (0: a free one; :attr:`port` says which).
    name : str
        The server's name, shown by Foxglove.
    max_rate_hz : float
        Most messages per second per key transcribed (wall clock); the rest are dropped.

    Raises
    ------
    CommflockError
        If the server cannot listen there (the port is taken, say).
    """

    def __init__(self, scenario: Scenario, host: str, port: int, name: str, *,
                 max_rate_hz: float = MAX_RATE_HZ) -> None:
        import foxglove

        from commflock.orchestrator.views.foxglove_channels import RunChannels
        from commflock.orchestrator.views.foxglove_scene import SceneBuilder

        self.builder = SceneBuilder(scenario)
        self.context = foxglove.Context()
        self.channels = RunChannels(scenario, self.context)
        self.host = host
        self.map_wanted = threading.Event()
        self.period_s = 1.0 / max_rate_hz
        self._last: dict[str, float] = {}
        try:
            self.server = foxglove.start_server(name=name, host=host, port=port, context=self.context,
                                                server_listener=_Listener(self.map_wanted))
        except Exception as exc:  # the SDK raises its own error types for a failed bind
            self.channels.close()
            raise CommflockError(f"--foxglove {host}:{port}: cannot serve there ({exc}); choose another port") \
                from None

    @property
    def port(self) -> int:
        return self.server.port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"ws://{host}:{self.port}"

    def feed(self, key: str, payload: bytes) -> None:
        """Transcribe one bus message onto the channels (nothing while no client watches)."""
        if not self.channels.subscribed():
            return
        now = time.monotonic()
        if now - self._last.get(key, -self.period_s) < self.period_s:
            return
        self._last[key] = now
        if self.map_wanted.is_set():  # a client subscribed since: it needs the map
            self.send_map()
        for item in self.builder.message(key, payload):
            self.channels.log(item)

    def send_map(self) -> None:
        """The map, again (Foxglove replaces entities by id, so a repeat changes nothing drawn)."""
        self.map_wanted.clear()
        for item in self.builder.static():
            self.channels.log(item)

    def serve_until(self, done: Callable[[], bool], poll_s: float = 0.5) -> None:
        """Send the map whenever a client subscribes, until ``done()``."""
        while not done():
            if self.map_wanted.wait(poll_s):
                self.send_map()

    def stop(self) -> None:
        self.channels.close()
        self.server.stop()


class _Listener(ServerListener):
    """The server's callbacks (the protocol's defaults, but): a subscription asks for the
    map, which another thread sends (the SDK calls this from its own)."""

    def __init__(self, map_wanted: threading.Event) -> None:
        self.map_wanted = map_wanted

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self.map_wanted.set()


def subscribe(session: Any, run: str, server: LiveServer, *, replay: bool = False) -> list[Any]:
    """Declare the subscribers that feed ``server`` from ``run``'s bus (``*``: any run).

    A live run's statuses come in the world's ``world/log`` (a status may reach the world on
    a local link, never on zenoh); a ``replay`` puts the log's statuses on their own keys.
    """
    def on_sample(sample: Any) -> None:
        server.feed(str(sample.key_expr), sample.payload.to_bytes())

    def on_world_log(sample: Any) -> None:  # the statuses, however they reached the world
        for key, payload in statuses_in_world_log(sample.payload.to_bytes()):
            server.feed(key, payload)

    statuses = (keys.status(run, "*"), on_sample) if replay else (keys.world_log(run), on_world_log)
    return [session.declare_subscriber(keys.world_state(run), on_sample),
            session.declare_subscriber(*statuses),
            session.declare_subscriber(keys.link(run, "*"), on_sample)]


def main(run: str, scenario: dict, bus: Any, *, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
    """The viewer process of a run: serve it live until SIGTERM.

    Parameters
    ----------
    run : str
        The run's name.
    scenario : dict
        The run's scenario (:meth:`commflock.bus.scenario.Scenario.to_dict`).
    bus : BusConfig
        How to join the run's bus (on a closed bus, with the viewer's login).
    host, port
        Where to serve (port 0: a free one).

    Prints ``foxglove: run RUN live on ws://HOST:PORT`` on stderr once the server listens.
    """
    import zenoh

    from commflock.bus.proc import become_process
    from commflock.bus.scenario import scenario_from_dict
    from commflock.bus.session import zenoh_config

    become_process("viewer", 0, run)
    os.nice(VIEWER_NICE)
    try:
        server = LiveServer(scenario_from_dict(scenario), host, port, name=f"commflock {run}")
    except CommflockError as exc:
        print(f"commflock: error: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    try:
        with zenoh.open(zenoh_config(bus)) as session:
            subs = subscribe(session, run, server)
            print(f"foxglove: run {run} live on {server.url}", file=sys.stderr, flush=True)
            try:
                server.serve_until(lambda: False)  # SIGTERM ends it (SystemExit)
            finally:
                for sub in subs:
                    sub.undeclare()
    finally:
        server.stop()
