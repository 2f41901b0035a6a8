"""The scenario commands in a real interpreter: a bad file or name is one line, no traceback."""

import subprocess
import sys


VALID = """
name = "ok"
duration_s = 2.0
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[goal]
position = [4.0, 4.0]
[[groups]]
count = 3
behavior = "goto"
start = { kind = "line", origin = [-2.0, 0.0], spacing_m = 1.0 }
"""


def test_cli_reports_error_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(VALID.replace("count = 3", "count = -2"))
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "validate", str(path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert "groups[0].count" in proc.stderr and "Traceback" not in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "run", "no-such-scenario"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "built-in" in proc.stderr and "Traceback" not in proc.stderr
