"""One output's GP at a stack of B hyperparameter vectors on one training set, all at once.

Why. The hyperparameter mixture (:mod:`~altraj.orchestrator.core.calibration`)
factorises, per output and iteration, the GP at 32 draws (their likelihoods are the
importance weights; the factors give the predictive). Conditioning one
:class:`~altraj.orchestrator.core.gp.GPBank` per draw validated the training set,
factorised all four outputs and built every prediction path of a bank each time
(~0.5 ms per draw at n = 45, most of it per-call work besides the arithmetic). Here
the scaled distances of all B vectors are one (B, 6) x (6, n(n+1)/2) product over the
lower triangle, the kernel profile one elementwise pass (the largest remaining cost:
~20 ns per pair and vector), the Cholesky factors one stacked LAPACK call
(:func:`numpy.linalg.cholesky`), and only the triangular solves loop.

Mathematics, as :meth:`GPBank.condition` and :meth:`GPBank.predict_output_moments`
(tested against both): with K_b = s2_b f(s_b) + sigma2_b I on standardised y,
L_b L_b^T = K_b, alpha_b = K_b^-1 y,

    log p(y | theta_b) = -y.alpha_b / 2 - sum log diag L_b - n log(2 pi) / 2   (R&W eq. 2.30)

and at query points u the mean y_mean + y_std s2_b f(u, X) alpha_b and the latent
covariance y_std^2 (s2_b f(u, u) - V_b^T V_b), V_b = L_b^-1 s2_b f(X, u) (R&W eqs.
2.25, 2.24; the bank's own :func:`~altraj.orchestrator.core.gp.latent_moments`). A
stack whose stacked factorisation fails is factorised one by one with the bank's
jitter ladder (:func:`~altraj.orchestrator.core.gp.cholesky_with_jitter`), so a
vector the bank would factorise with jitter gets the same jitter here. The kernel
matrix is formed by another rounding path than the bank's (a product with the
squared differences, as :func:`~altraj.orchestrator.core.gp.log_marginal_likelihood`,
instead of ``cdist``): the log-likelihoods agree to ~1e-9 relative, the importance
weights to ~1e-6 where K is near singular (noise at its 1e-10 floor).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.linalg.lapack import dpotrs

from altraj.common.domain import N_Z
from altraj.orchestrator.core.gp import (
    IDX_LOG_NOISE,
    IDX_LOG_SIGNAL,
    cholesky_with_jitter,
    latent_moments,
)
from altraj.orchestrator.core.kernels import StationaryKernel

Array = NDArray[np.float64]

_LOG_2PI = np.log(2.0 * np.pi)


@dataclass(frozen=True)
class StackedFactors:
    """One output's GP factorised at B hyperparameter vectors on standardised y (n,).

    ``theta`` (B, N_THETA); ``chol`` (B, n, n) lower factors of K_b + (sigma2_b +
    jitter_b) I; ``alpha`` (B, n) that matrix's inverse times y; ``jitter`` (B,);
    ``log_marginal_likelihood`` (B,) [nats] (R&W eq. 2.30)."""

    theta: Array
    chol: Array
    alpha: Array
    jitter: Array
    log_marginal_likelihood: Array


def factorise(theta: Array, sq_diff: Array, y: Array, kernel: StationaryKernel) -> StackedFactors:
    """The GP of standardised outputs y (n,) at every row of theta (B, N_THETA); sq_diff
    (6, n * n) the unit-cube inputs' :func:`~altraj.orchestrator.core.gp.squared_differences`.
    The kernel is evaluated on the lower triangle only (the factorisation reads no more)."""
    theta = np.atleast_2d(np.asarray(theta, dtype=float))
    b, n = theta.shape[0], y.shape[0]
    rows, cols = np.tril_indices(n)
    lower = rows * n + cols  # flat indices of the lower triangle
    s = (kernel.distance_factor * np.exp(-2.0 * theta[:, :N_Z])) @ sq_diff[:, lower]
    K = np.zeros((b, n, n))
    flat = K.reshape(b, n * n)
    flat[:, lower] = np.exp(theta[:, IDX_LOG_SIGNAL])[:, None] * kernel.profile(s)
    flat[:, :: n + 1] += np.exp(theta[:, IDX_LOG_NOISE])[:, None]
    try:
        chol, jitter = np.linalg.cholesky(K), np.zeros(b)
    except np.linalg.LinAlgError:  # one of them needs jitter: the bank's ladder, one by one
        pairs = [cholesky_with_jitter(k) for k in K]
        chol = np.stack([np.tril(L) for L, _ in pairs])
        jitter = np.array([j for _, j in pairs])
    alpha = np.stack([dpotrs(L.T, y, lower=0)[0] for L in chol])  # L.T: LAPACK order
    log_det = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
    lml = -0.5 * (alpha @ y) - log_det - 0.5 * n * _LOG_2PI
    return StackedFactors(theta, chol, alpha, jitter, lml)


def mixture_moments(
    factors: StackedFactors,
    weights: Array,
    x: Array,
    u: Array,
    y_mean: float,
    y_std: float,
    centre: Array,
    kernel: StationaryKernel,
) -> Array:
    """(m, m) sum_b w_b [C_b(u) + (mu_b(u) - centre) (mu_b(u) - centre)^T] over the rows
    b of ``factors`` with ``weights`` (B,) > 0: the mixture covariance about ``centre``
    (m,) at unit-cube points u (m, 6), original units (training inputs x (n, 6), outputs
    standardised by y_mean and y_std). Each weighted draw's mean and covariance are the
    bank's own formula (:func:`~altraj.orchestrator.core.gp.latent_moments`) on the
    stored factor."""
    total = np.zeros((u.shape[0], u.shape[0]))
    for k in np.flatnonzero(weights > 0.0):
        theta = factors.theta[k]
        scale = np.sqrt(kernel.distance_factor) * np.exp(-theta[:N_Z])
        signal = float(np.exp(theta[IDX_LOG_SIGNAL]))
        coef = (y_std * signal) * factors.alpha[k]
        offset, latent = latent_moments(kernel, scale, signal, factors.chol[k], coef, x, u)
        deviation = y_mean + offset - centre
        total += weights[k] * (latent * y_std**2 + np.outer(deviation, deviation))
    return total
