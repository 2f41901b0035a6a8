"""Logs holding retired message types (uplink, yield, control) still read: skipped, counted by type."""

import json
import shutil
from pathlib import Path

import msgpack

from commflock.bus.log import LogWriter
from commflock.bus.messages import RETIRED_TYPES, Clock, encode
from commflock.orchestrator.logs.inspect_log import format_inspection, inspect_log
from commflock.orchestrator.logs.summary import rebuild_outputs

#: recorded by commflock at e86abbd (tests/data/README.md): 21 uplink messages, 2 string controls
OLD_LOG = Path(__file__).resolve().parents[1] / "data" / "track-e86abbd.mcap"


def test_an_old_log_inspects_with_its_retired_messages_counted_by_type():
    info = inspect_log(OLD_LOG)
    assert info["retired"] == {"control": 2, "uplink": 21}
    assert info["rejected"] == 0 and info["ticks"] == 21 and info["agents"] == 1
    assert "retired:    control 2, uplink 21" in format_inspection(info)


def test_an_old_log_summarizes_without_counting_retired_messages_as_rejected(tmp_path):
    log = tmp_path / "log.mcap"
    shutil.copyfile(OLD_LOG, log)
    rebuild_outputs(log)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["messages"]["rejected"] == 0
    assert summary["messages"]["by_key_family"]["agent/*/uplink"] == 21  # the keys are still listed
    assert (tmp_path / "trajectories.csv").read_text().count("\n") > 20


def test_every_retired_tag_is_told_from_a_malformed_payload(tmp_path):
    """A log of the project's own writer with one payload of each retired type and one garbage."""
    path = tmp_path / "log.mcap"
    retired = {
        "commflock/r/agent/0/uplink": {"_t": "uplink", "_v": 1, "seq": 0, "k": 1, "id": 0, "offered_bytes": 50},
        "commflock/r/agent/0/yield": {"_t": "yield", "_v": 1, "seq": 0, "k": 1, "id": 0, "until_k": 4},
        "commflock/r/control": {"_t": "control", "_v": 1, "seq": 0, "command": "stop"},
    }
    with LogWriter(path, flush_every_s=0.0) as log:
        log.write("commflock/r/clock", encode(Clock(seq=0, k=1, t=0.1, dt=0.1)), log_time_ns=1, publish_time_ns=1)
        for key, raw in retired.items():
            log.write(key, msgpack.packb(raw), log_time_ns=2, publish_time_ns=1)
        log.write("commflock/r/agent/0/status", b"\x80", log_time_ns=3, publish_time_ns=1)
    info = inspect_log(path)
    assert info["retired"] == {tag: 1 for tag in sorted(RETIRED_TYPES)}
    assert info["rejected"] == 1  # the garbage, and only it
