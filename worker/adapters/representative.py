"""The built-in adapter around the representative 2-D scramjet model.

Options (all optional): ``cost_s`` [s], an artificial cost slept per evaluation so that
wall-clock studies mean something (default 0).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass, checked_output
from altraj.worker.adapters.options import AdapterOptions, parse_options
from altraj.worker.models.representative import RepresentativeModel

NAME = "representative"


class RepresentativeOptions(AdapterOptions):
    """Options of the representative adapter; unknown keys are errors."""

    cost_s: float = Field(0.0, ge=0.0, description="artificial cost per evaluation [s]")


class RepresentativeAdapter:
    """Evaluates :class:`RepresentativeModel` at one point; an out-of-domain point
    (:class:`altraj.common.domain.OutOfDomainError`) is a permanent failure."""

    name = NAME

    def __init__(self, cost_s: float = 0.0) -> None:
        self.model = RepresentativeModel(cost_s=cost_s)

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        """z (6,) -> y (4,); raises AdapterFailure(PERMANENT) outside the model domain."""
        try:
            y = self.model.evaluate_point(z)
        except ValueError as exc:  # OutOfDomainError, or a z of the wrong length
            raise AdapterFailure(FailureClass.PERMANENT, f"job {job_id}: {exc}") from exc
        return checked_output(y)

    def close(self) -> None:
        """Nothing to release."""


def make_adapter(options: dict[str, Any]) -> Adapter:
    """Registry factory; raises a one-line ValueError (AdapterConfigError) for an unknown
    or invalid option."""
    return RepresentativeAdapter(cost_s=parse_options(RepresentativeOptions, options, NAME).cost_s)
