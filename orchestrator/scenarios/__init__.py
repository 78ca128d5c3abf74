"""Benchmark scenarios shipped with altraj: one TOML study config per file in this package.

Each file is a complete ``--config`` file whose ``[scenario]`` table names and describes
it; ``altraj scenarios`` lists them and ``--scenario NAME`` loads one
(:func:`load_scenario`). A copy of a file is the starting point of a new scenario.
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass
from importlib import resources

from altraj.orchestrator.config import ConfigError, StudyConfig, parse_config

SUFFIX = ".toml"


@dataclass(frozen=True)
class ScenarioEntry:
    """A shipped scenario: its name, one-line description and flight duration [s]."""

    name: str
    description: str
    duration_s: float


def _files() -> dict[str, str]:
    """name -> TOML text of every shipped scenario."""
    root = resources.files(__name__)
    return {
        f.name.removesuffix(SUFFIX): f.read_text(encoding="utf-8")
        for f in root.iterdir()
        if f.name.endswith(SUFFIX)
    }


def scenario_names() -> list[str]:
    return sorted(_files())


def load_scenario(name: str) -> StudyConfig:
    """The study config of a shipped scenario; ConfigError (one line) for an unknown name."""
    files = _files()
    if name not in files:
        raise ConfigError(f"--scenario: unknown scenario {name!r}; shipped: {sorted(files)}")
    config = parse_config(tomllib.loads(files[name]), f"scenario {name}")
    if config.scenario.name != name:
        raise ConfigError(f"scenario {name}: its [scenario] name is {config.scenario.name!r}")
    return config


def list_scenarios() -> list[ScenarioEntry]:
    """Every shipped scenario, by name."""
    out = []
    for name in scenario_names():
        config = load_scenario(name)
        out.append(ScenarioEntry(name, config.scenario.description, config.integrator.t_final_s))
    return out
