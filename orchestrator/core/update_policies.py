"""When new points re-optimise the GP hyperparameters: small pluggable policies.

Between re-optimisations the bank is conditioned on the new points with its
hyperparameters fixed, by growing the Cholesky factors (:meth:`GPBank.update`,
O(n^2 k) for k new points instead of an O(n^3) factorisation per likelihood
evaluation of a refit). A policy looks at an :class:`UpdateState` and answers
``should_reoptimise``:

* ``always``: re-optimise on every update (the paper; the default),
* ``every_k``: on every ``reoptimise_every``-th update,
* ``gradient``: when the log marginal likelihood gradient at the current
  hyperparameters, one evaluation on the grown factors, says they moved:
  max |dL/dtheta| / n > ``gradient_tolerance`` [nats per point and log unit],
  with components pushing a parameter beyond its bound ignored; and at the latest
  on every ``reoptimise_every``-th update.

Why the per-point gradient: at the previous optimum the gradient was zero; the new
points and the drift they cause make it g, and one Newton step moves theta by
H^-1 g with H ~ n F (F the per-point Fisher information), so |g| / n measures how
far the optimum has moved in log units, whatever n is.

:class:`SurrogateUpdater` applies a policy to a bank and keeps the counters a
resumed study needs (:meth:`SurrogateUpdater.state_dict`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from altraj.orchestrator.config import SurrogateConfig
from altraj.orchestrator.core.gp import FitSummary, GPBank

Array = NDArray[np.float64]


@dataclass(frozen=True)
class UpdateState:
    """What a policy may look at after the bank was conditioned on the new points.

    ``updates_since_reoptimisation`` counts updates since the last re-optimisation,
    this one included; ``gradient()`` evaluates (on demand, O(n^3) once) the
    (4, N_THETA) projected likelihood gradient at the current hyperparameters.
    """

    updates_since_reoptimisation: int
    n_train: int
    n_new: int
    gradient: Callable[[], Array]


class UpdatePolicy(ABC):
    """Decides whether an update re-optimises the hyperparameters."""

    name: ClassVar[str]

    @abstractmethod
    def should_reoptimise(self, state: UpdateState) -> bool: ...

    @classmethod
    @abstractmethod
    def from_config(cls, config: SurrogateConfig) -> UpdatePolicy: ...


class Always(UpdatePolicy):
    """Re-optimise on every update (paper Sec. 3.3: refit every iteration)."""

    name = "always"

    def should_reoptimise(self, state: UpdateState) -> bool:
        return True

    @classmethod
    def from_config(cls, config: SurrogateConfig) -> Always:
        return cls()


@dataclass(frozen=True)
class EveryK(UpdatePolicy):
    """Re-optimise on every k-th update; condition with fixed hyperparameters between."""

    k: int
    name: ClassVar[str] = "every_k"

    def should_reoptimise(self, state: UpdateState) -> bool:
        return state.updates_since_reoptimisation >= self.k

    @classmethod
    def from_config(cls, config: SurrogateConfig) -> EveryK:
        return cls(config.reoptimise_every)


@dataclass(frozen=True)
class GradientCheck(UpdatePolicy):
    """Re-optimise when max |projected dL/dtheta| / n > tolerance, or after max_interval
    updates (module docstring)."""

    tolerance: float
    max_interval: int
    name: ClassVar[str] = "gradient"

    def should_reoptimise(self, state: UpdateState) -> bool:
        if state.updates_since_reoptimisation >= self.max_interval:
            return True
        drift = float(np.abs(state.gradient()).max()) / state.n_train
        return drift > self.tolerance

    @classmethod
    def from_config(cls, config: SurrogateConfig) -> GradientCheck:
        return cls(config.gradient_tolerance, config.reoptimise_every)


UPDATE_POLICIES: dict[str, type[UpdatePolicy]] = {
    p.name: p for p in (Always, EveryK, GradientCheck)
}
"""Policies by the name ``surrogate.update_policy`` uses."""


def policy_from_config(config: SurrogateConfig) -> UpdatePolicy:
    return UPDATE_POLICIES[config.update_policy].from_config(config)


class SurrogateUpdater:
    """Brings a :class:`GPBank` up to date with the training set under a policy.

    ``refresh(z, y)`` with the training set so far (earlier points first, as the
    study's DoE grows): the first call fits; later ones grow the factors
    (:meth:`GPBank.update`) and re-optimise when the policy says so (a warm-started
    :meth:`GPBank.fit`). Not thread-safe (one bank, one loop).
    """

    def __init__(self, bank: GPBank, policy: UpdatePolicy, warm_start: bool = True) -> None:
        self.bank = bank
        self.policy = policy
        self.warm_start = warm_start
        self.updates_since_reoptimisation = 0
        self.last_reoptimised = False

    def refresh(self, z: Array, y: Array) -> tuple[FitSummary, ...]:
        """Condition the bank on (z, y), re-optimising per the policy; the fit summaries."""
        if not self.bank.fitted:
            return self._reoptimise(z, y)
        n_before = self.bank.n_train
        summaries = self.bank.update(z, y)
        self.updates_since_reoptimisation += 1
        state = UpdateState(
            updates_since_reoptimisation=self.updates_since_reoptimisation,
            n_train=self.bank.n_train,
            n_new=self.bank.n_train - n_before,
            gradient=self.bank.projected_gradient,
        )
        if self.policy.should_reoptimise(state):
            return self._reoptimise(z, y)
        self.last_reoptimised = False
        return summaries

    def _reoptimise(self, z: Array, y: Array) -> tuple[FitSummary, ...]:
        summaries = self.bank.fit(z, y, warm_start=self.warm_start)
        self.updates_since_reoptimisation = 0
        self.last_reoptimised = True
        return summaries

    # -- resume ----------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """JSON-able: what the next refresh needs besides the training set itself."""
        if not self.bank.fitted:
            return {}
        return {
            "theta": self.bank.theta.tolist(),
            "fit_count": self.bank.fit_count,
            "n_train": self.bank.n_train,
            "updates_since_reoptimisation": self.updates_since_reoptimisation,
        }

    def load_state(self, state: dict[str, Any], z: Array, y: Array) -> None:
        """Restore from :meth:`state_dict`; z, y the training set, of which the first
        ``n_train`` rows are the ones the saved bank was conditioned on."""
        if not state:
            return
        n = int(state["n_train"])
        theta = np.asarray(state["theta"], dtype=float)
        self.bank.restore(z[:n], y[:n], theta, int(state["fit_count"]))
        self.updates_since_reoptimisation = int(state["updates_since_reoptimisation"])
