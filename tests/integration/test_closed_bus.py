"""The closed local bus: attacks from outside the run, and from a login of its own, change nothing.

Each attack of an anonymous local client, of a client holding another run's credentials
and of a compromised agent (a real login of the run) is tried during a real run; the run's
trajectories are byte-identical to an undisturbed run of the same scenario.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import zenoh

from commflock.bus import keys
from commflock.bus.messages import FaultRequest, FormationHeading, Resume, Status, Stop, WorldState, encode
from commflock.bus.security import usrpwd_client_settings
from commflock.bus.session import BLOCK, BusConfig, free_loopback_endpoint, zenoh_config
from commflock.orchestrator.runtime.credentials import RunCredentials
from common import open_client, processes_of_run, wait_tick

pytestmark = pytest.mark.integration

SCENARIO = (
    'name = "closed"\nseed = 3\nduration_s = 200.0\n[world]\nbounds = [-6.0, -6.0, 6.0, 6.0]\n'
    '[goal]\nposition = [4.0, 4.0]\nradius_m = 0.5\n[[groups]]\ncount = 4\nbehavior = "goto"\n'
    'radius_m = 0.2\nstart = { kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 2 }\n')


def _start(tmp_path: Path, name: str, *flags: str):
    scenario = tmp_path / "s.toml"
    scenario.write_text(SCENARIO)
    endpoint = free_loopback_endpoint()
    env = {**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")}
    proc = subprocess.Popen([sys.executable, "-m", "commflock", "run", str(scenario), "--quiet", "--listen", endpoint,
                             "--run-name", name, "--out", str(tmp_path / name), *flags],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return proc, endpoint


def _finish(proc) -> bytes:
    """The run's stdout, once it has exited 0."""
    out, err = proc.communicate(timeout=180)
    assert proc.returncode == 0, err.decode()[-2000:]
    return out


def _refused(endpoint: str, extra=()) -> bool:
    conf = BusConfig(mode="client", connect=(endpoint,), extra=(("connect/timeout_ms", "500"), *extra))
    try:
        zenoh.open(zenoh_config(conf)).close()
    except zenoh.ZError:
        return True
    return False


def test_attacks_change_nothing_and_the_world_counts_what_it_dropped(tmp_path):
    quiet, quiet_endpoint = _start(tmp_path, "undisturbed")
    _finish(quiet)

    proc, endpoint = _start(tmp_path, "attacked", "--count-acl-refusals")
    run = "attacked"
    state = tmp_path / "state"
    other = RunCredentials.create("another-run", range(4))
    try:
        with open_client(endpoint, run=run, state=state) as operator:
            wait_tick(operator, run, 20)
            # from outside the run: no session at all
            assert _refused(endpoint), "an anonymous client got a session"
            assert _refused(endpoint, usrpwd_client_settings("agent-1", other.passwords["agent-1"]))
            assert _refused(endpoint, usrpwd_client_settings("operator", other.passwords["operator"]))
            # a compromised agent of the run: a login of its own, used against the others
            with open_client(endpoint, run=run, state=state, identity="agent-0") as agent0:
                forged = _status(agent=1, k=10**9)
                agent0.put(keys.status(run, 1), forged, congestion_control=BLOCK)   # not its key: the router drops it
                agent0.put(keys.status(run, 0), forged, congestion_control=BLOCK)   # its key, another's id: the world drops it
                own_future = _status(agent=0, k=10**9)
                agent0.put(keys.status(run, 0), own_future, congestion_control=BLOCK)  # a tick not yet planned
                # control actions and operator requests: not its keys, the router drops them
                agent0.put(keys.control_stop(run), encode(Stop(seq=0)), congestion_control=BLOCK)
                agent0.put(keys.control_resume(run), encode(Resume(seq=0, k=10**9)), congestion_control=BLOCK)
                agent0.put(keys.operator_fault(run), encode(FaultRequest(seq=0, action="kill", target="agent/2")),
                           congestion_control=BLOCK)
                agent0.put(keys.operator_heading(run), encode(FormationHeading(seq=0, alpha=3.0)),
                           congestion_control=BLOCK)
                agent0.put(keys.world_state(run), encode(WorldState(
                    seq=0, k=0, t=0.0, ids=(0,), poses=((9.0, 9.0, 0.0),), velocities=((0.0, 0.0, 0.0),),
                    alive=(True,), contacts_agent_agent=0, contacts_agent_obstacle=0, min_gap_m=1.0,
                    deadline_misses=0)), congestion_control=BLOCK)
                token = agent0.liveliness().declare_token(keys.alive(run, "agent", 3))  # not its token
                wait_tick(operator, run, 60)
                token.undeclare()
        out = _finish(proc)
    finally:
        other.remove()
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    calm = (tmp_path / "undisturbed" / "trajectories.csv").read_bytes()
    assert (tmp_path / "attacked" / "trajectories.csv").read_bytes() == calm
    calm_summary = json.loads((tmp_path / "undisturbed" / "summary.json").read_text())
    assert calm_summary["messages"]["refused_by_acl"] is None  # not asked for
    summary = json.loads((tmp_path / "attacked" / "summary.json").read_text())
    assert summary["interrupted"] is False and summary["agents"]["alive_at_end"] == 4
    assert summary["unplanned_deaths"] == [] and summary["bus"] == "closed"
    assert summary["ticks"] == 2000  # the forged stop never reached anyone
    assert summary["faults"] == []  # nor the forged fault request the orchestrator
    # exactly the two forgeries on agent 0's own key (another's id, a future tick): the one
    # on agent 1's key never got past the router
    assert summary["messages"]["rejected_by_process"]["world/0"] == 2
    # and the router counted each attempt it refused, by login, kind and key family
    refused = {(r["login"], r["kind"], r["flow"], r["key_family"]): r["count"]
               for r in summary["messages"]["refused_by_acl"]["rows"]}
    assert refused == {("agent-0", "put", "ingress", family): 1
                       for family in ("agent/*/status", "control/stop", "control/resume", "operator/fault",
                                      "operator/heading", "world/state")} | {
                      ("agent-0", "liveliness_token", "ingress", "alive/agent/*"): 1}
    assert summary["messages"]["refused_by_acl"]["total"] == 7
    assert b"access_control" not in out and b"authorized" not in out, out[-2000:]  # no trace on stdout
    assert processes_of_run(run) == []


def test_the_credentials_are_private_and_removed_at_the_end(tmp_path):
    proc, endpoint = _start(tmp_path, "private")
    state = tmp_path / "state"
    try:
        with open_client(endpoint, run="private", state=state) as operator:
            wait_tick(operator, "private", 5)
            listing = json.loads((state / "runs" / "private.json").read_text())
            folder = Path(listing["credentials"])
            assert folder.stat().st_mode & 0o777 == 0o700
            assert all(f.stat().st_mode & 0o777 == 0o600 for f in folder.iterdir())
            pid = listing["orchestrator_pid"]
            for where in (f"/proc/{pid}/cmdline", f"/proc/{pid}/environ"):
                text = Path(where).read_bytes()
                assert not any(p.encode() in text for p in _passwords(folder)), where
        _finish(proc)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    assert not folder.exists()


def _status(agent: int, k: int) -> bytes:
    """A well-formed status of ``agent`` for tick ``k`` driving hard to the corner."""
    return encode(Status(seq=0, k=k, t=k * 0.1, id=agent, cmd_kind="velocity", u=(5.0, 5.0), yield_until=-1,
                         offered_bytes=0, behavior="goto", mode="drive", waypoint=None, safe_region=(),
                         buffer_bytes=0, lag_m=0.0))


def _passwords(folder: Path) -> list[str]:
    return [f.read_text().strip() for f in folder.glob("*.password")]
