"""The session lease from the command line: a bad $COMMFLOCK_LEASE_MS is one line, no traceback."""

import os
import subprocess
import sys


def test_the_cli_refuses_a_bad_lease_without_a_traceback(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "run", "hold", "--out", str(tmp_path), "--quiet"],
                          capture_output=True, text=True, env={**os.environ, "COMMFLOCK_LEASE_MS": "x"},
                          timeout=120)
    assert proc.returncode == 2
    assert "COMMFLOCK_LEASE_MS='x': expected a whole number of milliseconds" in proc.stderr
    assert "Traceback" not in proc.stderr
