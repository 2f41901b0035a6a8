"""The package installed for real: a wheel holds only commflock; the old top-level names are gone."""

import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("bus", "agents", "world", "radio", "orchestrator", "scenarios")


@pytest.mark.integration
def test_the_wheel_installs_only_commflock(tmp_path):
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
                    "-w", str(tmp_path), str(ROOT)], check=True, capture_output=True, timeout=300)
    wheel, = tmp_path.glob("commflock-*.whl")
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    tops = {name.split("/")[0] for name in names}
    assert tops == {"commflock", next(t for t in tops if t.endswith(".dist-info"))}
    assert "commflock/agents/process.py" in names
    assert "commflock/scenarios/fig4.7.toml" in names


def test_old_top_level_names_do_not_import():
    """Run outside the checkout, where only the installed distribution is on the path."""
    code = ("import importlib.util, sys; "
            f"sys.exit(sum(importlib.util.find_spec(n) is not None for n in {FOLDERS!r}))")
    assert subprocess.run([sys.executable, "-c", code], cwd="/", timeout=60).returncode == 0
    code = "import commflock.agents.process, commflock.orchestrator.cli"
    assert subprocess.run([sys.executable, "-c", code], cwd="/", timeout=60).returncode == 0
