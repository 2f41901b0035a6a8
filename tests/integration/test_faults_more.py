"""More faults: an outside kill -9, a killed recorder, a restarted radio, leaks, a termed agent's last words."""

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib

import numpy as np
import psutil
import pytest

from commflock.bus import keys
from commflock.bus.log import read_log
from commflock.bus.messages import Link, ProcessStats, StopRecorder, decode_as
from commflock.bus.scenario import parse_scenario
from commflock.bus.session import free_loopback_endpoint
from common import open_client, processes_of_run, run, start_cli_run, wait_tick
from commflock.orchestrator.logs.inspect_log import inspect_log

pytestmark = pytest.mark.integration

HOLD = """
name = "{name}"
seed = 1
duration_s = {duration}
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[[groups]]
count = 4
behavior = "hold"
start = {{ kind = "grid", origin = [-1.0, -1.0], spacing_m = 1.0, columns = 2 }}
{extra}
"""


def test_outside_kill_minus_nine_is_detected(tmp_path):
    run_name = "outside-kill"
    proc, endpoint = start_cli_run(tmp_path, HOLD.format(name="outside", duration=8.0, extra=""), run_name)
    with open_client(endpoint, run=run_name, state=tmp_path / "state") as session:
        wait_tick(session, run_name, 10)
        victim = next(p for p in processes_of_run(run_name) if "commflock agent 2 " in " ".join(p.cmdline()))
        os.kill(victim.pid, signal.SIGKILL)  # as a person would, by pid from `ps`
    assert proc.wait(120) == 0, proc.stderr.read().decode()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    deaths = summary["unplanned_deaths"]
    assert [d["target"] for d in deaths] == ["agent/2"]
    # timed from the process's exit (as its parent reaped it), as a planned kill is from its signal
    assert math.isfinite(deaths[0]["detected_after_s"]) and 0.0 <= deaths[0]["detected_after_s"] < 1.0
    assert deaths[0]["detected_by"] == "lease" and deaths[0]["exitcode"] == -signal.SIGKILL
    assert summary["agents"]["alive_at_end"] == 3 and summary["ticks"] == 80
    assert processes_of_run(run_name) == []


def test_killed_recorder_leaves_a_readable_log(tmp_path):
    extra = '[[faults]]\naction = "kill"\ntarget = "recorder"\nat_tick = 40\n'
    scenario_text = HOLD.format(name="recorder-kill", duration=8.0, extra=extra).replace(
        "duration_s = 8.0", "duration_s = 8.0\nmode = \"realtime\"")
    run_name = "recorder-kill"
    proc, endpoint = start_cli_run(tmp_path, scenario_text, run_name)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err.decode()
    assert "log.mcap is truncated" in err.decode()  # the closing lines say the log lost its end
    out = tmp_path / "out"
    info = inspect_log(out / "log.mcap")
    assert info["truncated"]
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    kill = next(e for e in events if e["kind"] == "fault" and e["target"] == "recorder/0")
    last_logged = max(r.log_time_ns for r in read_log(out / "log.mcap").records)
    # At most the last second before the kill is lost (the writer flushes every 0.5 s).
    assert kill["wall_ns"] - last_logged < 1.0e9
    proc2 = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "inspect", str(out / "log.mcap")],
                           capture_output=True, text=True)
    assert proc2.returncode == 0 and "TRUNCATED" in proc2.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["log"]["truncated"] is True
    assert any(f["target"] == "recorder/0" for f in summary["faults"])


def test_restarted_radio_serves_the_same_field(tmp_path):
    scenario = parse_scenario({
        "name": "radio-restart", "seed": 4, "duration_s": 6.0, "mode": "realtime",
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
        "radio": {"environment": "lab", "base_stations": [{"position": [4.0, 4.0]}]},
        "groups": [{"count": 3, "behavior": "hold", "start": {"kind": "line", "origin": [-1.0, 0.0],
                                                              "spacing_m": 1.0}}],
        "faults": [{"action": "kill", "target": "radio", "at_tick": 15}],
    }, source="test:radio-restart")
    result = run(scenario, tmp_path)
    assert result.summary["agents"]["alive_at_end"] == 3 and result.summary["ticks"] == 60
    fault = result.summary["faults"][0]
    assert fault["back_after_s"] is not None
    log = read_log(tmp_path / "log.mcap")
    for agent in range(3):
        links = {decode_as(r.payload, Link).k: decode_as(r.payload, Link)
                 for r in log.iter_messages(keys.link(result.run, agent))}
        assert 16 not in links  # no link while the radio was down (real time: ticks go on)
        before, after = links[5], links[max(links)]
        assert max(links) > 40
        assert before.snr_db == after.snr_db  # a static field, the same seed: the same value


def test_kill_restart_cycles_leave_the_router_flat(tmp_path):
    cycles = 60
    faults = [{"action": "restart", "target": "agent/0", "at_tick": 5 + 2 * i} for i in range(cycles)]
    scenario = parse_scenario({
        "name": "cycles", "seed": 1, "duration_s": (10 + 2 * cycles) * 0.1,
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
        "groups": [{"count": 2, "behavior": "hold", "start": {"kind": "line", "origin": [0.0, 0.0]}}],
        "faults": faults,
    }, source="test:cycles")
    shm_before = set(os.listdir("/dev/shm"))
    me = psutil.Process()
    result = run(scenario, tmp_path)
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    samples = [(e["detail"]["router_fds"], e["detail"]["router_rss_mb"]) for e in events
               if e["kind"] == "fault" and "router_fds" in e["detail"]]
    assert len(samples) == cycles
    early, late = samples[10], samples[-1]
    assert late[0] <= early[0] + 2, f"router file descriptors grew: {early[0]} -> {late[0]}"
    assert late[1] - early[1] < 20.0, f"router memory grew: {early[1]:.1f} -> {late[1]:.1f} MB"
    assert set(os.listdir("/dev/shm")) - shm_before == set()
    restarts = [f for f in result.summary["faults"] if f["action"] == "restart"]
    assert len(restarts) == cycles and all(f["back_after_s"] is not None for f in restarts)
    assert me.num_fds() < 1000


def test_radio_queryable_and_base_totals(tmp_path, monkeypatch):
    monkeypatch.setenv("COMMFLOCK_STATE_DIR", str(tmp_path / "state"))  # where the run lists its logins
    import msgpack

    scenario = parse_scenario({
        "name": "radio-query", "seed": 4, "duration_s": 40.0, "mode": "realtime",
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
        "radio": {"environment": "lab", "base_stations": [{"position": [4.0, 4.0]}]},
        "groups": [{"count": 1, "behavior": "track", "vehicle": "unicycle", "radius_m": 0.1, "v_max": 1.5,
                    "params": {"policy": "never-stop", "rate_bps": 4000.0, "omega_amp": 0.5},
                    "start": {"kind": "explicit", "positions": [[-4.0, -4.0]]}}],
    }, source="test:radio-query")
    run_name = "radio-query"
    endpoint = free_loopback_endpoint()
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    answers = []

    def ask():
        with open_client(endpoint, run=run_name, state=tmp_path / "state") as session:
            wait_tick(session, run_name, 5)
            replies = session.get(keys.radio_rssi(run_name), payload=msgpack.packb({"points": [[0.0, 0.0], [1.0, 1.0]]}))
            for reply in replies:
                answers.append(msgpack.unpackb(reply.ok.payload.to_bytes()))
            bad = session.get(keys.radio_rssi(run_name), payload=b"\xc1garbage")
            for reply in bad:
                answers.append(msgpack.unpackb(reply.ok.payload.to_bytes()))
    asker = threading.Thread(target=ask)
    asker.start()
    # The tracking agent is killed at 3 s: what its buffer held is lost, and counted.
    scenario = scenario.with_overrides(duration_s=8.0)
    faults_scenario = parse_scenario({**_as_table(scenario), "faults": [{"action": "kill", "target": "agent/0",
                                                                         "at_s": 3.0}]}, source="test")
    result = run_scenario(faults_scenario, RunOptions(out_dir=tmp_path, quiet=True, listen=(endpoint,),
                                                      run_name=run_name))
    asker.join(30)
    assert len(answers) == 2
    assert len(answers[0]["power_dbm"]) == 2 and all(-120 < p < 0 for p in answers[0]["power_dbm"])
    assert "error" in answers[1]
    totals = result.summary["radio"]["base_received_bytes"]
    assert int(totals["0"]) > 0
    kill = result.summary["faults"][0]
    assert kill["buffer_lost_bytes"] >= 0
    # In real time the kill lands when the orchestrator sees the clock pass 3 s: use its tick.
    generated = 4000 / 8 * (kill["tick"] + 1) * scenario.dt_s
    assert int(totals["0"]) + kill["buffer_lost_bytes"] == pytest.approx(generated, rel=0.1)


def _as_table(scenario):
    d = scenario.to_dict()
    return {
        "name": d["name"], "seed": d["seed"], "duration_s": d["duration_s"], "dt_s": d["dt_s"], "mode": d["mode"],
        "world": {"bounds": list(d["world"]["bounds"])},
        "radio": {"environment": d["radio"]["environment"],
                  "base_stations": [{"position": list(b["position"])} for b in d["radio"]["base_stations"]]},
        "groups": [{"count": g["count"], "behavior": g["behavior"], "vehicle": g["vehicle"],
                    "radius_m": g["radius_m"], "v_max": g["v_max"], "params": g["params"],
                    "start": {"kind": "explicit", "positions": [list(p) for p in g["start"]["positions"]]}}
                   for g in d["groups"]],
    }


def test_the_log_ends_with_the_last_words_of_every_instance(tmp_path):
    """A termed and restarted agent leaves the stats of both instances, a killed one none; the
    log ends once the stop's named stats are in, and nothing is lost."""
    extra = "".join(f'[[faults]]\naction = "{a}"\ntarget = "{t}"\nat_tick = {k}\n'
                    for a, t, k in (("term", "agent/1", 10), ("restart", "agent/1", 20), ("kill", "agent/2", 30)))
    scenario = parse_scenario(tomllib.loads(HOLD.format(name="last-words", duration=5.0, extra=extra)), source="test")
    result = run(scenario, tmp_path)
    assert result.summary["ended"]["reason"] == "completed"
    assert result.summary["messages"]["lost_in_transport"] == 0
    assert result.summary["messages"]["lost_in_recorder"] == 0
    log = read_log(tmp_path / "log.mcap")
    stats = [(rec.key.split("/stats/")[1], decode_as(rec.payload, ProcessStats).pid)
             for rec in log.iter_messages("commflock/*/stats/**")]
    (stop,) = [decode_as(rec.payload, StopRecorder) for rec in log.iter_messages("commflock/*/control/stop-recorder")]
    due = sorted(stop.stats_due)
    assert [name for name, _ in due] == ["agent/0", "agent/1", "agent/3", "world/0"]
    assert set(due) <= set(stats)
    pids_of_1 = [pid for name, pid in stats if name == "agent/1"]
    assert len(pids_of_1) == 2 and len(set(pids_of_1)) == 2  # the termed instance's words, then its successor's
    assert dict(due)["agent/1"] == pids_of_1[-1]
    assert not [name for name, _ in stats if name == "agent/2"]  # SIGKILL: no last words
