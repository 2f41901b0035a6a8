"""An old log with retired message types (uplink, string control) still replays and renders.

The log (tests/data/README.md) was recorded by commflock at e86abbd; ``replay --check``
re-executes its agent, world and radio from it and must find nothing missing where the
retired messages were.
"""

import subprocess
import sys
from pathlib import Path

import pytest

from commflock.orchestrator.logs.replay import check_log

pytestmark = pytest.mark.integration

OLD_LOG = Path(__file__).resolve().parents[1] / "data" / "track-e86abbd.mcap"


def test_an_old_log_replays_bit_for_bit():
    report = check_log(OLD_LOG)
    assert report.ok and report.mismatches == [] and report.skipped == []
    assert (report.steps, report.world_ticks, report.radio_ticks) == (21, 21, 21)


def test_an_old_log_renders_and_checks_from_the_cli(tmp_path):
    out = tmp_path / "old.png"
    drawn = subprocess.run([sys.executable, "-m", "commflock", "render", str(OLD_LOG), "--out", str(out)],
                           capture_output=True, text=True, timeout=300)
    assert drawn.returncode == 0, drawn.stderr
    assert out.stat().st_size > 0
    checked = subprocess.run([sys.executable, "-m", "commflock", "replay", str(OLD_LOG), "--check"],
                             capture_output=True, text=True, timeout=300)
    assert checked.returncode == 0, checked.stderr
    assert "replay check ok" in checked.stdout
