"""What ``run --foxglove`` costs the lock-step: the same runs without the live server, with it
and no client, and with it and a client subscribed to every channel, interleaved in one sitting.

For each N, ``--repeats`` rounds of three runs of bench/scale.py's open field (flocking,
dt 0.1 s), the order rotating between rounds so that a drift of the machine's speed hits
every side alike. The client is a Foxglove WebSocket client (``websockets``, subprotocol
``foxglove.sdk.v1``) in a thread of this process that subscribes to every advertised
channel and counts what it is sent. Prints the median real-time factor of each side, the
ratios to the run without a server, and the messages the client received per run.

    python bench/foxglove_live.py --sizes 20 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

from commflock.orchestrator.runtime.run import RunOptions, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402  (the same field as bench/scale.py)

SIDES = ("off", "server", "client")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Client(threading.Thread):
    """Connects as soon as the server listens (a bench may poll), subscribes to everything, counts."""

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port = port
        self.received = 0
        self.stop = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        while not self.stop.is_set():
            try:
                ws = connect(f"ws://127.0.0.1:{self.port}", subprotocols=["foxglove.sdk.v1"], max_size=None)
                break
            except OSError:
                time.sleep(0.05)
        else:
            return
        with ws:
            sub = 0
            while not self.stop.is_set():
                try:
                    frame = ws.recv(0.2)
                except TimeoutError:
                    continue
                except Exception:  # the server stopped with the run
                    return
                if isinstance(frame, bytes):
                    self.received += 1
                    continue
                msg = json.loads(frame)
                if msg.get("op") == "advertise":
                    subs = [{"id": sub + n, "channelId": c["id"]} for n, c in enumerate(msg["channels"], start=1)]
                    sub += len(subs)
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))


def one_run(n: int, duration_s: float, seed: int, side: str) -> tuple[dict, int]:
    port = _free_port()
    client = _Client(port) if side == "client" else None
    if client is not None:
        client.start()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            options = RunOptions(out_dir=Path(tmp), quiet=True,
                                 foxglove=None if side == "off" else ("127.0.0.1", port))
            summary = run_scenario(open_field(n, "flocking", duration_s, seed=seed), options).summary
    finally:
        if client is not None:
            client.stop.set()
            client.join(5.0)
    return summary, client.received if client is not None else 0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20])
    parser.add_argument("--repeats", type=int, default=3, help="rounds of the three runs per size")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"flocking open field, dt 0.1 s, {args.duration} s simulated, {args.repeats} interleaved rounds; medians")
    print(f"{'N':>4} {'RTF off':>8} {'RTF server':>11} {'RTF client':>11} {'server/off':>11} {'client/off':>11}"
          f" {'msgs to client':>15}  (RTF of each round, off/server/client)")
    for n in args.sizes:
        rtf: dict[str, list[float]] = {side: [] for side in SIDES}
        received = []
        for r in range(args.repeats):
            order = SIDES[r % 3:] + SIDES[:r % 3]
            for side in order:
                summary, got = one_run(n, args.duration, seed=r, side=side)
                rtf[side].append(summary["real_time_factor"])
                if side == "client":
                    received.append(got)
        med = {side: statistics.median(v) for side, v in rtf.items()}
        rounds = " ".join(f"{a:.2f}/{b:.2f}/{c:.2f}" for a, b, c in zip(*(rtf[s] for s in SIDES)))
        print(f"{n:4d} {med['off']:8.2f} {med['server']:11.2f} {med['client']:11.2f} "
              f"{med['server'] / med['off']:11.3f} {med['client'] / med['off']:11.3f} "
              f"{int(statistics.median(received)):15d}  ({rounds})", flush=True)


if __name__ == "__main__":
    main()
