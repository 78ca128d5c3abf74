"""The adapter interface every exact code is wrapped in, and its failure classes.

An adapter evaluates one z -> y, or raises :class:`AdapterFailure` with one of
three classes (DESIGN.md, "Inside worker/"):

* ``transient``: retry elsewhere (timeout, node problem, licence);
* ``permanent``: this point cannot be computed (divergence, out of domain);
* ``invalid_output``: the code ran but its output is unusable (parse error,
  NaN/inf, wrong shape).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, Y_NAMES
from altraj.common.failures import FailureClass

__all__ = [
    "Adapter",
    "AdapterFailure",
    "FailureClass",
    "JobCancelled",
    "Outputs",
    "checked_output",
    "clean_diagnostics",
    "split_output",
]


class AdapterFailure(Exception):
    """A classified failure of one evaluation, with the tail of the code's log."""

    def __init__(self, failure_class: FailureClass, message: str, log_tail: str = "") -> None:
        super().__init__(message)
        self.failure_class = FailureClass(failure_class)
        self.message = message
        self.log_tail = log_tail


class JobCancelled(Exception):
    """Raised by ``evaluate`` when the adapter's optional ``cancel(job_id)`` hook stopped
    the evaluation (the orchestrator revoked the job's lease: docs/adapters.md,
    "Cancellation"); the worker discards the job, it is not a failure."""


@runtime_checkable
class Adapter(Protocol):
    """Evaluates the exact aero-propulsive code at one point."""

    name: str

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """z (6,) -> y (4,) = (CD, CL, Cm, mdot_air [kg/s]), or an :class:`Outputs` (y plus
        diagnostics); raises AdapterFailure."""
        ...

    def close(self) -> None:
        """Release whatever the adapter holds (licences, scratch space)."""
        ...

    # Optional hook, not part of the protocol check: ``cancel(job_id: str) -> None``,
    # called from another thread while ``evaluate`` runs job ``job_id``; it makes that
    # call end soon by raising :class:`JobCancelled` (see altraj.worker.adapters.cancel).


def checked_output(y: object) -> NDArray[np.float64]:
    """Return y as a finite float array of shape (4,), or raise ``invalid_output``.

    Every adapter's result passes through here before it leaves the worker, so
    that a NaN or a wrong shape never reaches the orchestrator's GP.
    """
    try:
        arr = np.asarray(y, dtype=float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise AdapterFailure(FailureClass.INVALID_OUTPUT, f"output is not numeric: {exc}") from exc
    if arr.shape != (N_Y,):
        raise AdapterFailure(
            FailureClass.INVALID_OUTPUT,
            f"output must have {N_Y} values {Y_NAMES}, got {arr.size}",
        )
    values = arr.tolist()  # Python floats: numpy scalars or ufunc reductions cost µs each
    if all(map(math.isfinite, values)):
        return arr
    bad = [name for name, v in zip(Y_NAMES, values, strict=True) if not math.isfinite(v)]
    raise AdapterFailure(FailureClass.INVALID_OUTPUT, f"non-finite output: {', '.join(bad)}")


MAX_DIAGNOSTICS = 64  # keys kept per result
MAX_DIAGNOSTIC_CHARS = 256  # per string value

Scalar = str | int | float | bool


class Outputs(np.ndarray):
    """What an adapter may return instead of a bare y: y itself (a float array (4,),
    so that every caller of ``evaluate`` still gets an array) carrying
    ``diagnostics``, extra named values the code reported (residual drift, cell
    count, ...) that are stored with the result (docs/adapters.md, "Diagnostics") but
    never enter the surrogate. ``Outputs(y, {"cells": 1248})``."""

    diagnostics: dict[str, Scalar]

    def __new__(cls, y: object, diagnostics: Mapping[str, object] | None = None) -> Outputs:
        obj = np.asarray(y, dtype=float).view(cls)
        obj.diagnostics = clean_diagnostics(diagnostics or {})
        return obj

    def __array_finalize__(self, obj: object) -> None:
        self.diagnostics = dict(getattr(obj, "diagnostics", {}) or {})


def clean_diagnostics(values: Mapping[str, object]) -> dict[str, Scalar]:
    """JSON-safe diagnostics: at most :data:`MAX_DIAGNOSTICS` scalar entries; a
    non-finite float becomes its text (``"nan"``), a long string is cut, anything that
    is not a scalar (lists, objects) becomes its JSON-ish text, cut likewise."""
    clean: dict[str, Scalar] = {}
    for key, value in list(values.items())[:MAX_DIAGNOSTICS]:
        name = str(key)[:64]
        if isinstance(value, bool | int):
            clean[name] = value if abs(int(value)) < 2**53 else str(value)
        elif isinstance(value, float):
            clean[name] = value if math.isfinite(value) else str(value)
        else:
            clean[name] = str(value)[:MAX_DIAGNOSTIC_CHARS]
    return clean


def split_output(out: object) -> tuple[NDArray[np.float64], dict[str, Scalar]]:
    """(y, diagnostics) of what an adapter's ``evaluate`` returned (a y or an
    :class:`Outputs`); y checked by :func:`checked_output`, the diagnostics cleaned
    again (:func:`clean_diagnostics`): an adapter may have assigned ``diagnostics``
    after building its Outputs, and a NaN or a list there must not stop the result
    from being written."""
    diagnostics = getattr(out, "diagnostics", None) if isinstance(out, Outputs) else None
    return checked_output(np.asarray(out, dtype=float)), clean_diagnostics(diagnostics or {})
