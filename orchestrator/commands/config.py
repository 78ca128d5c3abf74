"""``altraj config``: the study config's defaults, schema and reference page.

``--defaults`` prints a commented TOML of every field (loads back to the defaults),
``--schema`` the JSON schema, ``--markdown`` docs/config.md; ``--check FILE`` validates
a config file (one line naming a wrong field, status 2).
"""

from __future__ import annotations

import argparse
import sys


def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--defaults", action="store_true", help="commented TOML of every field and its default"
    )
    what.add_argument("--schema", action="store_true", help="JSON schema of the config")
    what.add_argument("--markdown", action="store_true", help="the reference page docs/config.md")
    what.add_argument("--check", metavar="FILE", help="validate FILE; print 'FILE: ok'")


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator import config_doc

    if args.check:
        from altraj.orchestrator.config import load_config

        load_config(args.check)  # a wrong value raises ConfigError: one line, status 2
        print(f"{args.check}: ok")
        return 0
    if args.defaults:
        text = config_doc.defaults_toml()
    elif args.schema:
        text = config_doc.config_schema()
    else:
        text = config_doc.config_markdown()
    sys.stdout.write(text)
    return 0
