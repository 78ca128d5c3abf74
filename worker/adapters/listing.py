"""``altraj adapters``: list the adapters a worker can load, built-in and plugin.

A plugin is any installed distribution with an entry point in the group
``altraj.adapters`` (see docs/adapters.md); a built-in of the same name wins.
"""

from __future__ import annotations

import argparse

from altraj.worker.adapters.registry import available_adapters


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """No options: the command only lists."""
    parser.epilog = (
        "Plugins are installed packages with an entry point in the group 'altraj.adapters'."
    )


def run(args: argparse.Namespace) -> int:
    """Print one line per adapter: its name and where it comes from."""
    found = available_adapters()
    width = max(len(name) for name in found)
    for name in sorted(found, key=lambda n: (found[n] != "builtin", n)):
        origin = found[name]
        print(f"{name:<{width}}  {'builtin' if origin == 'builtin' else f'plugin ({origin})'}")
    return 0


# The names the issue asked for; the CLI (orchestrator/cli.py) uses add_arguments/run.
add_adapters_arguments = add_arguments
adapters_command = run
