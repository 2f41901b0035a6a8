"""Finding scenarios: a path to a TOML file, or the name of a built-in one."""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path

from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import Scenario, parse_scenario, read_scenario_table

__all__ = ["DEFAULT_SCENARIO", "builtin_names", "builtin_descriptions", "resolve_scenario", "scenario_table"]

DEFAULT_SCENARIO = "fig4.7"


def _builtin_dir():
    return resources.files("commflock.scenarios")


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (the TOML files shipped in the package)."""
    return sorted(p.name[: -len(".toml")] for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def builtin_descriptions() -> dict[str, str]:
    out = {}
    for name in builtin_names():
        data = tomllib.loads((_builtin_dir() / f"{name}.toml").read_text())
        out[name] = str(data.get("description", ""))
    return out


def resolve_scenario(spec: str | None) -> Scenario:
    """Load ``spec``: an existing file path, else a built-in name; None is the default.

    Raises
    ------
    ScenarioError
        If it is neither, or the file is invalid.
    """
    data, source = scenario_table(spec)
    return parse_scenario(data, source=source)


def scenario_table(spec: str | None) -> tuple[dict, str]:
    """The unvalidated TOML table of ``spec`` (as :func:`resolve_scenario` finds it) and its
    source name, for callers that change fields before :func:`commflock.bus.scenario.parse_scenario`.

    Raises
    ------
    ScenarioError
        If ``spec`` is neither a file nor a built-in name, or the file is not TOML.
    """
    spec = spec or DEFAULT_SCENARIO
    path = Path(spec)
    if path.suffix == ".toml" or path.exists():
        if not path.exists():
            raise ScenarioError(spec, "<file>", "no such file")
        return read_scenario_table(path), str(path)
    if spec in builtin_names():
        resource = _builtin_dir() / f"{spec}.toml"
        return tomllib.loads(resource.read_text()), f"built-in:{spec}"
    raise ScenarioError(spec, "<name>", f"not a file and not a built-in scenario; built-ins: {', '.join(builtin_names())}")
