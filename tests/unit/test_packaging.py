"""Packaging: one top-level import name, ``commflock``, over the repository's folders."""

import tomllib
from pathlib import Path


ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("bus", "agents", "world", "radio", "orchestrator", "scenarios")


def _pyproject() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def test_every_package_folder_is_listed():
    """A folder with an ``__init__.py`` missing from ``packages`` would not be installed."""
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    found = {"commflock"} | {
        "commflock." + ".".join(init.parent.relative_to(ROOT).parts)
        for folder in FOLDERS for init in (ROOT / folder).rglob("__init__.py")}
    assert found == listed


def test_every_folder_maps_into_the_namespace():
    mapping = _pyproject()["tool"]["setuptools"]["package-dir"]
    assert mapping == {"commflock": "src/commflock", **{f"commflock.{f}": f for f in FOLDERS}}
