"""The scenario commands in a real interpreter: a bad file or name is one line, no traceback."""

import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

from common import VALID_SCENARIO as VALID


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


def test_every_shipped_scenario_validates_and_run_checks_the_same(tmp_path):
    from commflock.orchestrator.scenarios import builtin_names

    def validate(name: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "commflock", "validate", name], capture_output=True, text=True)

    # two at a time, one per core; the behaviors' caches are the user's, as a run's are
    names = builtin_names()
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = dict(zip(names, pool.map(validate, names)))
    for name, proc in done.items():
        assert proc.returncode == 0 and ": ok — scenario" in proc.stdout, f"{name}: {proc.stderr}"
    # run refuses what validate refuses, before it starts anything
    path = tmp_path / "walled.toml"
    path.write_text(VALID + "".join(
        f"[[world.obstacles]]\npolygon = {box}\n" for box in (
            "[[3.0, 3.0], [5.0, 3.0], [5.0, 3.5], [3.0, 3.5]]", "[[3.0, 3.5], [3.5, 3.5], [3.5, 5.0], [3.0, 5.0]]")))
    for words in (["validate", str(path)], ["run", str(path), "--quiet", "--out", str(tmp_path / "out")]):
        proc = subprocess.run([sys.executable, "-m", "commflock", *words], capture_output=True, text=True)
        assert proc.returncode == 2 and "field 'goal.position'" in proc.stderr and "wall it off" in proc.stderr, proc.stderr
    assert not (tmp_path / "out").exists()
