"""Find adapters by name: the built-ins and third-party plugins registered under the
entry-point group ``altraj.adapters`` (each entry point names a factory
``factory(options: dict, **context) -> Adapter``), and build them.

The contract (docs/adapters.md, "A plugin"): ``options`` is exactly the ``[adapter]``
table of the user's file; the worker's context reaches a factory only through the
keyword arguments it declares, among :data:`CONTEXT`. A factory ``f(options)`` gets
none, ``f(options, *, base_dir)`` gets ``base_dir``, ``f(options, **context)`` all.
"""

from __future__ import annotations

import hashlib
import inspect
import json
from collections.abc import Callable, Mapping
from importlib import import_module
from importlib.metadata import PackageNotFoundError, entry_points, packages_distributions, version
from typing import Any

from altraj.worker.adapters.base import Adapter
from altraj.worker.adapters.options import AdapterConfigError

ENTRY_POINT_GROUP = "altraj.adapters"

#: Context a factory may ask for: ``base_dir`` (Path: the directory of the adapter
#: config file, else the current one; relative paths in the options are taken from
#: it), ``cores`` (int: cores per job, ``altraj worker --cores-per-job``) and
#: ``worker_id`` (str).
CONTEXT = ("base_dir", "cores", "worker_id")

# name -> "module:factory"; imported lazily so that listing adapters stays cheap.
BUILTIN_ADAPTERS: dict[str, str] = {
    "representative": "altraj.worker.adapters.representative:make_adapter",
    "command": "altraj.worker.adapters.command:make_adapter",
    "python": "altraj.worker.adapters.python_callable:make_adapter",
}

Factory = Callable[..., Adapter]


class UnknownAdapterError(LookupError):
    """No built-in or plugin adapter has this name."""


def _resolve(target: str) -> Factory:
    module_name, _, attr = target.partition(":")
    return getattr(import_module(module_name), attr)


def available_adapters() -> dict[str, str]:
    """name -> where it comes from ("builtin" or the plugin's distribution)."""
    found = {name: "builtin" for name in BUILTIN_ADAPTERS}
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        found.setdefault(ep.name, ep.dist.name if ep.dist else ep.value)
    return found


def find_factory(name: str) -> tuple[Factory, str]:
    """(factory, version) of the adapter called ``name``: a built-in, a plugin, or a
    ``module.path:factory`` target; version of the distribution that provides it."""
    if name in BUILTIN_ADAPTERS:
        return _resolve(BUILTIN_ADAPTERS[name]), _version("altraj")
    if ":" in name:
        factory = _resolve(name)
        dists = packages_distributions().get(name.split(".", 1)[0].split(":", 1)[0], [])
        return factory, _version(dists[0]) if dists else "unversioned"
    for ep in entry_points(group=ENTRY_POINT_GROUP, name=name):
        return ep.load(), ep.dist.version if ep.dist else "unversioned"
    known = ", ".join(sorted(available_adapters()))
    raise UnknownAdapterError(f"unknown adapter {name!r}; available: {known}")


def _version(distribution: str) -> str:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return "unversioned"


def call_factory(
    name: str, factory: Factory, options: Mapping[str, Any], context: Mapping[str, Any]
) -> Adapter:
    """``factory(options, **declared context)``; a bad option (the factory's
    ``TypeError`` or ``ValueError``) becomes one :class:`AdapterConfigError` line."""
    not_a_factory = f"adapter {name!r} is not an adapter factory (factory(options) -> adapter)"
    try:
        signature: inspect.Signature | None = inspect.signature(factory)
    except (TypeError, ValueError):  # a builtin or C callable without a signature
        signature = None
    params = [] if signature is None else list(signature.parameters.values())
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params):
        wanted = dict(context)
    else:
        names = {p.name for p in params if p.kind is not inspect.Parameter.POSITIONAL_ONLY}
        wanted = {k: v for k, v in context.items() if k in names}
    if signature is not None:
        try:  # e.g. os:getcwd takes no options: not a factory, not a bad option
            signature.bind(dict(options), **wanted)
        except TypeError:
            raise AdapterConfigError(not_a_factory) from None
    try:
        adapter = factory(dict(options), **wanted)
    except AdapterConfigError:
        raise
    except (TypeError, ValueError) as exc:
        text = " ".join(str(exc).split())  # one line
        raise AdapterConfigError(f"adapter {name!r}: bad option: {text}") from None
    if not callable(getattr(adapter, "evaluate", None)):
        raise AdapterConfigError(
            f"{not_a_factory}: it returned a {type(adapter).__name__}, not an object with "
            "evaluate(z, job_id=, attempt=)"
        )
    return adapter


def load_adapter(name: str, options: Mapping[str, Any] | None = None, **context: Any) -> Adapter:
    """Build the adapter called ``name`` with its options (built-ins win over plugins)
    and the context its factory declares."""
    factory, _ = find_factory(name)
    return call_factory(name, factory, options or {}, context)


def config_hash(options: Mapping[str, Any]) -> str:
    """A short hash of an adapter's options (canonical JSON, keys sorted)."""
    text = json.dumps(dict(options), sort_keys=True, default=str, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def adapter_identity(name: str, options: Mapping[str, Any] | None = None) -> str:
    """``"<name> <version> <config hash>"``: what a study declares and every result
    records (docs/adapters.md, "Which adapter computed a result")."""
    try:
        _, ver = find_factory(name)
    except (UnknownAdapterError, ImportError, AttributeError):
        ver = "unknown"
    return f"{name} {ver} {config_hash(options or {})}"
