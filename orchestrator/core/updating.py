"""Model-update policies: how the GP bank follows the DoE from one decision to the next.

The loop hands every policy the whole current DoE (successful rows, original units)
at each decision; a policy decides what that costs: a full hyperparameter
re-optimisation, a refit on a schedule, or conditioning on the new rows with the
hyperparameters kept. Chosen by ``surrogate.update_policy`` through
:data:`UPDATE_POLICIES`; a new policy subclasses :class:`UpdatePolicy` and registers
itself (``@UPDATE_POLICIES.register("name")``), with no edit to the loop.

Registered: ``refit`` (the paper; the default), and two incremental policies that,
between re-optimisations, condition the bank on the new rows with the hyperparameters
fixed by growing the Cholesky factors (:meth:`GPBank.update`: O(n^2 k) for k new
points, instead of O(n^3) per likelihood evaluation of a refit):

* ``every_k``: re-optimise on every ``surrogate.reoptimise_every``-th update;
* ``gradient``: re-optimise when the log marginal likelihood gradient at the current
  hyperparameters, one evaluation on the grown factors
  (:meth:`GPBank.projected_gradient`, O(n^2): the bank keeps K^-1 and grows it with
  the factor, :meth:`GPBank.keep_inverses`), says they moved: max |dL/dtheta| / n >
  ``surrogate.gradient_tolerance`` [nats per point and log unit], components pushing
  a parameter beyond its bound ignored; and at the latest on every
  ``reoptimise_every``-th update. Why per point: at the previous optimum the gradient
  was zero; the new points make it g, and one Newton step moves theta by H^-1 g with
  H ~ n F (F the per-point Fisher information), so |g| / n tracks how far the optimum
  moved in log units whatever n is (a heuristic: F is not 1 and the information in
  correlated points grows slower than n, which makes the test conservative).

A policy's counters are part of what a resumed study restores
(:meth:`UpdatePolicy.state_dict`), next to the bank's hyperparameters.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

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
        self.reoptimised = False
        """Whether the last :meth:`update` re-optimised the hyperparameters."""

    @abstractmethod
    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        """Make ``bank`` the surrogate of z (n, 6), y (n, 4) (original units), the whole
        DoE so far; return the per-output fit summaries."""

    def state_dict(self) -> dict[str, Any]:
        """JSON-able counters the next update depends on (restored on resume)."""
        return {}

    def load_state(self, state: dict[str, Any]) -> None:  # noqa: B027 (no state by default)
        """Restore :meth:`state_dict`."""


UPDATE_POLICIES: Registry[UpdatePolicy] = Registry("update policy")


@UPDATE_POLICIES.register("refit")
class RefitEveryIteration(UpdatePolicy):
    """The paper's loop: re-optimise every output's hyperparameters at every decision,
    warm-started from the previous ones when ``surrogate.warm_start`` (the default)."""

    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        self.reoptimised = True
        return bank.fit(z, y, warm_start=self.config.warm_start)


@dataclass(frozen=True)
class UpdateState:
    """What an incremental policy looks at after the bank was conditioned on the new rows.

    ``updates_since_reoptimisation`` counts updates since the last re-optimisation,
    this one included; ``gradient()`` evaluates on demand (O(n^3) once, O(n^2) with
    kept inverses) the (4, N_THETA)
    projected likelihood gradient at the current hyperparameters.
    """

    updates_since_reoptimisation: int
    n_train: int
    n_new: int
    gradient: Callable[[], NDArray[np.float64]]


class IncrementalPolicy(UpdatePolicy):
    """Grow the factors for the new rows, then re-optimise if :meth:`should_reoptimise`
    (a warm-started fit); the first update of a bank always fits."""

    def __init__(self, config: SurrogateConfig) -> None:
        super().__init__(config)
        self.updates_since_reoptimisation = 0

    @abstractmethod
    def should_reoptimise(self, state: UpdateState) -> bool: ...

    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        if not bank.fitted:
            return self._reoptimise(bank, z, y)
        n_before = bank.n_train
        summaries = bank.update(z, y)
        self.updates_since_reoptimisation += 1
        state = UpdateState(
            updates_since_reoptimisation=self.updates_since_reoptimisation,
            n_train=bank.n_train,
            n_new=bank.n_train - n_before,
            gradient=bank.projected_gradient,
        )
        if self.should_reoptimise(state):
            return self._reoptimise(bank, z, y)
        self.reoptimised = False
        return summaries

    def _reoptimise(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        self.updates_since_reoptimisation = 0
        self.reoptimised = True
        return bank.fit(z, y, warm_start=self.config.warm_start)

    def state_dict(self) -> dict[str, Any]:
        return {"updates_since_reoptimisation": self.updates_since_reoptimisation}

    def load_state(self, state: dict[str, Any]) -> None:
        self.updates_since_reoptimisation = int(state.get("updates_since_reoptimisation", 0))


@UPDATE_POLICIES.register("every_k")
class EveryK(IncrementalPolicy):
    """Re-optimise on every ``reoptimise_every``-th update; condition at fixed
    hyperparameters in between."""

    def should_reoptimise(self, state: UpdateState) -> bool:
        return state.updates_since_reoptimisation >= self.config.reoptimise_every


@UPDATE_POLICIES.register("gradient")
class GradientCheck(IncrementalPolicy):
    """Re-optimise when max |projected dL/dtheta| / n > ``gradient_tolerance``, or after
    ``reoptimise_every`` updates (module docstring)."""

    def update(
        self, bank: GPBank, z: NDArray[np.float64], y: NDArray[np.float64]
    ) -> tuple[FitSummary, ...]:
        bank.keep_inverses()  # the check then costs O(n^2), not a dpotri per GP
        return super().update(bank, z, y)

    def should_reoptimise(self, state: UpdateState) -> bool:
        if state.updates_since_reoptimisation >= self.config.reoptimise_every:
            return True
        drift = float(np.abs(state.gradient()).max()) / state.n_train
        return drift > self.config.gradient_tolerance
