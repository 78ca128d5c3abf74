"""The ``altraj`` command line: one entry point, one sub-command per job.

Each sub-command lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; heavy imports (Zenoh, scikit-learn, h5py) happen inside
``run`` so that ``altraj --help`` stays fast. A :class:`altraj.common.errors.UserError`
is printed as one line and exits with status 2, never as a traceback.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

from altraj.common.errors import UserError
from altraj.orchestrator.core.scipy_lean import defer_numpy_tools

# sub-command -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "run": (
        "altraj.orchestrator.commands.run",
        "local study: embedded router, orchestrator and N workers",
    ),
    "orchestrator": (
        "altraj.orchestrator.commands.serve",
        "serve a study to a pool of Zenoh workers",
    ),
    "worker": ("altraj.worker.service", "evaluate jobs of a study through an adapter"),
    "monitor": ("altraj.orchestrator.monitor", "watch a study's progress and status"),
    "reference": ("altraj.orchestrator.commands.reference", "direct RK45 with the exact model"),
    "study": ("altraj.orchestrator.commands.study", "one in-process active-learning study"),
    "report": ("altraj.orchestrator.commands.report", "figures and a summary page of a study"),
    "scenarios": (
        "altraj.orchestrator.commands.scenarios",
        "list the shipped benchmark scenarios (--scenario NAME)",
    ),
    "adapters": ("altraj.worker.adapters.listing", "list built-in and plugin adapters"),
    "adapter": ("altraj.orchestrator.commands.adapter_check", "check an adapter on one point"),
    "config": (
        "altraj.orchestrator.commands.config",
        "the study config: defaults as TOML, JSON schema, reference page",
    ),
    "bench": ("altraj.bench.cli", "benchmarks (model, decision, robustness, dispatch, speedup)"),
}


class VersionAction(argparse.Action):
    """``--version``: the version is looked up only when asked for (``altraj.__version__``
    imports ``importlib.metadata``, which every other start would pay)."""

    def __init__(self, option_strings: list[str], dest: str, **kwargs: object) -> None:
        super().__init__(option_strings, dest, nargs=0, help="show the version and exit")

    def __call__(self, parser: argparse.ArgumentParser, *_: object) -> None:
        import altraj

        print(f"altraj {altraj.__version__}")
        parser.exit()


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser. Given the ``argv`` it will parse, only the sub-command named there is
    imported (a worker should not pay for importing the benchmarks and the report at
    every start); without, every sub-command is complete."""
    parser = argparse.ArgumentParser(
        prog="altraj",
        description="Active-learning trajectory simulation of a hypersonic vehicle "
        "with an expensive aero-propulsive code.",
    )
    parser.add_argument("--version", action=VersionAction)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    words = [a for a in argv or () if not a.startswith("-")]
    selected = "*" if argv is None else (words[0] if words else None)
    add_subcommands(sub, COMMANDS, "_run", selected=selected)
    return parser


def add_subcommands(
    sub: argparse._SubParsersAction,
    table: dict[str, tuple[str, str]],
    run_attr: str,
    selected: str | None = "*",
) -> None:
    """One sub-parser per ``name -> (module, help)``; the module's ``run`` is stored in
    ``args.<run_attr>``. Only the ``selected`` one ("*": all) imports its module and
    gets its arguments; the others are listed by name and help text."""
    for name, (module_name, help_text) in table.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if selected in ("*", name):
            module = import_module(module_name)
            module.add_arguments(p)
            p.set_defaults(**{run_attr: module.run})


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    # The process is ours: numpy's tools scipy would import at its first import are
    # left to their first use (core/scipy_lean.py). Not done on importing the library,
    # whose user's process is theirs.
    defer_numpy_tools()
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except UserError as exc:
        print(f"altraj {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"altraj {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
