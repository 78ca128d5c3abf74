"""The Python import-path adapter: evaluate z with a function or class of your own.

Options (the ``[adapter]`` table)::

    target   = "pkg.mod:func"     # or "pkg.mod:Class"
    sys_path = ["src"]            # optional, prepended to sys.path (relative to base_dir)
    options  = { mesh = "coarse" }  # optional keyword arguments
    timeout_s = 600               # optional: run in a child process, killed at the timeout

* ``module:function`` is called as ``function(z, **options)``;
* ``module:Class`` is instantiated once as ``Class(**options)``; each job calls
  ``instance.evaluate(z, job_id=..., attempt=...)`` if it has that method, else
  ``instance(z)``; ``instance.close()`` is called, if it exists, when the worker ends.

z is a fresh float array of shape (6,); the result must be 4 finite numbers
(CD, CL, Cm, mdot_air). An :class:`AdapterFailure` raised by the target passes
through unchanged; an ``OSError`` (which includes timeouts and connection errors)
is ``transient``; any other exception is ``permanent`` (a Python model is
deterministic: the same point would fail again), with its traceback as log tail.
"""

from __future__ import annotations

import inspect
import sys
import traceback
from collections.abc import Callable
from importlib import import_module
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass, checked_output
from altraj.worker.adapters.isolated import IsolatedAdapter
from altraj.worker.adapters.options import FileOptions, config_error, parse_options

NAME = "python"
_TRACEBACK_LINES = 50


class PythonOptions(FileOptions):
    """The ``[adapter]`` table of the Python adapter."""

    target: str = Field(
        pattern=r"^[\w.]+:[\w.]+$", description="'module:function' or 'module:Class'"
    )
    sys_path: list[str] = Field(default_factory=list)
    options: dict[str, Any] = Field(default_factory=dict)
    timeout_s: float | None = Field(
        None, gt=0, description="wall-clock limit per call; the call runs in a child process"
    )
    kill_grace_s: float = Field(5.0, ge=0, description="SIGTERM-to-SIGKILL delay")


def _import_target(target: str) -> Any:
    """The object ``module:qualname`` names, or a config error saying what is missing."""
    module_name, _, qualname = target.partition(":")
    try:
        obj: Any = import_module(module_name)
    except ImportError as exc:
        raise config_error(NAME, "target", f"cannot import {module_name!r}: {exc}") from None
    for part in qualname.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise config_error(NAME, "target", f"{module_name!r} has no {qualname!r}") from None
    if not callable(obj):
        raise config_error(NAME, "target", f"{target!r} is not callable")
    return obj


class PythonAdapter:
    """Evaluates z by calling a Python function or an instance of a Python class."""

    name = NAME

    def __init__(self, options: PythonOptions) -> None:
        for entry in reversed(options.sys_path):
            path = str(options.resolve(entry))
            if path not in sys.path:
                sys.path.insert(0, path)
        target = _import_target(options.target)
        self._instance: Any = None
        self._call: Callable[..., Any]
        if inspect.isclass(target):
            try:
                self._instance = target(**options.options)
            except Exception as exc:
                message = f"{options.target}(**options) failed: {type(exc).__name__}: {exc}"
                raise config_error(NAME, "options", message) from exc
            self._call = self._bind(self._instance, options.target)
        else:
            kwargs = options.options
            self._call = lambda z, job_id, attempt: target(z, **kwargs)

    @staticmethod
    def _bind(instance: Any, target: str) -> Callable[..., Any]:
        method = getattr(instance, "evaluate", None)
        if callable(method):
            return lambda z, job_id, attempt: method(z, job_id=job_id, attempt=attempt)
        if callable(instance):
            return lambda z, job_id, attempt: instance(z)
        raise config_error(NAME, "target", f"{target} instances have no evaluate() and no __call__")

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """y (4,) from the target, or a classified :class:`AdapterFailure`."""
        try:
            y = self._call(np.array(z, dtype=float), job_id, attempt)
        except AdapterFailure:
            raise
        except Exception as exc:
            cls = FailureClass.TRANSIENT if isinstance(exc, OSError) else FailureClass.PERMANENT
            lines = "".join(traceback.format_exception(exc)).splitlines()[-_TRACEBACK_LINES:]
            raise AdapterFailure(cls, f"{type(exc).__name__}: {exc}", "\n".join(lines)) from exc
        return checked_output(y)

    def close(self) -> None:
        """Close the target instance, if it has a ``close()``."""
        close = getattr(self._instance, "close", None)
        if callable(close):
            close()


def make_adapter(options: dict[str, Any], *, base_dir: Path | None = None) -> Adapter:
    """Entry point of the built-in ``python`` adapter (context: ``base_dir``). With
    ``timeout_s`` the target runs in a child process that is killed at the timeout
    (:class:`altraj.worker.adapters.isolated.IsolatedAdapter`)."""
    merged = dict(options) if base_dir is None else {"base_dir": base_dir, **options}
    parsed = parse_options(PythonOptions, merged, NAME)
    if parsed.timeout_s is None:
        return PythonAdapter(parsed)
    inner = {k: v for k, v in merged.items() if k not in ("timeout_s", "kill_grace_s")}
    inner["base_dir"] = str(parsed.base_dir)
    return IsolatedAdapter(
        NAME, inner, timeout_s=parsed.timeout_s, kill_grace_s=parsed.kill_grace_s
    )
