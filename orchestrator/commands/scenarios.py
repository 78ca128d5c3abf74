"""``altraj scenarios``: the benchmark scenarios shipped with altraj (``--scenario NAME``)."""

from __future__ import annotations

import argparse
from dataclasses import asdict

from altraj.orchestrator.commands.common_args import print_json


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def run(args: argparse.Namespace) -> int:
    from altraj.orchestrator.scenarios import list_scenarios

    entries = list_scenarios()
    if args.json:
        print_json({"scenarios": [asdict(e) for e in entries]})
        return 0
    width = max(len(e.name) for e in entries)
    print(f"{'name':<{width}}  {'duration':>8}  description")
    for e in entries:
        print(f"{e.name:<{width}}  {e.duration_s:>6.0f} s  {e.description}")
    print("select one with --scenario NAME (or give a TOML file with --config FILE)")
    return 0
