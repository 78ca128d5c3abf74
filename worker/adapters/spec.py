"""Which adapter, with which options: ``--adapter NAME [--adapter-config FILE]``.

Shared by every command that evaluates the exact model (``altraj worker``,
``study``, ``reference``, ``run``, ``orchestrator`` and ``adapter check``), so that
all of them build the adapter, and name it, the same way.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from altraj.common.errors import UserError
from altraj.common.toml_files import read_toml
from altraj.worker.adapters.base import Adapter
from altraj.worker.adapters.registry import UnknownAdapterError, adapter_identity, load_adapter


class AdapterLoadError(UserError):
    """The adapter named on the command line cannot be built."""


@dataclass(frozen=True)
class AdapterSpec:
    """An adapter's name, its options (the ``[adapter]`` table) and ``base_dir``, the
    directory relative paths in them are taken from."""

    name: str = "representative"
    options: dict[str, Any] = field(default_factory=dict)
    base_dir: Path = field(default_factory=Path.cwd)

    @property
    def identity(self) -> str:
        """``"<name> <version> <config hash>"`` (registry.adapter_identity)."""
        return adapter_identity(self.name, self.options)

    def build(self, **context: Any) -> Adapter:
        """The adapter, its factory given the context it declares (``base_dir`` is
        this spec's unless the caller gives one)."""
        context.setdefault("base_dir", self.base_dir)
        try:
            return load_adapter(self.name, self.options, **context)
        except UserError:
            raise
        except (UnknownAdapterError, ImportError, AttributeError) as exc:
            raise AdapterLoadError(f"cannot load adapter {self.name!r}: {exc}") from None


def options_from_file(path: Path) -> dict[str, Any]:
    """The ``[adapter]`` table of a TOML file (one-line UserError if unreadable)."""
    table = read_toml(path, "--adapter-config").get("adapter")
    if not isinstance(table, dict):
        raise UserError(f"--adapter-config {path}: needs an [adapter] table")
    return table


def add_adapter_arguments(
    parser: argparse.ArgumentParser, default: str | None = "representative"
) -> None:
    """``--adapter NAME`` and ``--adapter-config FILE.toml``."""
    parser.add_argument(
        "--adapter",
        default=default,
        help="adapter name (see `altraj adapters`) or module.path:factory "
        + (f"(default: {default})" if default else "(default: none declared, any accepted)"),
    )
    parser.add_argument(
        "--adapter-config",
        type=Path,
        metavar="FILE.toml",
        help="TOML file whose [adapter] table holds the adapter's options (docs/adapters.md)",
    )


def spec_from_args(args: argparse.Namespace, **extra_options: Any) -> AdapterSpec:
    """The :class:`AdapterSpec` of ``--adapter`` / ``--adapter-config`` (plus options
    given by other flags, e.g. ``--cost``)."""
    path: Path | None = getattr(args, "adapter_config", None)
    options = options_from_file(path) if path is not None else {}
    options.update(extra_options)
    base_dir = path.resolve().parent if path is not None else Path.cwd()
    return AdapterSpec(getattr(args, "adapter", None) or "representative", options, base_dir)
