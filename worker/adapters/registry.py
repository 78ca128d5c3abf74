"""Find adapters by name: the built-ins and third-party plugins registered under the
entry-point group ``altraj.adapters`` (each entry point names a factory
``factory(options: dict) -> Adapter``)."""

from __future__ import annotations

from collections.abc import Callable
from importlib import import_module
from importlib.metadata import entry_points
from typing import Any

from altraj.worker.adapters.base import Adapter

ENTRY_POINT_GROUP = "altraj.adapters"

# name -> "module:factory"; imported lazily so that listing adapters stays cheap.
BUILTIN_ADAPTERS: dict[str, str] = {
    "representative": "altraj.worker.adapters.representative:make_adapter",
    "command": "altraj.worker.adapters.command:make_adapter",
    "python": "altraj.worker.adapters.python_callable:make_adapter",
}


class UnknownAdapterError(LookupError):
    """No built-in or plugin adapter has this name."""


def _resolve(target: str) -> Callable[[dict[str, Any]], Adapter]:
    module_name, _, attr = target.partition(":")
    return getattr(import_module(module_name), attr)


def available_adapters() -> dict[str, str]:
    """name -> where it comes from ("builtin" or the plugin's distribution)."""
    found = {name: "builtin" for name in BUILTIN_ADAPTERS}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.dist.name if ep.dist else ep.value)
    return found


def load_adapter(name: str, options: dict[str, Any] | None = None) -> Adapter:
    """Build the adapter called ``name`` with its options (built-ins win over plugins)."""
    options = dict(options or {})
    if name in BUILTIN_ADAPTERS:
        return _resolve(BUILTIN_ADAPTERS[name])(options)
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=name):
        return ep.load()(options)
    known = ", ".join(sorted(available_adapters()))
    raise UnknownAdapterError(f"unknown adapter {name!r}; available: {known}")
