"""How often each end of an idle link writes a keep-alive, by transport and lease.

A router and one client in this process, idle for ``--window`` seconds; the data
segments each end's socket sent meanwhile (``ss -ti``'s ``data_segs_out``), which on an
idle link are its keep-alives. The low-latency transport writes one every quarter of
the writer's own lease whether data flows or not (the ordinary transport only on an idle
link), so with the agents' sessions on it the run's leases set how many it writes.

    python bench/keepalive.py
"""

from __future__ import annotations

import argparse
import re
import subprocess
import time

import zenoh

from commflock.bus.session import LOW_LATENCY, BusConfig, free_loopback_endpoint, zenoh_config


def data_segments(filter_: str) -> int:
    """Data segments sent so far by the sockets ``ss`` selects with ``filter_``."""
    out = subprocess.run(["ss", "-tin", filter_], capture_output=True, text=True, check=True).stdout
    return sum(int(x) for x in re.findall(r"data_segs_out:(\d+)", out))


def idle_writes(router_lease_ms: int, client_lease_ms: int, window_s: float) -> tuple[int, int]:
    """(router -> client, client -> router) data segments over ``window_s`` of an idle link."""
    endpoint = free_loopback_endpoint()
    port = endpoint.rsplit(":", 1)[1]
    router = zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,), lease_ms=router_lease_ms,
                                               extra=LOW_LATENCY)))
    client = zenoh.open(zenoh_config(BusConfig(connect=(endpoint,), lease_ms=client_lease_ms, extra=LOW_LATENCY)))
    try:
        time.sleep(1.0)
        a = data_segments(f"( sport = :{port} )"), data_segments(f"( dport = :{port} )")
        time.sleep(window_s)
        b = data_segments(f"( sport = :{port} )"), data_segments(f"( dport = :{port} )")
        return b[0] - a[0], b[1] - a[1]
    finally:
        client.close()
        router.close()


def busy_writes(low_latency: bool, puts: int, period_s: float) -> int:
    """Router -> client data segments while the router puts ``puts`` samples, one every
    ``period_s``, to a subscriber of the client (5 s leases): the puts plus keep-alives."""
    endpoint = free_loopback_endpoint()
    port = endpoint.rsplit(":", 1)[1]
    extra = LOW_LATENCY if low_latency else ()
    router = zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,), lease_ms=5000, extra=extra)))
    client = zenoh.open(zenoh_config(BusConfig(connect=(endpoint,), lease_ms=5000, extra=extra)))
    try:
        sub = client.declare_subscriber("bench/keepalive", lambda sample: None)
        pub = router.declare_publisher("bench/keepalive")
        time.sleep(1.0)
        a = data_segments(f"( sport = :{port} )")
        for _ in range(puts):
            pub.put(b"x")
            time.sleep(period_s)
        written = data_segments(f"( sport = :{port} )") - a
        sub.undeclare()
        return written
    finally:
        client.close()
        router.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--window", type=float, default=10.0, help="idle seconds counted")
    args = parser.parse_args()
    print(f"low-latency link idle {args.window:g} s: data segments written")
    for router_ms, client_ms in ((5000, 5000), (5000, 60000), (60000, 5000), (60000, 60000)):
        down, up = idle_writes(router_ms, client_ms, args.window)
        print(f"  router lease {router_ms / 1e3:4.0f} s, client lease {client_ms / 1e3:4.0f} s: "
              f"router -> client {down:3d}, client -> router {up:3d}")
    puts = int(args.window / 0.05)
    print(f"router putting every 50 ms for {args.window:g} s ({puts} puts), 5 s leases: router -> client data segments "
          f"low-latency {busy_writes(True, puts, 0.05)}, ordinary {busy_writes(False, puts, 0.05)}")


if __name__ == "__main__":
    main()
