"""The built-in adapter around the representative 2-D scramjet model.

Options (all optional): ``cost_s`` [s], an artificial cost slept per evaluation so that
wall-clock studies mean something (default 0); ``vehicle``, a table of
:data:`altraj.common.vehicle.CONFIGURABLE` fields pinning the vehicle this worker models.

The vehicle: a worker learns the study's ``[vehicle]`` from the study status before its
first job and calls :meth:`RepresentativeAdapter.use_vehicle` (docs/protocol.md, "The
study's vehicle"). Without a pinned vehicle the adapter adopts the study's; with one,
a different study vehicle is refused with one line (:class:`VehicleMismatch`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import Field

from altraj.common.vehicle import VEHICLE, Vehicle, VehicleMismatch, vehicle_difference
from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass, checked_output
from altraj.worker.adapters.options import FileOptions, config_error, parse_options
from altraj.worker.models.representative import RepresentativeModel

NAME = "representative"


class RepresentativeOptions(FileOptions):
    """Options of the representative adapter; unknown keys are errors. (A FileOptions so
    that an ``--adapter-config`` file, which sets ``base_dir``, can hold them.)"""

    cost_s: float = Field(0.0, ge=0.0, description="artificial cost per evaluation [s]")
    vehicle: dict[str, float] | None = Field(
        None, description="pin the vehicle: fields of altraj.common.vehicle.CONFIGURABLE"
    )


class RepresentativeAdapter:
    """Evaluates :class:`RepresentativeModel` at one point; an out-of-domain point
    (:class:`altraj.common.domain.OutOfDomainError`) is a permanent failure."""

    name = NAME

    def __init__(self, cost_s: float = 0.0, vehicle: Vehicle | None = None) -> None:
        self.cost_s = cost_s
        self.pinned = vehicle is not None
        self.model = RepresentativeModel(VEHICLE if vehicle is None else vehicle, cost_s=cost_s)

    def use_vehicle(self, study_vehicle: dict[str, Any]) -> None:
        """Model the study's vehicle (its :meth:`~altraj.common.vehicle.Vehicle.configurable`
        fields); raises :class:`VehicleMismatch` if this adapter's vehicle is pinned to
        another one, or if the study's cannot be built."""
        mine = self.model.vehicle.configurable()
        if self.pinned:
            difference = vehicle_difference(mine, study_vehicle)
            if difference is not None:
                raise VehicleMismatch(f"this worker's vehicle is not the study's: {difference}")
            return
        try:
            vehicle = VEHICLE.with_overrides({k: study_vehicle[k] for k in mine})
        except (KeyError, TypeError, ValueError) as exc:
            raise VehicleMismatch(f"cannot model the study's vehicle: {exc}") from None
        if vehicle != self.model.vehicle:
            self.model = RepresentativeModel(vehicle, cost_s=self.cost_s)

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
    opts = parse_options(RepresentativeOptions, options, NAME)
    vehicle = None
    if opts.vehicle is not None:
        try:
            vehicle = VEHICLE.with_overrides(opts.vehicle)
        except ValueError as exc:
            raise config_error(NAME, "vehicle", str(exc)) from None
    return RepresentativeAdapter(cost_s=opts.cost_s, vehicle=vehicle)
