"""run --foxglove and replay --foxglove: a WebSocket client speaking the Foxglove protocol decodes what it is sent.

The client is the ``websockets`` package with the protocol written out here (subprotocol
``foxglove.sdk.v1``: JSON ``serverInfo`` and ``advertise``, a JSON ``subscribe``, binary
message-data frames); protobuf channels are decoded with ``mcap-protobuf-support`` from
the schema the server advertised, JSON channels checked against their advertised JSON
schema with ``jsonschema``. Nothing of commflock decodes.
"""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import struct
import subprocess
import sys
import threading

import jsonschema
import pytest
from mcap.records import Schema
from mcap_protobuf.decoder import DecoderFactory
from websockets.sync.client import connect

from commflock.bus import keys
from commflock.bus.messages import FaultRequest, Stop, encode
from commflock.bus.session import free_loopback_endpoint
from common import open_client, processes_of_run, run, small_scenario

pytestmark = pytest.mark.integration

SUBPROTOCOL = "foxglove.sdk.v1"
MESSAGE_DATA = 0x01
SCENE, PLOT = "/scene/bodies", "/plots/agent/0/status"


class FoxgloveClient:
    """A Foxglove WebSocket client: the channels advertised, subscriptions, decoded messages."""

    def __init__(self, ws) -> None:
        self.ws = ws
        assert ws.subprotocol == SUBPROTOCOL
        self.channels: dict[int, dict] = {}
        self.subscribed: dict[int, dict] = {}
        self.info = None

    def advertised(self, topics: set[str], timeout_s: float = 30.0) -> dict[str, dict]:
        """Read until every topic of ``topics`` is advertised; ``{topic: channel}``."""
        while not topics <= {c["topic"] for c in self.channels.values()}:
            self._take(self.ws.recv(timeout_s))
        return {c["topic"]: c for c in self.channels.values()}

    def subscribe(self, channels: list[dict]) -> None:
        subs = [{"id": n, "channelId": c["id"]} for n, c in enumerate(channels, start=1)]
        self.subscribed.update({s["id"]: c for s, c in zip(subs, channels)})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def messages(self, want: dict[str, int], timeout_s: float = 60.0) -> dict[str, list[tuple[int, object]]]:
        """Read until ``want[topic]`` messages of each topic came; ``{topic: [(log time, decoded)]}``."""
        got: dict[str, list] = {t: [] for t in want}
        while any(len(got[t]) < n for t, n in want.items()):
            frame = self.ws.recv(timeout_s)
            if isinstance(frame, str):
                self._take(frame)
                continue
            assert frame[0] == MESSAGE_DATA, f"unexpected binary opcode {frame[0]}"
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            channel = self.subscribed[sub_id]
            got.setdefault(channel["topic"], []).append((log_time, decode(channel, frame[13:])))
        return got

    def _take(self, text: str) -> None:
        msg = json.loads(text)
        if msg["op"] == "serverInfo":
            self.info = msg
        elif msg["op"] == "advertise":
            self.channels.update({c["id"]: c for c in msg["channels"]})



def client(url: str):
    """The connection (a context manager; its ``FoxgloveClient`` is what it enters as)."""
    return _Connection(url)


class _Connection:
    def __init__(self, url: str) -> None:
        self.cm = connect(url, subprotocols=[SUBPROTOCOL], open_timeout=20, max_size=None)

    def __enter__(self) -> FoxgloveClient:
        return FoxgloveClient(self.cm.__enter__())

    def __exit__(self, *exc: object) -> None:
        self.cm.__exit__(*exc)


def decode(channel: dict, data: bytes) -> object:
    """Decode with the channel's advertised schema, by independent decoders only."""
    if channel["encoding"] == "protobuf":
        assert channel["schemaEncoding"] == "protobuf"
        schema = Schema(id=1, name=channel["schemaName"], encoding="protobuf",
                        data=base64.b64decode(channel["schema"]))
        return DecoderFactory().decoder_for("protobuf", schema)(data)
    assert channel["encoding"] == "json" and channel["schemaEncoding"] == "jsonschema"
    value = json.loads(data)
    jsonschema.validate(value, json.loads(channel["schema"]))
    return value


def _serving_line(proc: subprocess.Popen, lines: list[str]) -> str:
    """Read the command's stderr until the server's URL is printed; the URL."""
    for line in proc.stderr:
        lines.append(line)
        found = re.search(r"live on (ws://\S+)", line)
        if found:
            threading.Thread(target=lambda: lines.extend(proc.stderr), daemon=True).start()
            return found.group(1).rstrip(";")
    raise AssertionError(f"no server URL on stderr: {''.join(lines)}")


def _command(*args: str, env_dir) -> subprocess.Popen:
    env = dict(os.environ, COMMFLOCK_STATE_DIR=str(env_dir))
    return subprocess.Popen([sys.executable, "-m", "commflock", *args], stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)


def _check_scene_and_plot(got: dict) -> None:
    for _, update in got[SCENE]:
        ids = [e.id for e in update.entities]
        assert ids == [f"agent/{i}" for i in range(4)]
        assert all(len(e.cylinders) == 1 and len(e.arrows) == 1 and e.frame_id == "world" for e in update.entities)
    for log_time, plot in got[PLOT]:
        assert log_time == round(plot["k"] * 0.1 * 1e9) and plot["mode"]
        assert plot["buffer_bytes"] >= 0


LIVE_TOML = (
    'name = "fox-live"\nseed = 3\nduration_s = 60.0\n[world]\nbounds = [-6.0, -6.0, 6.0, 6.0]\n'
    '[goal]\nposition = [4.0, 4.0]\nradius_m = 0.5\n[[groups]]\ncount = 4\nbehavior = "hold"\n'
    'radius_m = 0.2\nstart = { kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 2 }\n')


def test_run_serves_its_scene_and_plots_live(tmp_path):
    toml = tmp_path / "s.toml"  # a minute of real time: the test ends it once it has what it reads
    toml.write_text(LIVE_TOML)
    endpoint = free_loopback_endpoint()
    proc = _command("run", str(toml), "--realtime", "--quiet", "--out", str(tmp_path / "out"), "--run-name",
                    "fox-live", "--listen", endpoint, "--foxglove", "127.0.0.1:0", env_dir=tmp_path / "state")
    lines: list[str] = []
    try:
        url = _serving_line(proc, lines)
        assert url.startswith("ws://127.0.0.1:")
        with client(url) as fox:
            channels = fox.advertised({SCENE, PLOT, "/scene/map", "/tf", "/plots/swarm"})
            assert channels[SCENE]["schemaName"] == "foxglove.SceneUpdate"
            assert channels[PLOT]["schemaName"] == "commflock.AgentStatusPlot"
            fox.subscribe([channels[SCENE], channels[PLOT], channels["/scene/map"]])
            got = fox.messages({SCENE: 5, PLOT: 5, "/scene/map": 1})
            # the viewer's login may only look: its stop and its kill are dropped by the router
            with open_client(endpoint, run="fox-live", state=tmp_path / "state", identity="viewer") as viewer:
                viewer.put(keys.control_stop("fox-live"), encode(Stop(seq=0)))
                viewer.put(keys.operator_fault("fox-live"), encode(FaultRequest(seq=0, action="kill", target="agent/1")))
                later = fox.messages({SCENE: 20})[SCENE]  # 2 s of the run's real time after both
        assert all({m.key: m.value for m in e.metadata}["alive"] == "true" for _, u in later[-5:] for e in u.entities)
        _check_scene_and_plot(got)
        (_, scenery), = got["/scene/map"][:1]
        assert [e.id for e in scenery.entities] == ["bounds", "goal/0"]
        os.killpg(proc.pid, signal.SIGINT)  # a Ctrl-C: the run stops its processes, the viewer too
        assert proc.wait(60) == 130, "".join(lines)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert processes_of_run("fox-live") == []
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["ended"]["reason"] == "interrupted"


#: how long the replay test's replay lasts [s of wall time]
REPLAY_S = 10.0


def test_replay_waits_for_a_client_then_serves(tmp_path):
    run(small_scenario("fox-replay", agents=4, ticks=40), tmp_path / "run")
    # The replay is paced by the run's wall time, which a fast machine makes a fraction of a
    # second: slowed to last about 10 s whatever it was, the client's subscription (late on a
    # loaded machine) misses few of the 41 ticks, and the server forwards at most 20
    # messages a second per key.
    wall_s = json.loads((tmp_path / "run" / "summary.json").read_text())["wall_time_s"]
    rate = f"{max(wall_s / REPLAY_S, 1e-3):.6f}"
    proc = _command("replay", str(tmp_path / "run" / "log.mcap"), "--foxglove", "127.0.0.1:0", "--rate", rate,
                    env_dir=tmp_path / "state")
    lines: list[str] = []
    try:
        with client(_serving_line(proc, lines)) as fox:
            channels = fox.advertised({SCENE, PLOT})
            fox.subscribe([channels[SCENE], channels[PLOT]])
            got = fox.messages({SCENE: 10, PLOT: 10})
        _check_scene_and_plot(got)
        assert proc.wait(60) == 0, "".join(lines)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
