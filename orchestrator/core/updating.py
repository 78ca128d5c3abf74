"""Model-update policies: how the GP bank follows the DoE from one decision to the next.

The loop hands every policy the whole current DoE (successful rows, original units)
at each decision; a policy decides what that costs: a full hyperparameter
re-optimisation, a refit on a schedule, or conditioning on the new rows with the
hyperparameters kept. Chosen by ``surrogate.update_policy`` through
:data:`UPDATE_POLICIES`; a new policy subclasses :class:`UpdatePolicy` and registers
itself (``@UPDATE_POLICIES.register("name")``), with no edit to the loop.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from altraj.orchestrator.config import SurrogateConfig
from altraj.orchestrator.core.registry import Registry

if TYPE_CHECKING:
    from altraj.orchestrator.core.gp import FitSummary, GPBank


class UpdatePolicy(ABC):
    """Brings a :class:`~altraj.orchestrator.core.gp.GPBank` up to date with the DoE."""

    name: ClassVar[str]

    def __init__(self, config: SurrogateConfig) -> None:
        self.config = config

    @abstractmethod
    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        """Make ``bank`` the surrogate of z (n, 6), y (n, 4) (original units), the whole
        DoE so far; return the per-output fit summaries."""


UPDATE_POLICIES: Registry[UpdatePolicy] = Registry("update policy")


@UPDATE_POLICIES.register("refit")
class RefitEveryIteration(UpdatePolicy):
    """The paper's loop: re-optimise every output's hyperparameters at every decision,
    warm-started from the previous ones when ``surrogate.warm_start`` (the default)."""

    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        return bank.fit(z, y, warm_start=self.config.warm_start)
