import importlib
import os
import sys
import tomllib
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))
os.environ.setdefault("MPLBACKEND", "Agg")

ROOT = Path(__file__).resolve().parents[1]


class PackageDoctests:
    """Doctests import each module by its ``commflock.*`` name.

    Left to itself, ``--doctest-modules`` imports ``bus/keys.py`` as ``bus.keys``: a second
    copy of a module the tests import as ``commflock.bus.keys``, whose import-time
    registrations (reproductions, behaviors) would then happen twice.
    """

    def __init__(self, package_dirs: dict[str, str]) -> None:
        # longest folder first, so that src/commflock is not read as a folder of ``src``
        self.folders = sorted(((ROOT / folder, package) for package, folder in package_dirs.items()),
                              key=lambda item: -len(item[0].parts))

    def module_name(self, path: Path) -> str | None:
        for folder, package in self.folders:
            if folder in path.parents:
                parts = path.relative_to(folder).with_suffix("").parts
                if parts[-1] == "__init__":
                    parts = parts[:-1]
                return ".".join((package, *parts))
        return None

    def pytest_collectstart(self, collector: pytest.Collector) -> None:
        # In the package folders the only modules collected are the doctest ones
        # (python_files is test_*.py).
        if isinstance(collector, pytest.Module) and (name := self.module_name(collector.path)):
            collector.obj = importlib.import_module(name)


def pytest_configure(config: pytest.Config) -> None:
    # A plugin, not a hook here: a conftest's collection hooks see only its own folder.
    package_dirs = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-dir"]
    config.pluginmanager.register(PackageDoctests(package_dirs), "commflock-package-doctests")
