"""Hyperparameter uncertainty: a Laplace posterior over each GP's log length scales and
log signal variance, and what the fit summary should warn about.

Why. With maximum-likelihood (plug-in) hyperparameters the GP predictive interval is
too narrow at the sizes a study works at: on functions drawn from a GP with known
hyperparameters (6-D Matérn-5/2, the setting of tests/test_calibration.py, 6 function
draws x 4 outputs x 100 test points each) the nominal 90 % interval held 61 % of test
values at n = 20, 74 % at n = 40, 83 % at n = 80. Scaling the variance by the mean
squared leave-one-out z-score (R&W Sec. 5.4.2) did not help (56-65 % at n = 20): the
LOO residuals are computed with the same over-confident hyperparameters. Averaging
over hyperparameters did: the Laplace mixture below held 90 %, 86 % and 87 %.

Method. At the fitted theta-hat of output j, H_j = -d2 log p(y | theta) / d theta2 by
forward differences of the analytic gradient (:func:`~altraj.orchestrator.core.gp.
log_marginal_likelihood`, step :data:`HESSIAN_STEP`), over the length scales and the
signal variance (the noise stays at its fitted value). The posterior over log theta
is approximated by N(theta-hat, H^-1) (MacKay 1992; R&W Sec. 5.2 with a flat prior),
eigenvalues of H floored at 1 / :data:`MAX_LOG_SD`^2 (directions the likelihood does
not constrain, e.g. a length scale at its upper bound, get a log-sd of
:data:`MAX_LOG_SD`: a weak prior around theta-hat, instead of an improper one). The
prior is flat in log theta inside the bounds and zero outside, so the proposal is
truncated to the bounds (rejection) and each draw weighted by likelihood / proposal
density. The predictive is the mixture over the draws; its covariance
about the plug-in mean mu-hat at points Z is

    E_s[ C_s(Z) + (mu_s(Z) - mu-hat(Z)) (mu_s(Z) - mu-hat(Z))^T ],

which is what the linearised error estimate and the band need.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, N_Z, Y_NAMES, Z_NAMES
from altraj.orchestrator.core.gp import (
    IDX_LOG_NOISE,
    N_THETA,
    GPBank,
    blas_policy,
    log_marginal_likelihood,
    squared_differences,
)
from altraj.orchestrator.core.stacked_gp import (
    StackedFactors,
    factorise,
    mixture_moments,
)

Array = NDArray[np.float64]

HESSIAN_STEP = 1e-4
"""Forward-difference step in log theta for the Hessian of the log marginal likelihood."""
PROPOSAL_WIDENING = 3.0
"""Proposal standard deviations are this multiple of the Laplace ones."""
MAX_LOG_SD = 8.0
"""Largest posterior standard deviation of a log hyperparameter: directions the
likelihood leaves flat spread over the whole bounds. Measured: 2.0 held 71 %,
4.0 83 %, 8.0 90 % at n = 20 (6 draws, tests/test_calibration.py setting)."""
BOUND_TOL = 1e-6
"""A log hyperparameter within this of a bound sits at it."""
STATIONARY_GRAD = 1.0
"""A projected log-likelihood gradient above this [nats per log unit] means the
optimiser stopped short of a stationary point."""
MAX_REJECTION_ROUNDS = 20
"""Batches of 4 x n proposal draws tried for n inside the bounds (:func:`_inside_draws`)."""
NEGLIGIBLE_WEIGHT = 1e-3
"""Draws below this importance weight (for every output) are left out of the covariance."""


def _standardised(bank: GPBank, y: Array) -> Array:
    return (np.asarray(y, dtype=float) - bank.output_mean) / bank.output_scale


@dataclass(frozen=True)
class HyperparameterMixture:
    """The fitted ``bank``'s GPs at K hyperparameter draws on its training set (z, y):
    ``factors`` per output (4 stacks of K, :class:`~altraj.orchestrator.core.stacked_gp.
    StackedFactors`), with self-normalised importance weights (K, 4) per output (each
    column sums to 1)."""

    bank: GPBank
    factors: tuple[StackedFactors, ...]
    weights: Array
    z: Array
    y: Array

    @property
    def thetas(self) -> Array:
        """(K, 4, N_THETA) the draws' hyperparameters."""
        return np.stack([f.theta for f in self.factors], axis=1)

    @property
    def effective_draws(self) -> Array:
        """(4,) effective sample size 1 / sum w^2 of each output's weights."""
        return 1.0 / np.sum(self.weights**2, axis=0)

    def resample(self, m: int, rng: np.random.Generator) -> list[GPBank]:
        """``m`` banks conditioned on the training set, each output's hyperparameters drawn by its
        weights (importance resampling): equally weighted draws of the mixture, for
        sample trajectories."""
        thetas = self.thetas  # (K, 4, N_THETA)
        picks = np.stack(
            [rng.choice(len(thetas), size=m, p=self.weights[:, j]) for j in range(N_Y)],
            axis=1,
        )
        chosen = thetas[picks, np.arange(N_Y)[None, :]]  # (m, 4, N_THETA)
        return [_conditioned(self.bank, self.z, self.y, theta) for theta in chosen]


def _conditioned(bank: GPBank, z: Array, y: Array, theta: Array) -> GPBank:
    """A copy of ``bank`` conditioned on (z, y) at theta (4, N_THETA)."""
    clone = copy.copy(bank)
    clone.condition(z, y, theta)
    return clone


def hyperparameter_mixture(
    bank: GPBank, z: Array, y: Array, n_draws: int, rng: np.random.Generator
) -> HyperparameterMixture:
    """``n_draws`` draws from the widened Laplace proposal of each GP of the fitted
    ``bank``, weighted by likelihood / proposal density (module docstring); (z, y) its
    training set, original units. BLAS is held to one thread (as the bank's fits)."""
    with blas_policy():
        return _mixture(bank, z, y, n_draws, rng)


def _inside_draws(
    centre: Array, sd: Array, V: Array, lo: Array, hi: Array, n: int, rng: np.random.Generator
) -> Array:
    """``n`` standard-normal vectors u whose proposal draws centre + (u sd) V^T lie inside
    [lo, hi]: the proposal truncated to the prior's support by rejection, so that
    likelihood / proposal density is the right importance weight (the truncation's
    normalising constant cancels in self-normalised weights). Clipping instead would
    weight a draw far outside by the proposal density where it was drawn but evaluate
    it at the bound: in a flat direction the weights then grow as exp(u^2 / 2) and a
    few extreme draws take all the weight. ``centre`` must lie inside the box; after
    :data:`MAX_REJECTION_ROUNDS` rounds the remaining rows are u = 0 (the centre)."""
    kept: list[Array] = []
    for _ in range(MAX_REJECTION_ROUNDS):
        u = rng.standard_normal((4 * n, len(centre)))
        x = centre + (u * sd) @ V.T
        kept.extend(u[np.all((x >= lo) & (x <= hi), axis=1)])
        if len(kept) >= n:
            return np.asarray(kept[:n])
    return np.vstack([np.reshape(kept, (-1, len(centre))), np.zeros((n - len(kept), len(centre)))])


def _mixture(
    bank: GPBank, z: Array, y: Array, n_draws: int, rng: np.random.Generator
) -> HyperparameterMixture:
    sq_diff = squared_differences(bank.training_inputs)
    y_std = _standardised(bank, y)
    theta = bank.theta
    lo, hi = bank.bounds[:, 0], bank.bounds[:, 1]
    free = [k for k in range(N_THETA) if k != IDX_LOG_NOISE]
    draws = np.repeat(theta[None], n_draws, axis=0)
    log_q = np.zeros((n_draws, N_Y))
    for j in range(N_Y):  # H by forward differences: the fit and one step per free parameter
        stencil = np.repeat(theta[j][None], 1 + len(free), axis=0)
        stencil[1 + np.arange(len(free)), free] += HESSIAN_STEP
        g = np.array(
            [log_marginal_likelihood(t, sq_diff, y_std[:, j], bank.kernel)[1] for t in stencil]
        )
        H = -(g[1:, free] - g[0, free]).T / HESSIAN_STEP
        w, V = np.linalg.eigh(0.5 * (H + H.T))
        sd = np.minimum(PROPOSAL_WIDENING / np.sqrt(np.maximum(w, MAX_LOG_SD**-2)), MAX_LOG_SD)
        u = _inside_draws(theta[j, free], sd, V, lo[free], hi[free], n_draws, rng)
        draws[:, j, free] = theta[j, free] + (u * sd) @ V.T
        log_q[:, j] = -0.5 * np.sum(u**2, axis=1)
    factors = tuple(factorise(draws[:, j], sq_diff, y_std[:, j], bank.kernel) for j in range(N_Y))
    log_w = np.column_stack([f.log_marginal_likelihood for f in factors]) - log_q
    log_w -= log_w.max(axis=0)
    weights = np.exp(log_w)
    snapshot = copy.copy(bank)  # a later fit of ``bank`` replaces its posterior, not this one's
    return HyperparameterMixture(snapshot, factors, weights / weights.sum(axis=0), z, y)


def mixture_covariance(bank: GPBank, mixture: HyperparameterMixture | None, z: Array) -> Array:
    """(4, m, m) covariance of the mixture predictive about ``bank``'s mean at z (m, 6),
    original units (module docstring); no mixture gives the plug-in covariance. Draw
    k's GP j is evaluated only where its weight for j is at least
    :data:`NEGLIGIBLE_WEIGHT` (weights renormalised over those)."""
    if mixture is None:
        return bank.predict_covariance(z)
    mean = bank.predict_mean(z)
    u = bank.domain.to_unit(np.atleast_2d(z))
    draws = mixture.bank  # the draws' training set and output standardisation
    x, y_mean, y_scale = draws.training_inputs, draws.output_mean, draws.output_scale
    weights = np.where(mixture.weights >= NEGLIGIBLE_WEIGHT, mixture.weights, 0.0)
    weights /= weights.sum(axis=0)
    with blas_policy():
        return np.stack(
            [
                mixture_moments(
                    mixture.factors[j],
                    weights[:, j],
                    x,
                    u,
                    y_mean[j],
                    y_scale[j],
                    mean[:, j],
                    bank.kernel,
                )
                for j in range(N_Y)
            ]
        )


def fit_warnings(bank: GPBank, gradient: Array | None = None) -> list[str]:
    """One line per output whose hyperparameters sit at a bound, or, given the bank's
    projected log-likelihood ``gradient`` (4, N_THETA) right after a re-optimisation
    (:meth:`GPBank.projected_gradient`), whose optimiser stopped off a stationary point."""
    theta, (lo, hi) = bank.theta, bank.bounds.T
    names = [f"length scale of {name}" for name in Z_NAMES[:N_Z]] + ["signal variance", "noise"]
    lines = []
    for j, output in enumerate(Y_NAMES):
        at = []
        for k, name in enumerate(names):
            if theta[j, k] <= lo[k] + BOUND_TOL:
                at.append(f"{name} at its lower bound {np.exp(lo[k]):.3g}")
            elif theta[j, k] >= hi[k] - BOUND_TOL:
                at.append(f"{name} at its upper bound {np.exp(hi[k]):.3g}")
        if gradient is not None and np.max(np.abs(gradient[j])) > STATIONARY_GRAD:
            size = float(np.max(np.abs(gradient[j])))
            at.append(f"optimiser stopped off a stationary point (|gradient| {size:.3g})")
        if at:
            lines.append(f"{output} GP: " + "; ".join(at))
    return lines
