"""The adapter interface every exact code is wrapped in, and its failure classes.

An adapter evaluates one z -> y, or raises :class:`AdapterFailure` with one of
three classes (DESIGN.md, "Inside worker/"):

* ``transient``: retry elsewhere (timeout, node problem, licence);
* ``permanent``: this point cannot be computed (divergence, out of domain);
* ``invalid_output``: the code ran but its output is unusable (parse error,
  NaN/inf, wrong shape).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, Y_NAMES


class FailureClass(StrEnum):
    TRANSIENT = "transient"
    PERMANENT = "permanent"
    INVALID_OUTPUT = "invalid_output"


class AdapterFailure(Exception):
    """A classified failure of one evaluation, with the tail of the code's log."""

    def __init__(self, failure_class: FailureClass, message: str, log_tail: str = "") -> None:
        super().__init__(message)
        self.failure_class = FailureClass(failure_class)
        self.message = message
        self.log_tail = log_tail


@runtime_checkable
class Adapter(Protocol):
    """Evaluates the exact aero-propulsive code at one point."""

    name: str

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """z (6,) -> y (4,) = (CD, CL, Cm, mdot_air [kg/s]); raises AdapterFailure."""
        ...

    def close(self) -> None:
        """Release whatever the adapter holds (licences, scratch space)."""
        ...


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
    bad = [name for name, v in zip(Y_NAMES, arr, strict=True) if not np.isfinite(v)]
    if bad:
        raise AdapterFailure(FailureClass.INVALID_OUTPUT, f"non-finite output: {', '.join(bad)}")
    return arr
