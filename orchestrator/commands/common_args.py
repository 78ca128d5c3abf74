"""Arguments and output helpers shared by several sub-commands."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from altraj.orchestrator.config import StudyConfig


def add_config_argument(parser: argparse.ArgumentParser) -> None:
    """``--config FILE`` or ``--scenario NAME`` (one of them; default the example ascent);
    read them with :func:`config_from_args`."""
    group = parser.add_mutually_exclusive_group()
    group.add_argument(
        "--config", metavar="FILE", help="study TOML file (default: the example ascent)"
    )
    group.add_argument(
        "--scenario", metavar="NAME", help="a shipped scenario (see `altraj scenarios`)"
    )


def config_from_args(args: argparse.Namespace) -> StudyConfig:
    """The study config named by ``--config`` or ``--scenario`` (the defaults if neither);
    ConfigError (one line) for a bad file, value or name."""
    from altraj.orchestrator.config import load_config
    from altraj.orchestrator.scenarios import load_scenario

    scenario = getattr(args, "scenario", None)
    return load_scenario(scenario) if scenario else load_config(getattr(args, "config", None))


def print_json(obj: dict[str, Any]) -> None:
    """One JSON object on stdout (and nothing else there)."""
    sys.stdout.write(json.dumps(obj, allow_nan=False) + "\n")
    sys.stdout.flush()
