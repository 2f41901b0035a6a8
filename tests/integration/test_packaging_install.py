"""The package installed for real: a wheel holds only commflock, with its kernels compiled.

The wheel is built once from the checkout (its build compiles the flocking kernels into
numba's cache, setup.py) and installed with pip into a folder of its own.
"""

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("bus", "agents", "world", "radio", "orchestrator", "scenarios")
CACHE = "commflock/agents/flocking/__pycache__/"

# In the child, over the installed folder: import the kernels (which warms them up) and
# report where they came from and numba's cache statistics per public kernel.
PROBE = r"""
import json
from commflock.agents.flocking import kernels as k
print(json.dumps({
    "file": k.__file__,
    "hits": {f.__name__: sum(f.stats.cache_hits.values()) for f in k._PUBLIC},
    "misses": {f.__name__: sum(f.stats.cache_misses.values()) for f in k._PUBLIC},
}))
"""


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(out), str(ROOT)],
                   check=True, capture_output=True, timeout=900)
    built, = out.glob("commflock-*.whl")
    return built


@pytest.mark.integration
def test_the_wheel_installs_only_commflock(wheel):
    with zipfile.ZipFile(wheel) as archive:
        names = archive.namelist()
    tops = {name.split("/")[0] for name in names}
    assert tops == {"commflock", next(t for t in tops if t.endswith(".dist-info"))}
    assert "commflock/agents/process.py" in names
    assert "commflock/scenarios/fig4.7.toml" in names


@pytest.mark.integration
def test_an_install_of_the_wheel_loads_every_kernel_from_the_cache_it_carries(wheel, tmp_path):
    with zipfile.ZipFile(wheel) as archive:
        cached = [n[len(CACHE):] for n in archive.namelist() if n.startswith(CACHE)]
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "-q", "--target",
                    str(target), str(wheel)], check=True, capture_output=True, timeout=300)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["PYTHONPATH"] = str(target)
    done = subprocess.run([sys.executable, "-c", PROBE], cwd="/", env=env, capture_output=True, text=True,
                          timeout=600, check=True)
    report = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(report["file"]).is_relative_to(target)
    for name in report["hits"]:
        assert any(n.startswith(f"kernels.{name}-") and n.endswith(".nbi") for n in cached), name
    # the importer compiled nothing: every public kernel came from the wheel's cache
    assert all(n >= 1 for n in report["hits"].values()), report["hits"]
    assert not any(report["misses"].values()), report["misses"]
    assert all(n.startswith("kernels.") and n.endswith((".nbi", ".nbc")) for n in cached), cached


def test_old_top_level_names_do_not_import():
    """Run outside the checkout, where only the installed distribution is on the path."""
    code = ("import importlib.util, sys; "
            f"sys.exit(sum(importlib.util.find_spec(n) is not None for n in {FOLDERS!r}))")
    assert subprocess.run([sys.executable, "-c", code], cwd="/", timeout=60).returncode == 0
    code = "import commflock.agents.process, commflock.orchestrator.cli"
    assert subprocess.run([sys.executable, "-c", code], cwd="/", timeout=60).returncode == 0
