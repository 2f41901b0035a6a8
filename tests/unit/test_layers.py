"""The dependency rule of docs/architecture.md, as pyproject.toml's import-linter contract.

import-linter reads the package from where Python finds it, and an editable install maps
``commflock.bus`` and its siblings to folders outside ``src/commflock``, where a walk of the
package does not see them. So the checks run on a copy of the sources laid out as the
installed package (pyproject.toml's package-dir), the same for an editable install and a
wheel. This file's two tests are the only unit tests that start a process (``lint-imports``).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def staged_package(folder: Path) -> Path:
    """``folder`` holding ``commflock/`` as installed (its .py files) and pyproject.toml."""
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    only_sources = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "*.toml", "*.npy")
    # "commflock" comes first in the table, so the subpackages land inside it
    for package, source in config["tool"]["setuptools"]["package-dir"].items():
        shutil.copytree(ROOT / source, folder.joinpath(*package.split(".")), ignore=only_sources,
                        dirs_exist_ok=True)
    shutil.copy(ROOT / "pyproject.toml", folder)
    return folder


def lint_imports(folder: Path) -> subprocess.CompletedProcess:
    """``lint-imports`` with ``folder``'s pyproject.toml, finding ``folder``'s copy first."""
    program = shutil.which("lint-imports", path=str(Path(sys.executable).parent)) or shutil.which("lint-imports")
    assert program, "lint-imports is not installed: pip install -e '.[test]'"
    path = os.pathsep.join(p for p in (str(folder), os.environ.get("PYTHONPATH")) if p)
    return subprocess.run([program, "--no-cache"], cwd=folder, env={**os.environ, "PYTHONPATH": path},
                          capture_output=True, text=True, timeout=120)


def test_the_sources_keep_the_layers(tmp_path):
    done = lint_imports(staged_package(tmp_path))
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-2000:]
    assert "1 kept, 0 broken" in done.stdout


def test_an_import_up_the_layers_or_across_them_breaks_the_contract(tmp_path):
    staged = staged_package(tmp_path)
    (staged / "commflock" / "bus" / "layer_probe.py").write_text("import commflock.orchestrator.cli\n")
    (staged / "commflock" / "agents" / "layer_probe.py").write_text("import commflock.world.physics\n")
    done = lint_imports(staged)
    assert done.returncode == 1, done.stdout[-3000:] + done.stderr[-2000:]
    assert "commflock.bus.layer_probe -> commflock.orchestrator.cli" in done.stdout
    assert "commflock.agents.layer_probe -> commflock.world.physics" in done.stdout
