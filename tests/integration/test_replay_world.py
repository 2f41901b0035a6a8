"""replay --check re-executes the world and the radio of a real run: a clean log passes; a
tampered world state names the world and its tick, a tampered link the radio."""

from __future__ import annotations

import subprocess
import sys

import pytest
from msgspec.structs import replace

from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import BaseReceived, Link, WorldState, decode_as, encode
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.replay import check_log
from common import run

pytestmark = pytest.mark.integration

TAMPERED_TICK = 25  # after the world's restart at tick 10


@pytest.fixture(scope="module")
def restarted_run(tmp_path_factory):
    """Six goto agents with a radio; the world is killed at tick 10 and restarted from its state."""
    scenario = parse_scenario({
        "name": "rewound", "seed": 5, "duration_s": 3.0, "dt_s": 0.1, "deadline_s": 1.0,
        "world": {"bounds": [-6.0, -6.0, 6.0, 6.0]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "radio": {"environment": "lab", "base_stations": [{"position": [0.0, 0.0]}]},
        "groups": [{"count": 6, "behavior": "goto", "v_max": 0.3, "radius_m": 0.2,
                    "start": {"kind": "grid", "origin": [-3.0, -3.0], "spacing_m": 1.0, "columns": 3}}],
        "faults": [{"action": "kill", "target": "world", "at_tick": 10}],
    }, source="test:rewound")
    out = tmp_path_factory.mktemp("rewound")
    run(scenario, out)
    return out / "log.mcap"


def _tampered(log_path, out_path, suffix, change):
    """A copy of the log with the first message on a key ending in ``suffix`` that ``change`` alters."""
    log = read_log(log_path)
    done = False
    with LogWriter(out_path, metadata=log.metadata) as out:
        for rec in log.records:
            payload = rec.payload
            if not done and rec.key.endswith(suffix):
                altered = change(payload)
                if altered is not None:
                    payload, done = altered, True
            out.write(rec.key, payload, log_time_ns=rec.log_time_ns, publish_time_ns=rec.publish_time_ns,
                      sequence=rec.sequence)
    assert done
    return out_path


def _cli(log_path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "replay", str(log_path), "--check"],
                          capture_output=True, text=True)


def test_a_clean_log_with_a_restarted_world_passes(restarted_run):
    report = check_log(restarted_run)
    assert report.ok, report.mismatches
    assert report.world_incarnations == 2 and report.radio_incarnations == 1
    assert report.world_ticks >= 31 and report.radio_ticks >= 31 and not report.skipped
    proc = _cli(restarted_run)
    assert proc.returncode == 0 and "2 process(es)" in proc.stdout


def test_the_radios_links_are_logged_before_its_totals_of_the_tick(restarted_run):
    """The recorder keeps a publisher's order across keys: the radio puts an answer's links,
    then its radio/base (what replay --check pairs them by), so the next radio/base after a
    link is of the link's tick."""
    next_base, links = None, 0
    for rec in reversed(read_log(restarted_run).records):
        if rec.key.endswith("/radio/base"):
            next_base = decode_as(rec.payload, BaseReceived).k
        elif rec.key.endswith("/link") and next_base is not None:
            link = decode_as(rec.payload, Link)
            assert link.k == next_base, (rec.key, link.k, next_base)
            links += 1
    assert links >= 6 * 30


def test_a_moved_body_in_one_world_state_is_caught(restarted_run, tmp_path):
    def change(payload):
        state = decode_as(payload, WorldState)
        if state.k != TAMPERED_TICK:
            return None
        poses = list(state.poses)
        poses[2] = (poses[2][0] + 1e-9, poses[2][1], poses[2][2])
        return encode(replace(state, poses=tuple(poses)))

    tampered = _tampered(restarted_run, tmp_path / "log.mcap", "/world/state", change)
    report = check_log(tampered)
    world = [m for m in report.mismatches if m.role == "world"]
    assert [(m.k, m.what) for m in world] == [(TAMPERED_TICK, "world/state poses[2][0]")]
    assert not [m for m in report.mismatches if m.role == "agent"]  # the agents read senses, not states
    proc = _cli(tampered)
    assert proc.returncode == 1
    assert f"world 0: first mismatch at tick {TAMPERED_TICK} in world/state poses[2][0]" in proc.stdout


def test_a_changed_link_is_caught(restarted_run, tmp_path):
    def change(payload):
        link = decode_as(payload, Link)
        return encode(replace(link, snr_db=link.snr_db + 1e-9)) if link.k == TAMPERED_TICK else None

    tampered = _tampered(restarted_run, tmp_path / "log.mcap", "/agent/4/link", change)
    report = check_log(tampered)
    assert [(m.role, m.k, m.what) for m in report.mismatches] == [("radio", TAMPERED_TICK, "link of agent 4 snr_db")]
    proc = _cli(tampered)
    assert proc.returncode == 1 and f"radio 0: first mismatch at tick {TAMPERED_TICK} in link of agent 4" in proc.stdout
