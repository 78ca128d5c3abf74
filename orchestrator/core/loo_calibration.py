"""Leave-one-out recalibration of the GP predictive scale (issue 12).

Why. Where a GP is confidently wrong its predictive variance is too small, and no
amount of hyperparameter averaging (:mod:`~altraj.orchestrator.core.calibration`)
need see it: the variance does not depend on the observed values. Leave-one-out
(LOO) residuals of the training points do: a point the others predict badly, by
more than the predictive sd says, is direct evidence of over-confidence near it.

Closed-form LOO (Rasmussen & Williams 2006, Sec. 5.4.2, eqs. 5.10-5.12). For one GP
with K = K_f + sigma2 I on the standardised training outputs y and alpha = K^-1 y,
leaving point i out (hyperparameters fixed) gives the predictive of y_i

    mu_-i = y_i - alpha_i / [K^-1]_ii,    var_-i = 1 / [K^-1]_ii,

so the residual is r_i = alpha_i / [K^-1]_ii. Under the hyperparameter mixture (the
predictive the error estimate uses: draws k with weights w_k, covariance about the
plug-in mean) the LOO predictive of y_i is taken the same way, about the plug-in
LOO mean: residual r-hat_i, variance V_i = sum_k w_k (var^k_-i + (r^k_i - r-hat_i)^2)
(the draws' weights are those of the full training set: point i is not re-weighted
out, an approximation). The standardised LOO residual is z_i = r-hat_i / sqrt(V_i);
for a calibrated predictive E[z_i^2] = 1.

Calibrations (:data:`PREDICTIVE_CALIBRATIONS`, ``surrogate.predictive_calibration``)
turn the z_i^2 of output j into a variance factor f_j at each query point and scale
that output's covariance to D C_j D, D = diag(sqrt(f_j)) (positive semi-definite
whenever C_j is):

* ``none``: f = 1.
* ``loo-global``: f_j = mean_i z_ij^2, one factor per output (the classical
  "scale by the LOO chi^2", R&W Sec. 5.4.2 applied to the predictive scale).
* ``loo-local``: f_j(u) = (1 + sum_i c_j(u, x_i) z_ij^2) / (1 + sum_i c_j(u, x_i)),
  a Nadaraya-Watson average of z^2 weighted by GP j's own prior correlation c_j
  between the query and each training point, shrunk to 1 by one pseudo-point: over
  a region where the nearby points are predicted worse than claimed the factor
  grows, where they are predicted better it shrinks, far from all points it is 1.
  With the fitted length scales (several at their bound of 100) the correlations are
  nearly uniform over a trajectory: measured, the factor at the first 30 % of the
  flight's nodes is within ~15 % of that at the rest, so this is nearly ``loo-global``.
* ``loo-kriging``: the same average with weights rho_i^2(u), the share of the query's
  leave-i-out variance that y_i resolves (:func:`_explained_shares`): the kriging
  weights screen distant points, so the factor is local even at long length scales
  (measured on the example ascent, CD: early-flight nodes 0.9-2.6, the rest 0.3-0.6
  at n = 34-46).
* ``prequential``: f_j = (1 + sum_{i >= n0} z_ij^2) / (1 + n - n0) with z_i the
  one-step-ahead (prequential, Dawid 1984) residual of training point i predicted from
  the points before it in training order (:func:`_innovations_of_factor`), for the
  points after the initial design (n0 = ``infill.initial_points``): the points chosen
  along the trajectories, each scored out of sample (the hyperparameters are still
  those fitted on all points). Under the mixture as for LOO.

Measured (docs/band.md, "Leave-one-out recalibration", 20 seeds per scenario): none of
the three brings the early-flight coverage up, because the training points' LOO
residuals are not where the trajectory is confidently wrong (the mixture's mean LOO
z^2 is mostly 0.1-0.9 while the early nodes' CD errors are 1.3-3.4 sd): ``loo-
global`` and ``loo-local`` shrink the estimate and lose 4-13 coverage points,
``loo-kriging`` changes every cell by under 2 points. ``prequential`` (docs/band.md,
"Noise of the coverage figures", held-out seeds 10-29) shrinks too: the points chosen
along the trajectories are predicted better than the mixture claims (mean z^2 < 1),
while the trajectory's error before the stagnation point is 2.4x its estimated
variance (example ascent), so it loses 12 points there. The default is ``none``.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotri, dpotrs

from altraj.common.domain import N_Y
from altraj.orchestrator.core.calibration import NEGLIGIBLE_WEIGHT, HyperparameterMixture
from altraj.orchestrator.core.gp import IDX_LOG_SIGNAL, GPBank
from altraj.orchestrator.core.registry import Registry

Array = NDArray[np.float64]


def _loo_of_factor(chol: Array, alpha: Array) -> tuple[Array, Array]:
    """(residual r (n,), variance (n,)) of the closed-form LOO from the lower Cholesky
    factor (n, n) of K and alpha = K^-1 y (module docstring, R&W eq. 5.12):
    r_i = alpha_i / [K^-1]_ii, var_-i = 1 / [K^-1]_ii, diag K^-1 by LAPACK dpotri."""
    inv, info = dpotri(np.asfortranarray(chol), lower=1)
    if info != 0:
        raise np.linalg.LinAlgError("singular Cholesky factor")
    inv_diag = np.diag(inv).copy()
    return alpha / inv_diag, 1.0 / inv_diag


def _plug_in_loo(bank: GPBank, j: int) -> tuple[Array, Array]:
    """:func:`_loo_of_factor` of the bank's GP j, from its own factor and weights."""
    return _loo_of_factor(bank.cholesky_factor(j), bank.weights[:, j])


def loo_moments(bank: GPBank) -> tuple[Array, Array]:
    """(residual r (n, 4), variance (n, 4)) of the closed-form leave-one-out predictive of
    every training point and output at the bank's hyperparameters, standardised units
    (module docstring); alpha is the bank's own weights."""
    pairs = [_plug_in_loo(bank, j) for j in range(N_Y)]
    return np.column_stack([r for r, _ in pairs]), np.column_stack([v for _, v in pairs])


FactorResiduals = Callable[[Array, Array], tuple[Array, Array]]
"""(residual (n,), variance (n,)) of every training point from a GP's lower Cholesky
factor and alpha: :func:`_loo_of_factor` or :func:`_innovations_of_factor`."""


def _z_squared(
    mixture: HyperparameterMixture | None,
    j: int,
    plug_in: tuple[Array, Array],
    of_factor: FactorResiduals,
) -> Array:
    """(n,) squared standardised residuals of output j, given the plug-in GP's (residual,
    variance) of that output by ``of_factor``: against the plug-in variance (``mixture``
    None), or against the mixture's spread about the plug-in residual, each draw's GP j
    scored by ``of_factor`` on its own factor where its weight for j counts."""
    residual, variance = plug_in
    if mixture is None:
        return residual**2 / variance
    weights = np.where(mixture.weights[:, j] >= NEGLIGIBLE_WEIGHT, mixture.weights[:, j], 0.0)
    weights /= weights.sum()
    draws = mixture.factors[j]
    spread = np.zeros_like(variance)
    for k in np.flatnonzero(weights > 0.0):
        r_k, var_k = of_factor(draws.chol[k], draws.alpha[k])
        spread += weights[k] * (var_k + (r_k - residual) ** 2)
    return residual**2 / spread


def loo_z_squared(
    bank: GPBank,
    mixture: HyperparameterMixture | None,
    plug_in: tuple[Array, Array] | None = None,
) -> Array:
    """(n, 4) squared standardised LOO residuals z^2 of the predictive the error estimate
    uses: the plug-in GP (``mixture`` None) or the hyperparameter mixture about the
    plug-in mean, each draw's GP j only where its weight for j counts (module
    docstring; the draws' weights as :func:`~altraj.orchestrator.core.calibration.
    mixture_covariance` uses them). ``plug_in``: :func:`loo_moments` of the bank, if
    already computed."""
    residual, variance = loo_moments(bank) if plug_in is None else plug_in
    return np.column_stack(
        [
            _z_squared(mixture, j, (residual[:, j], variance[:, j]), _loo_of_factor)
            for j in range(N_Y)
        ]
    )


class PredictiveCalibration(ABC):
    """Rescales the surrogate outputs' error covariance at query points (a registered
    piece: ``surrogate.predictive_calibration``). ``initial_points``: how many of the
    bank's first training points are the initial design (``infill.initial_points``;
    the rest were chosen along trajectories), for calibrations that tell them apart."""

    name: str

    def __init__(self, initial_points: int = 0) -> None:
        self.initial_points = initial_points

    @abstractmethod
    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        """(4, m) variance factors of each output at z (m, 6), original units; None: 1."""

    def calibrate(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array, covariance: Array
    ) -> Array:
        """``covariance`` (4, m, m) at z rescaled to D C_j D, D = diag(sqrt(f_j))."""
        factors = self.variance_factors(bank, mixture, z)
        if factors is None:
            return covariance
        root = np.sqrt(factors)
        return covariance * root[:, :, None] * root[:, None, :]


PREDICTIVE_CALIBRATIONS: Registry[PredictiveCalibration] = Registry("predictive calibration")


@PREDICTIVE_CALIBRATIONS.register("none")
class NoCalibration(PredictiveCalibration):
    """The predictive as it is."""

    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        return None


@PREDICTIVE_CALIBRATIONS.register("loo-global")
class GlobalLooCalibration(PredictiveCalibration):
    """One factor per output: the mean LOO z^2 of its training points."""

    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        mean = loo_z_squared(bank, mixture).mean(axis=0)
        return np.repeat(mean[:, None], len(z), axis=1)


@PREDICTIVE_CALIBRATIONS.register("loo-local")
class LocalLooCalibration(PredictiveCalibration):
    """A factor per output and query point: the LOO z^2 of the training points averaged
    with GP j's own prior correlation to the query, shrunk to 1 by one pseudo-point."""

    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        z2 = loo_z_squared(bank, mixture)
        u, x = bank.domain.to_unit(np.atleast_2d(z)), bank.training_inputs
        out = np.empty((N_Y, len(u)))
        for j in range(N_Y):
            c = bank.correlation(j, u, x)  # (m, n)
            out[j] = (1.0 + c @ z2[:, j]) / (1.0 + c.sum(axis=1))
        return out


def _explained_shares(bank: GPBank, j: int, u: Array, loo_variance: Array | None = None) -> Array:
    """(m, n) share rho^2 of the leave-i-out variance of GP j at each query u that y_i
    resolves: with a = K^-1 k(X, u) (the kriging weights of the full fit) the full
    posterior is the leave-i-out one conditioned on y_i, so a_i = Cov_-i(f(u), y_i) /
    var_-i(y_i) and var_-i(f(u)) = var(f(u)) + a_i^2 var_-i(y_i), hence
    rho_i^2 = a_i^2 var_-i / (var + a_i^2 var_-i) (R&W eq. 5.12 and the block inverse).
    ``loo_variance`` (n,): the plug-in LOO variances of output j, if already computed."""
    if loo_variance is None:
        _, loo_variance = _plug_in_loo(bank, j)
    signal = np.exp(bank.theta[j, IDX_LOG_SIGNAL])
    k_u = signal * bank.correlation(j, bank.training_inputs, u)  # (n, m)
    a = dpotrs(bank.cholesky_factor(j), k_u, lower=1)[0]
    var = np.maximum(signal - np.einsum("nm,nm->m", k_u, a), 0.0)
    explained = a**2 * loo_variance[:, None]
    total = np.maximum(var[None, :] + explained, np.finfo(float).tiny)  # 0 / 0 -> 0
    return (explained / total).T


@PREDICTIVE_CALIBRATIONS.register("loo-kriging")
class KrigingLooCalibration(PredictiveCalibration):
    """A factor per output and query point: the LOO z^2 of the training points averaged
    with the share of the query's leave-i-out variance each point resolves, shrunk to 1
    by one pseudo-point."""

    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        plug_in = loo_moments(bank)
        z2 = loo_z_squared(bank, mixture, plug_in)
        u = bank.domain.to_unit(np.atleast_2d(z))
        out = np.empty((N_Y, len(u)))
        for j in range(N_Y):
            w = _explained_shares(bank, j, u, plug_in[1][:, j])  # (m, n)
            out[j] = (1.0 + w @ z2[:, j]) / (1.0 + w.sum(axis=1))
        return out


def _innovations_of_factor(chol: Array, alpha: Array) -> tuple[Array, Array]:
    """(residual (n,), variance (n,)) of each training point's prediction from the points
    before it in training order (the prequential or one-step-ahead predictive, fixed
    hyperparameters), from the lower Cholesky factor L of K and alpha = K^-1 y: with
    v = L^-1 y = L^T alpha the innovations, y_i - E[y_i | y_<i] = L_ii v_i and
    Var[y_i | y_<i] = L_ii^2 (the Cholesky factor is the sequential conditioning;
    e.g. R&W Sec. 5.4.2 and A.2, Gelman et al., BDA 3rd ed., Sec. 7.2)."""
    d = np.diag(chol)
    return d * (chol.T @ alpha), d**2


def prequential_z_squared(bank: GPBank, mixture: HyperparameterMixture | None) -> Array:
    """(n, 4) squared standardised one-step-ahead residuals of every training point under
    the predictive the error estimate uses (:func:`_innovations_of_factor`; under the
    mixture about the plug-in residual, as :func:`loo_z_squared` does for LOO)."""
    return np.column_stack(
        [
            _z_squared(
                mixture,
                j,
                _innovations_of_factor(bank.cholesky_factor(j), bank.weights[:, j]),
                _innovations_of_factor,
            )
            for j in range(N_Y)
        ]
    )


@PREDICTIVE_CALIBRATIONS.register("prequential")
class PrequentialCalibration(PredictiveCalibration):
    """One factor per output: the mean squared one-step-ahead z-score of the points chosen
    along trajectories (training points after the initial design, each predicted from
    the points before it), shrunk to 1 by one pseudo-point."""

    def variance_factors(
        self, bank: GPBank, mixture: HyperparameterMixture | None, z: Array
    ) -> Array | None:
        z2 = prequential_z_squared(bank, mixture)[self.initial_points :]
        factor = (1.0 + z2.sum(axis=0)) / (1.0 + len(z2))
        return np.repeat(factor[:, None], len(z), axis=1)
