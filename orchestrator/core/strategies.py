"""Infill strategies: which points to evaluate exactly next, chosen by ``infill.strategy``
through :data:`STRATEGIES` (the candidate-point calculators of Emukit's ``core/loop``).

Each strategy answers two questions on one :class:`InfillContext` (the current
surrogate trajectory's candidate inputs, their predictive variances, the known and
pending points, the bank):

* :meth:`InfillStrategy.select`, ``mode = "sync"``: an iteration's points;
* :meth:`InfillStrategy.select_batch`, ``mode = "async"``: ``k`` points for the idle
  workers, chosen given the jobs still in flight.

Registered here: ``gp`` (the paper's GP infill), ``random`` (the paper's Random
infill), ``none`` (the paper's No infill: one offline adapted-LHS DoE of the
budget's size, :attr:`InfillStrategy.offline`) and ``goal`` (the points that most
reduce the estimated trajectory error, :mod:`altraj.orchestrator.core.goal`). A new
strategy subclasses :class:`InfillStrategy` and registers itself with
``@STRATEGIES.register("name")``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Z, Domain
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.calibration import mixture_covariance
from altraj.orchestrator.core.goal import MAX_POINTS, MIN_SHARE, condition_on, goal_selection
from altraj.orchestrator.core.infill import (
    DEDUP_TOL,
    Tolerance,
    _near,
    select_batch,
    select_gp,
    select_random,
)
from altraj.orchestrator.core.registry import Registry

if TYPE_CHECKING:
    from altraj.orchestrator.core.error_estimate import ErrorEstimate
    from altraj.orchestrator.core.gp import GPBank

Array = NDArray[np.float64]


@dataclass(frozen=True)
class InfillContext:
    """What a strategy may look at.

    ``candidates`` (m, 6) inputs where infill may go (the surrogate trajectory's, see
    ``Study._candidates``) and ``variance`` (m, 4) each GP's predictive variance there
    (original units squared); ``done`` (n, 6) the DoE inputs (failed ones included),
    ``pending`` (p, 6) the jobs in flight; ``iteration`` the loop's iteration index;
    ``extra`` anything the loop computed for strategies that asked for it (e.g. the
    trajectory error estimate under ``"error_estimate"``); ``dedup_tol`` the duplicate
    radius (:mod:`altraj.orchestrator.core.infill`, "Duplicates"; the loop's is tied to
    the GP length scales).
    """

    candidates: Array
    variance: Array
    done: Array
    pending: Array
    domain: Domain
    bank: GPBank
    iteration: int
    extra: dict[str, Any]
    dedup_tol: Tolerance = DEDUP_TOL

    @property
    def known(self) -> Array:
        """(n + p, 6) the points not to ask again: DoE and pending."""
        return np.vstack([self.done.reshape(-1, N_Z), self.pending.reshape(-1, N_Z)])


class InfillStrategy(ABC):
    """One way of choosing infill points. ``offline`` strategies choose none: the loop
    evaluates one DoE of the budget's size and fits once. ``needs_error_estimate`` asks
    the loop for the linearised trajectory error estimate in ``context.extra``."""

    name: ClassVar[str]
    offline: ClassVar[bool] = False
    needs_error_estimate: ClassVar[bool] = False

    def __init__(self, config: StudyConfig) -> None:
        self.config = config

    @abstractmethod
    def select(self, context: InfillContext) -> Array:
        """The points (m, 6) of a synchronous iteration (m = 0: nothing new to ask)."""

    def select_batch(self, context: InfillContext, k: int) -> Array:
        """``k`` points (<= k, 6) for idle workers while ``context.pending`` run: by
        default the greedy batch on the GP variance conditioned on the pending points and
        the picks so far (:func:`~altraj.orchestrator.core.infill.select_batch`)."""
        _, chosen = select_batch(
            context.candidates,
            k,
            context.bank.conditioned_variance,
            context.done,
            context.domain,
            pending=context.pending,
            dedup_tol=context.dedup_tol,
        )
        return np.asarray(chosen).reshape(-1, N_Z)


STRATEGIES: Registry[InfillStrategy] = Registry("infill strategy")


@STRATEGIES.register("gp")
class GpInfill(InfillStrategy):
    """The paper's GP infill (Sec. 3.4): per output the candidate of largest variance."""

    def select(self, context: InfillContext) -> Array:
        _, chosen = select_gp(
            context.candidates, context.variance, context.known, context.domain, context.dedup_tol
        )
        return np.asarray(chosen).reshape(-1, N_Z)


@STRATEGIES.register("random")
class RandomInfill(InfillStrategy):
    """The paper's Random infill (Sec. 4.4): as many random candidates as GP infill
    would pick (sync) or ``k`` (async), seeded by (study seed, iteration)."""

    def _rng(self, context: InfillContext) -> np.random.Generator:
        return np.random.default_rng([self.config.infill.seed, context.iteration])

    def select(self, context: InfillContext) -> Array:
        count = len(GpInfill(self.config).select(context))
        return self.select_batch(context, count)

    def select_batch(self, context: InfillContext, k: int) -> Array:
        _, chosen = select_random(
            context.candidates,
            k,
            context.known,
            context.domain,
            self._rng(context),
            context.dedup_tol,
        )
        return np.asarray(chosen).reshape(-1, N_Z)


@STRATEGIES.register("none")
class OfflineDesign(InfillStrategy):
    """The paper's No infill: no active learning, one DoE of the budget's size."""

    offline = True

    def select(self, context: InfillContext) -> Array:
        return np.empty((0, N_Z))

    def select_batch(self, context: InfillContext, k: int) -> Array:
        return np.empty((0, N_Z))


def not_repeated(context: InfillContext) -> NDArray[np.bool_]:
    """(m,) which candidates repeat no known or pending point exactly (within
    :data:`DEDUP_TOL` in the unit cube)."""
    known = context.domain.to_unit(context.known)
    return ~_near(context.domain.to_unit(context.candidates), known, DEDUP_TOL)


@STRATEGIES.register("goal")
class GoalInfill(InfillStrategy):
    """Goal-oriented infill (:mod:`altraj.orchestrator.core.goal`): the candidates along
    the surrogate trajectory whose evaluation most reduces the estimated trajectory
    error; 1 to :data:`~altraj.orchestrator.core.goal.MAX_POINTS` per synchronous
    iteration, or ``k`` conditioned on the jobs in flight. Where there is no estimate
    (the trajectory could not be trimmed: its error is not a small perturbation), GP
    infill."""

    needs_error_estimate = True

    def _estimate(self, context: InfillContext) -> ErrorEstimate | None:
        estimate = context.extra.get("error_estimate")
        if context.extra.get("trajectory_status") == "no_trim":
            return None
        return estimate

    def _eligible(self, context: InfillContext) -> NDArray[np.bool_]:
        """Candidates that repeat no known or pending point exactly (:data:`DEDUP_TOL`).

        Not the loop's length-scale duplicate radius (``context.dedup_tol``): that radius
        stands for "a point this close adds almost nothing" for criteria that do not
        measure it; dJ does (a point next to a known one has a posterior variance near
        the noise, so its dJ is near 0). Measured (docs/benchmarks.md, issue 12): with
        the radius every candidate was inside it after 16-25 infill points and the
        loop's farthest point chose from then on; without it, 20 seeds, goal needs a
        median 44 / 39 calls to 0.01 % against gp's 47 / 45 (long / example ascent)."""
        return not_repeated(context)

    def _noise(self, context: InfillContext) -> Array:
        return context.bank.noise_variance * context.bank.output_scale**2

    def _joint(self, context: InfillContext, estimate: ErrorEstimate) -> Array:
        """(4, N + m, N + m) output covariance at the estimate's nodes and the candidates
        (the estimate's hyperparameter mixture), conditioned on the pending points."""
        nodes, candidates = estimate.linearisation.z, context.candidates
        points = np.vstack([nodes, candidates, context.pending.reshape(-1, N_Z)])
        joint = mixture_covariance(context.bank, context.extra.get("mixture"), points)
        if len(context.pending) == 0:
            return joint
        return condition_on(joint, len(nodes) + len(candidates), self._noise(context))

    def _pick(
        self, context: InfillContext, estimate: ErrorEstimate, k: int, min_share: float
    ) -> Array:
        chosen = goal_selection(
            estimate,
            self._joint(context, estimate),
            self._eligible(context),
            k,
            self._noise(context),
            min_share=min_share,
        )
        return context.candidates[chosen].reshape(-1, N_Z)

    def select(self, context: InfillContext) -> Array:
        estimate = self._estimate(context)
        if estimate is None:
            return GpInfill(self.config).select(context)
        return self._pick(context, estimate, MAX_POINTS, MIN_SHARE)

    def select_batch(self, context: InfillContext, k: int) -> Array:
        estimate = self._estimate(context)
        if estimate is None:
            return super().select_batch(context, k)
        return self._pick(context, estimate, k, 0.0)
