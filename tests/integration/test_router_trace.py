"""The router's access-control trace is counted and never reaches stdout, be it a file or a pipe."""

import json
import subprocess
import sys
import textwrap

import pytest

pytestmark = pytest.mark.integration

# A closed router in this process, agent-0 refused twice, then its own key as the sentinel:
# one session keeps its messages in order, so the sentinel arriving means both were judged.
SCRIPT = textwrap.dedent("""
    import json, threading, zenoh
    from commflock.bus import keys
    from commflock.bus.acl_trace import AclTraceCounter
    from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config
    from commflock.orchestrator.runtime.credentials import RunCredentials
    from commflock.orchestrator.runtime.router_trace import router_trace

    print("before", flush=True)
    run, ids = "tr", range(2)
    credentials = RunCredentials.create(run, ids)
    endpoint = free_loopback_endpoint()
    got = threading.Event()
    try:
        with router_trace().counting(AclTraceCounter(run)) as counter:
            with zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,),
                                                   extra=credentials.router_settings(run, ids)))) as router:
                with router.declare_subscriber(keys.status(run, 0), lambda s: got.set()):
                    agent = credentials.client(BusConfig(mode="client", connect=(endpoint,)), "agent-0")
                    with zenoh.open(zenoh_config(agent)) as session:
                        session.put(keys.status(run, 1), b"x")
                        session.put(keys.control_stop(run), b"x")
                        session.put(keys.status(run, 0), b"x")
                        assert got.wait(30)
        print(json.dumps(counter.summary()), counter.live)
    finally:
        credentials.remove()
    print("after")
""")


@pytest.mark.parametrize("into", ["file", "pipe"])
def test_refusals_are_counted_and_stdout_holds_only_what_python_printed(tmp_path, into):
    env_script = tmp_path / "script.py"
    env_script.write_text(SCRIPT)
    if into == "file":
        with open(tmp_path / "out.txt", "wb") as out:
            subprocess.run([sys.executable, str(env_script)], stdout=out, check=True, timeout=120)
        text = (tmp_path / "out.txt").read_text()
    else:
        text = subprocess.run([sys.executable, str(env_script)], stdout=subprocess.PIPE, check=True,
                              timeout=120, text=True).stdout
    before, counts, after = text.splitlines()
    assert (before, after) == ("before", "after")
    summary, live = counts.rsplit(" ", 1)
    assert live == "True"
    assert json.loads(summary) == {"total": 2, "rows": [
        {"login": "agent-0", "kind": "put", "flow": "ingress", "key_family": family, "count": 1}
        for family in ("agent/*/status", "control/stop")]}
