"""The Gaussian-process bank: one independent GP per output (paper Sec. 3.3, eqs. 4-8).

Each output y_j in (CD, CL, Cm, mdot_air) gets its own GP with

* inputs scaled to the unit cube by a :class:`altraj.common.domain.Domain`,
* outputs standardised by the mean and (population) standard deviation of the
  training values; the constant prior mean is therefore the sample mean of the
  training outputs (zero in standardised units), exactly scikit-learn's
  ``normalize_y=True`` convention, not the generalised-least-squares estimate,
* an anisotropic (ARD) Matérn-5/2 or RBF kernel k = s2 f(s) (see
  :mod:`altraj.orchestrator.core.kernels`) plus homoscedastic noise sigma2 I,
* hyperparameters maximising the log marginal likelihood (R&W 2006 eq. 2.30,
  paper eq. 4-5) with its analytic gradient (R&W eq. 5.9) by L-BFGS-B with
  random restarts, as scikit-learn's ``GaussianProcessRegressor`` does.

Hyperparameter vectors ("theta", one row per output) are laid out as

    theta = (log l_1, ..., log l_6, log s2, log sigma2),

with length scales l in unit-cube units and s2, sigma2 in standardised output
units. Posterior mean and variance are R&W eqs. 2.25-2.26 (paper eqs. 7-8); the
variance returned is that of the latent function (no noise term), in original
output units squared.

Predictions reuse a Cholesky factor L of K + sigma2 I and alpha = (K + sigma2 I)^-1
(y - mu), computed once per fit. The trajectory right-hand side calls the bank
one row at a time, thousands of times per trajectory, so a single row takes a
dedicated path computing all four means with a dozen numpy calls
(:meth:`GPBank.mean_row`), and the trim solve has a Cm-only path
(:meth:`GPBank.pitching_moment`); the trim calls both along the elevator axis
(:meth:`GPBank.along_delta`), which keeps the squared differences to the training
inputs between its calls and recomputes only their delta column.
:meth:`GPBank.conditioned_variance` gives the variance after adding points whose
outputs are not known yet (the pool-filling infill of DESIGN.md), by a block
Cholesky update.

Between hyperparameter re-optimisations (the update policies of
:mod:`altraj.orchestrator.core.updating`), :meth:`GPBank.update` conditions on new
points at fixed hyperparameters by growing each factor (O(n^2 k) for k points) and
:meth:`GPBank.projected_gradient` gives the likelihood gradient at the current
hyperparameters from the existing factors (O(n^2) when the bank keeps K^-1 and grows it
with the factor, :meth:`GPBank.keep_inverses`, as the ``gradient`` policy asks);
:meth:`GPBank.state_dict` is what a resumed study needs to rebuild the bank exactly.
Every batch method runs with BLAS held to :data:`BLAS_THREADS`; :meth:`GPBank.fit` fits
the four GPs in threads (``surrogate.fit_threads``, LAPACK without the GIL from
:mod:`altraj.orchestrator.core.lapack`) and ends each optimiser run by
:class:`StallRule` (docs/surrogate.md, "Re-optimisation").
"""

from __future__ import annotations

import copy
import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from functools import cache, lru_cache, wraps
from typing import Any, TypeVar, cast

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import solve_triangular
from scipy.linalg.lapack import dpotrf, dpotrs
from threadpoolctl import ThreadpoolController

from altraj.common.domain import IDX_CM, IDX_DELTA, N_Y, N_Z, Y_NAMES, Z_NAMES, Domain
from altraj.orchestrator.config import SurrogateConfig
from altraj.orchestrator.core.kernels import KERNELS, StationaryKernel
from altraj.orchestrator.core.lapack import potrf, potri, potrs, syrk_lower
from altraj.orchestrator.core.scipy_lean import (
    pairwise_sqeuclidean,
    scipy_optimize,
    sqeuclidean,
)

Array = NDArray[np.float64]

IDX_LOG_SIGNAL = N_Z
"""Index of log s2 (signal variance, standardised units) in theta."""
IDX_LOG_NOISE = N_Z + 1
"""Index of log sigma2 (noise variance, standardised units) in theta."""
N_THETA = N_Z + 2

SIGNAL_VARIANCE_BOUNDS: tuple[float, float] = (1e-5, 1e5)
"""Bounds of s2 [standardised units^2]; scikit-learn's ``ConstantKernel`` default."""
INITIAL_LENGTH_SCALE = 0.5
"""First optimiser start for every length scale [unit-cube units]."""
JITTER_START = 1e-10
"""First diagonal jitter tried when a Cholesky factorisation fails, relative to mean(diag K)."""
JITTER_TRIES = 6
"""Jitters tried, growing tenfold each, before giving up."""
_LOG_2PI = np.log(2.0 * np.pi)


# --------------------------------------------------------------------------- linear algebra


def cholesky_with_jitter(K: Array) -> tuple[Array, float]:
    """Lower Cholesky factor of the symmetric (n, n) K, adding jitter on failure.

    Returns (L, jitter) with L L^T = K + jitter I; jitter is 0 unless plain
    factorisation fails, then JITTER_START * mean(diag K) * 10^i, i = 0, 1, ...
    Raises :class:`numpy.linalg.LinAlgError` if no jitter in JITTER_TRIES helps.
    L is Fortran-ordered with zeros above the diagonal; only K's lower triangle is read.
    LAPACK runs without the GIL (:mod:`altraj.orchestrator.core.lapack`).
    """
    L = np.asfortranarray(np.tril(K))
    if potrf(L) == 0:
        return L, 0.0
    scale = JITTER_START * float(np.mean(np.diag(K)))
    for i in range(JITTER_TRIES):
        jitter = scale * 10.0**i
        L = np.asfortranarray(np.tril(K))
        _add_to_diagonal(L, jitter)
        if potrf(L) == 0:
            return L, jitter
    raise np.linalg.LinAlgError(
        f"covariance matrix not positive definite even with jitter {jitter:.3g}"
    )


def latent_moments(
    kernel: StationaryKernel,
    scale: Array,
    signal: float,
    chol: Array,
    coef: Array,
    x: Array,
    u: Array,
) -> tuple[Array, Array]:
    """One GP's posterior at unit-cube points u (m, 6) from its training inputs x (n, 6):
    the mean offset f(u, X) coef (m,) and the latent covariance s2 f(u, u) - V^T V (m, m),
    V = L^-1 s2 f(X, u), in standardised units (R&W eqs. 2.25, 2.24), with f the kernel
    profile of the scaled squared distances |scale (a - b)|^2, s2 = ``signal``, L =
    ``chol`` the lower factor of K + sigma2 I and ``coef`` = y_std s2 K^-1 y (the bank's
    eq.-7 coefficients). Shared by :meth:`GPBank.predict_output_moments` and the
    hyperparameter mixture's draws (:mod:`~altraj.orchestrator.core.stacked_gp`)."""
    cross = _profile(u, x, scale, kernel)  # (m, n)
    V = solve_triangular(chol, signal * cross.T, lower=True, check_finite=False)
    return cross @ coef, _gram(u, u, scale, signal, kernel) - V.T @ V


def _add_to_diagonal(K: Array, value: float) -> Array:
    """K + value I, in place on the square K; returns K."""
    K.flat[:: K.shape[0] + 1] += value
    return K


# --------------------------------------------------------------------------- likelihood


def squared_differences(x: Array) -> Array:
    """Per-dimension squared differences of the rows of x (n, d): (d, n * n).

    Row d holds (x_ad - x_bd)^2 for all pairs (a, b), flattened in C order, so that
    the scaled squared distances for any length scales are one matrix-vector product.
    """
    n, d = x.shape
    out = np.empty((d, n * n))
    for dim in range(d):  # row by row: no (n, n, d) temporary, no transposing copy
        row = out[dim].reshape(n, n)
        np.subtract(x[:, dim, None], x[None, :, dim], out=row)
        row *= row
    return out


@lru_cache(maxsize=2)
def _upper_layout(n: int) -> tuple[Array, Array, Array]:
    """The pairs (a, b), a <= b, of n points in row order (that of ``np.triu_indices``),
    read-only: their positions a n + b in a C-ordered (n, n) matrix (m,), the columns of
    the pairs (a, a) (n,) and the weights (m,) 1 for those, 2 for the others, so that
    sum_ab M_ab = weights . M_upper for a symmetric M, m = n (n + 1) / 2."""
    rows, cols = np.triu_indices(n)
    flat = rows * n + cols
    diagonal = np.flatnonzero(rows == cols)
    weights = np.full(flat.shape[0], 2.0)
    weights[diagonal] = 1.0
    for array in (flat, diagonal, weights):
        array.flags.writeable = False
    return flat, diagonal, weights


@dataclass(frozen=True)
class UpperPairs:
    """The squared differences of the pairs (a, b), a <= b, of n unit-cube points: what
    an LML evaluation needs of the inputs, half of :func:`squared_differences` (K and the
    gradient's D_i are symmetric, so the kernel is evaluated once per pair).

    ``sq`` (d, m) per-dimension (x_ad - x_bd)^2, m = n (n + 1) / 2, in the order of
    :func:`_upper_layout`; ``flat``, ``diagonal``, ``weights`` that layout.
    """

    n: int
    sq: Array
    flat: Array
    diagonal: Array
    weights: Array

    @classmethod
    def of(cls, sq_diff: Array | UpperPairs) -> UpperPairs:
        """From :func:`squared_differences` (d, n * n) of n points (itself if given one)."""
        if isinstance(sq_diff, UpperPairs):
            return sq_diff
        n = math.isqrt(sq_diff.shape[1])
        flat, diagonal, weights = _upper_layout(n)
        return cls(n, np.take(sq_diff, flat, axis=1), flat, diagonal, weights)


@dataclass(frozen=True)
class _Factor:
    """One GP factorised on its (standardised) training outputs.

    ``chol`` (n, n) lower Cholesky factor of K + (sigma2 + jitter) I, ``alpha`` (n,)
    = that matrix's inverse times y, ``log_marginal_likelihood`` R&W eq. 2.30 [nats];
    ``inverse`` (n, n) Fortran-ordered, whose lower triangle is (K + (sigma2 + jitter)
    I)^-1, when the bank keeps it for the gradient check (:meth:`GPBank.keep_inverses`),
    else None; its strict upper triangle holds the kernel weights of the pairs among the
    first ``weights_kept`` points that the gradient check stored there
    (:func:`_kept_pair_weights`), zero or stale elsewhere.
    """

    chol: Array
    alpha: Array
    jitter: float
    log_marginal_likelihood: float
    inverse: Array | None = None
    weights_kept: int = 0


def _factor(K: Array, noise: float, y: Array) -> _Factor:
    """Factorise K + noise I (K (n, n) overwritten) and solve for standardised y (n,)."""
    L, jitter = cholesky_with_jitter(_add_to_diagonal(K, noise))
    alpha = potrs(L, y)
    return _Factor(L, alpha, jitter, _lml(L, alpha, y))


def _lml(chol: Array, alpha: Array, y: Array) -> float:
    """R&W eq. 2.30 from the factor and weights: -y.alpha/2 - sum log diag L - n log(2 pi)/2."""
    n = y.shape[0]
    return -0.5 * float(y @ alpha) - float(np.log(np.diag(chol)).sum()) - 0.5 * n * _LOG_2PI


def _inverse_lower(chol: Array) -> Array:
    """(L L^T)^-1 from the lower factor L (n, n): a new Fortran-ordered array whose lower
    triangle is the inverse (``dpotri``, O(n^3); the strict upper triangle is L's, zero)."""
    inverse = np.array(chol, order="F")
    if potri(inverse) != 0:
        raise np.linalg.LinAlgError("dpotri: the factor is singular")
    return inverse


def _extend_inverse(inverse: Array, chol: Array, B: Array, C: Array) -> Array:
    """The inverse of the grown matrix from the old one, O(n^2 k) for k new points.

    With the grown factor [[L, 0], [B, C]] (:func:`_extend_factor`) its inverse is
    [[L^-1, 0], [-H, C^-1]] with H = C^-1 B L^-1 (k, n), so (block multiplication, as in
    Golub & Van Loan Sec. 4.2.9 for the factor itself)

        K'^-1 = [[K^-1 + H^T H, -H^T C^-1], [-C^-T H, C^-T C^-1]]
              = [[K^-1, 0], [0, 0]] + V V^T,   V = [[H^T], [-C^-T]]  (n + k, k),

    one rank-k update (``dsyrk``, lower triangle, GIL released) of the padded old
    inverse. H comes from triangular solves with the factors, not with the old
    inverse, so the new rows carry no accumulated error. ``inverse``, ``chol`` (n, n):
    the old inverse (lower triangle) and factor; B (k, n), C (k, k) the new rows of the
    factor. Returns a new (n + k, n + k) Fortran-ordered array, lower triangle
    meaningful, the rest deterministic (tests/test_gp_inverse.py: within rounding of
    a fresh ``dpotri`` of the grown factor).
    """
    n, k = chol.shape[0], C.shape[0]
    BLinv = solve_triangular(chol, B.T, lower=True, trans="T", check_finite=False).T
    V = np.empty((n + k, k), order="F")
    V[:n] = solve_triangular(C, BLinv, lower=True, check_finite=False).T
    V[n:] = -solve_triangular(C, np.eye(k), lower=True, check_finite=False).T
    grown = np.empty((n + k, n + k), order="F")
    grown[:n, :n] = inverse
    grown[n:] = 0.0
    grown[:n, n:] = 0.0
    syrk_lower(grown, V)
    return grown


def _extend_factor(
    factor: _Factor, K_cross: Array, K_new: Array, noise: float, y: Array
) -> _Factor:
    """The factor of the training set grown by k points, hyperparameters fixed: O(n^2 k).

    Block Cholesky (Golub & Van Loan, Matrix Computations, 4th ed., Sec. 4.2.9): with
    L L^T = K_11 + s I (s = noise + the factor's jitter), the grown matrix
    [[K_11, K_12], [K_21, K_22]] + s I has the factor [[L, 0], [B, C]] where
    B = K_21 L^-T and C C^T = K_22 + s I - B B^T. ``K_cross`` is K_12 (n, k), ``K_new``
    K_22 (k, k, overwritten), y (n + k,) the standardised outputs of all points.
    Raises LinAlgError when the Schur complement is not positive definite (the caller
    factorises from scratch, where jitter may help). A kept inverse grows with the
    factor (:func:`_extend_inverse`).
    """
    L = factor.chol
    n, k = L.shape[0], K_new.shape[0]
    B = solve_triangular(L, K_cross, lower=True, check_finite=False).T
    S = _add_to_diagonal(K_new - B @ B.T, noise + factor.jitter)
    C, info = dpotrf(S, lower=1, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError("the grown covariance matrix is not positive definite")
    chol = np.zeros((n + k, n + k), order="F")  # LAPACK order: no copy in dpotrs
    chol[:n, :n] = L
    chol[n:, :n] = B
    chol[n:, n:] = C
    alpha, _ = dpotrs(chol, y, lower=1)
    if factor.inverse is None:
        return _Factor(chol, alpha, factor.jitter, _lml(chol, alpha, y))
    inverse = _extend_inverse(factor.inverse, L, B, C)  # keeps the stored pair weights
    return _Factor(chol, alpha, factor.jitter, _lml(chol, alpha, y), inverse, factor.weights_kept)


def _profile(a: Array, b: Array, scale: Array, kernel: StationaryKernel) -> Array:
    """f(s) (m, k) between unit-cube rows a (m, 6) and b (k, 6); scale (6,) = sqrt(c) / l."""
    return kernel.profile(sqeuclidean(a * scale, b * scale))


def _gram(a: Array, b: Array, scale: Array, signal: float, kernel: StationaryKernel) -> Array:
    """s2 f(s) between unit-cube rows a (m, 6) and b (k, 6) (:func:`_profile`)."""
    return signal * _profile(a, b, scale, kernel)


def _training_gram(x: Array, scale: Array, signal: float, kernel: StationaryKernel) -> Array:
    """:func:`_gram` of the rows of x (n, 6) among themselves, the same K to the bit (the
    same squared distances, ``pdist``'s against ``cdist``'s, and the same profile; f(0) on
    the diagonal), with the kernel evaluated on the n (n - 1) / 2 pairs a < b only and
    mirrored row by row."""
    n = x.shape[0]
    pairs = signal * kernel.profile(pairwise_sqeuclidean(x * scale))  # pdist's order
    K = np.empty((n, n))
    start = 0
    for a in range(n - 1):  # row a of the condensed vector: the pairs (a, a + 1 .. n - 1)
        stop = start + n - 1 - a
        K[a, a + 1 :] = pairs[start:stop]
        K[a + 1 :, a] = pairs[start:stop]
        start = stop
    K.flat[:: n + 1] = signal * kernel.profile(np.zeros(1))[0]
    return K


GRADIENT_BLOCK = 1 << 18
"""Kernel entries per block of :func:`_gradient_at_factor` (2 MB a float64 array): at
n = 2000, 1 << 13, 14, 15, 16, 18 gave 109, 87, 69, 60, 54 ms of CPU per GP (the
per-block numpy calls outweigh the cache misses of larger blocks; bench decision DoE,
2026-12-21, load ~14)."""


def _gradient_at_factor(
    theta: Array, x: Array, y_standard: Array, factor: _Factor, kernel: StationaryKernel
) -> Array:
    """dL/dtheta (N_THETA,) of R&W eq. 5.9 from an existing factor (no refactorisation)
    of the unit-cube inputs x (n, 6) and standardised outputs y_standard (n,).

    dL/dtheta_i = sum_ab W_ab D_iab / 2 with W = alpha alpha^T - K^-1 (as in
    :func:`log_marginal_likelihood`), K^-1 the factor's kept inverse (else one
    ``dpotri``), K = s2 F + s I the factorised matrix (s = sigma2 + jitter).

    * log sigma2: D = sigma2 I, so the term is sigma2 (alpha.alpha - tr K^-1) / 2.
    * log s2: D = s2 F = K - s I, so sum(W D) = y.alpha - s alpha.alpha - n + s tr K^-1
      (K alpha = y, tr(K^-1 K) = n): exact, O(n), and free of the cancellation of
      summing n^2 products of size |K^-1| ~ 1/s (that sum lost 3 of 16 digits at the
      bench DoE, noise on its 1e-10 bound: docs/surrogate.md, "Gradient check").
    * log l_d: D = s2 w S_d with S_d = (x_ad - x_bd)^2 c / l_d^2; W and D are
      symmetric, so the sum runs over the upper triangle (the diagonal once, the rest
      twice), in row blocks of :data:`GRADIENT_BLOCK` entries (no (n, n) temporary),
      with sum_ab M_ab (x_ad - x_bd)^2 = sum_a x_ad^2 (M 1)_a + sum_b x_bd^2 (1^T M)_b -
      2 x_d^T M x_d, M = W w, per block. The kernel weights w of the pairs a < b off
      the blocks' diagonals are kept in the kept inverse's strict upper triangle
      (:func:`_kept_pair_weights`): between re-optimisations theta is fixed, so a check
      computes only those of the points added since the last one (half the check's
      time was the weight's exp at n = 2000).
    """
    signal, noise = np.exp(theta[IDX_LOG_SIGNAL]), np.exp(theta[IDX_LOG_NOISE])
    scale = np.sqrt(kernel.distance_factor) * np.exp(-theta[:N_Z])
    kept = factor.inverse is not None
    inverse = factor.inverse if kept else _inverse_lower(factor.chol)
    upper = inverse.T  # C-ordered view: K^-1 in its upper triangle, rows contiguous
    u, alpha, n = x * scale, factor.alpha, x.shape[0]
    rows = max(1, GRADIENT_BLOCK // n)
    pair_sums = np.zeros(N_Z)
    for i0 in range(0, n, rows):
        i1 = min(i0 + rows, n)
        b = i1 - i0
        W = np.outer(alpha[i0:i1], alpha[i0:])
        block = upper[i0:i1, i0:]
        diagonal = np.triu(block[:, :b])
        diagonal += np.triu(diagonal, 1).T
        W[:, :b] -= diagonal
        diagonal_weights = kernel.weight(sqeuclidean(u[i0:i1], u[i0:i1]))
        W[:, :b] *= diagonal_weights
        if kept and i1 > factor.weights_kept:  # for later checks, whose blocks may cut elsewhere
            strict = _strict_upper_pairs(b)
            inverse[i0:i1, i0:i1][strict] = diagonal_weights[strict]
        W[:, b:] -= block[:, b:]
        W[:, b:] *= 2.0  # the mirror image below the diagonal
        if kept:
            W[:, b:] *= _kept_pair_weights(inverse, u, i0, i1, factor.weights_kept, kernel)
        else:
            W[:, b:] *= kernel.weight(sqeuclidean(u[i0:i1], u[i1:]))
        x_rows, x_cols = x[i0:i1], x[i0:]
        pair_sums += (
            W.sum(axis=1) @ (x_rows * x_rows)
            + W.sum(axis=0) @ (x_cols * x_cols)
            - 2.0 * np.einsum("ad,ad->d", x_rows, W @ x_cols)
        )
    diag_noise = noise + factor.jitter
    trace_inverse = float(np.trace(inverse))
    alpha_sq = float(alpha @ alpha)
    grad = np.empty(N_THETA)
    grad[:N_Z] = 0.5 * signal * kernel.distance_factor * np.exp(-2.0 * theta[:N_Z]) * pair_sums
    grad[IDX_LOG_SIGNAL] = 0.5 * (
        float(y_standard @ alpha) - diag_noise * alpha_sq - n + diag_noise * trace_inverse
    )
    grad[IDX_LOG_NOISE] = 0.5 * noise * (alpha_sq - trace_inverse)
    return grad


@lru_cache(maxsize=4)
def _strict_upper_pairs(b: int) -> tuple[Array, Array]:
    """``np.triu_indices(b, 1)``, cached."""
    return np.triu_indices(b, 1)


def _kept_pair_weights(
    inverse: Array, u: Array, i0: int, i1: int, kept: int, kernel: StationaryKernel
) -> Array:
    """The kernel weights w (i1 - i0, n - i1) of the pairs (a, c), a in rows i0:i1 and c
    in i1:n, of the scaled inputs u (n, 6): a view of ``inverse``'s strict upper triangle
    (Fortran order, element (a, c), a < c; its lower triangle is K^-1 and untouched),
    where an earlier check at the same theta stored the weights of every pair a < c <
    ``kept`` (:class:`_Factor`: ``weights_kept``; those inside its blocks' diagonal
    parts too, since the blocks' size depends on n); those of the other columns are
    computed and stored here. The same values to the bit as computing them all
    (``cdist`` and the weight are elementwise in the pairs)."""
    kept_weights = inverse[i0:i1, i1:]
    start = max(kept, i1)
    if start < u.shape[0]:
        kept_weights[:, start - i1 :] = kernel.weight(sqeuclidean(u[i0:i1], u[start:]))
    return kept_weights


def log_marginal_likelihood(
    theta: Array, sq_diff: Array | UpperPairs, y: Array, kernel: StationaryKernel
) -> tuple[float, Array]:
    """Log marginal likelihood of standardised y (n,) and its gradient with respect to theta.

    L = -y^T alpha / 2 - sum log diag(chol) - n log(2 pi) / 2 (R&W eq. 2.30) and
    dL/dtheta_i = tr(W dK/dtheta_i) / 2, W = alpha alpha^T - K^-1 (R&W eq. 5.9),
    with dK/dlog l_d = s2 w s_d, dK/dlog s2 = s2 f, dK/dlog sigma2 = sigma2 I.
    ``sq_diff`` is :func:`squared_differences` of the unit-cube inputs, or its
    :class:`UpperPairs` (the optimiser's, built once per fit). Equals
    scikit-learn's ``log_marginal_likelihood(theta', eval_gradient=True)`` of a
    ``ConstantKernel * Matern/RBF + WhiteKernel`` GP with ``normalize_y=True``,
    theta' = (log s2, log l, log sigma2). Raises LinAlgError if K is singular.

    The optimiser's inner loop: W and every D_i are symmetric, so tr(W D_i) =
    sum_{a <= b} weights_ab W_ab D_iab and the kernel, its weight and W are formed on
    the m = n (n + 1) / 2 pairs a <= b only. K's pairs are scattered into the upper
    triangle of a C-ordered buffer, which is the lower triangle of its Fortran view,
    the only one LAPACK reads: K is factorised and inverted there in place (the other
    triangle is never written or read), K^-1's pairs are gathered from it, and LAPACK
    runs without the GIL so that the four GPs can fit in threads.
    """
    pairs = UpperPairs.of(sq_diff)
    n = y.shape[0]
    signal, noise = np.exp(theta[IDX_LOG_SIGNAL]), np.exp(theta[IDX_LOG_NOISE])
    length_factor = kernel.distance_factor * np.exp(-2.0 * theta[:N_Z])
    f, w = kernel.profile_and_weight(length_factor @ pairs.sq)
    buffer = np.empty((n, n))  # C order; its upper triangle is K's lower in Fortran order
    np.put(buffer, pairs.flat, signal * f)
    lower = _add_to_diagonal(buffer, noise).T  # Fortran view, lower triangle K
    if potrf(lower) != 0:  # not positive definite: start again, with jitter
        np.put(buffer, pairs.flat, signal * f)
        lower, _ = cholesky_with_jitter(_add_to_diagonal(buffer, noise).T)
    alpha = potrs(lower, y)
    lml = _lml(lower, alpha, y)
    potri(lower)  # lower triangle of K^-1: the upper of its C view, where K's pairs were
    W = np.take(np.outer(alpha, alpha), pairs.flat)
    W -= np.take(lower.T, pairs.flat)
    grad = np.empty(N_THETA)
    grad[IDX_LOG_NOISE] = 0.5 * noise * float(W[pairs.diagonal].sum())
    W *= pairs.weights
    grad[IDX_LOG_SIGNAL] = 0.5 * signal * float(W @ f)
    W *= w
    grad[:N_Z] = (0.5 * signal) * length_factor * (pairs.sq @ W)
    return lml, grad


# --------------------------------------------------------------------------- optimisation


@dataclass(frozen=True)
class FitSummary:
    """How the hyperparameters of one output were obtained.

    ``log_marginal_likelihood`` [nats] is that of the standardised outputs at
    ``theta`` (N_THETA,); ``n_evaluations`` counts likelihood evaluations over all
    optimiser starts (0 when the hyperparameters were given, see :meth:`GPBank.condition`).
    """

    output: str
    theta: Array
    log_marginal_likelihood: float
    n_evaluations: int
    warm_start: bool


def _log_bounds(config: SurrogateConfig, signal_bounds: tuple[float, float]) -> Array:
    """(N_THETA, 2) bounds of theta from the configuration."""
    bounds = np.empty((N_THETA, 2))
    bounds[:N_Z] = np.log(config.length_scale_bounds)
    bounds[IDX_LOG_SIGNAL] = np.log(signal_bounds)
    bounds[IDX_LOG_NOISE] = np.log(config.noise_bounds)
    return bounds


def _initial_theta(bounds: Array) -> Array:
    """Cold-start theta: l = INITIAL_LENGTH_SCALE, s2 = 1, sigma2 mid-bounds (log), clipped."""
    theta = np.empty(N_THETA)
    theta[:N_Z] = np.log(INITIAL_LENGTH_SCALE)
    theta[IDX_LOG_SIGNAL] = 0.0
    theta[IDX_LOG_NOISE] = bounds[IDX_LOG_NOISE].mean()
    return np.clip(theta, bounds[:, 0], bounds[:, 1])


@dataclass(frozen=True)
class StallRule:
    """When an L-BFGS-B line search has stopped resolving anything but rounding noise.

    A *stall* is an evaluation at a theta within ``step`` of the best theta found so
    far in every component [log units: relative changes of the length scales and
    variances] that improves the best LML by at most ``gain`` [nats]. On a stall the
    run restarts from the best theta with a fresh quasi-Newton memory (what L-BFGS-B
    itself does when a line search fails), and ends on a stall with no gain of more
    than ``gain`` since the previous one, or before the run has left the point it
    started from (its memory was empty: a restart would retrace it, and L-BFGS-B
    too gives up there), where L-BFGS-B would report an abnormal line-search
    termination after up to 2 x 20 evaluations.

    Why: L-BFGS-B's own tests are relative to |LML| (ftol) or on the gradient
    (gtol), and at a few hundred points both lie below the LML's rounding noise: at
    n = 500 (the bench decision DoE, noise variance on its 1e-10 bound, K's condition
    number ~1e13) moving theta by 1e-15 changes the LML by 0.01-0.04 nats near the
    optimum and by up to 1 nat on the way there, so line searches end in dozens of
    evaluations 1e-6..1e-15 apart that compare rounding errors (docs/surrogate.md,
    "Re-optimisation"). A step below 1e-4 changes no length scale or variance by more
    than 0.01 %; 1e-3 nats is a likelihood ratio of 1.001.
    """

    step: float = 1e-4
    gain: float = 1e-3


STALL_RULE = StallRule()
"""The stall rule of every fit (measured in docs/benchmarks.md, "Decision")."""


class _Stalled(Exception):
    """Raised by :class:`_Objective` to end an L-BFGS-B run (see :class:`StallRule`)."""


class _Objective:
    """-LML and its gradient of standardised y (n,) for L-BFGS-B (which minimises),
    keeping the best theta evaluated and raising :class:`_Stalled` on a stall.

    A theta where K is singular even with jitter scores +inf (as in scikit-learn). The
    best theta itself (where a restart begins) is answered from memory.
    """

    def __init__(
        self,
        sq_diff: Array | UpperPairs,
        y: Array,
        kernel: StationaryKernel,
        stall: StallRule | None,
    ) -> None:
        self.sq_diff, self.y, self.kernel, self.stall = UpperPairs.of(sq_diff), y, kernel, stall
        self.evaluations = 0
        self.best_theta: Array | None = None
        self.best_lml = -np.inf
        self._best_grad = np.zeros(N_THETA)

    def __call__(self, theta: Array) -> tuple[float, Array]:
        if self.best_theta is not None and np.array_equal(theta, self.best_theta):
            return -self.best_lml, -self._best_grad
        self.evaluations += 1
        try:
            lml, grad = log_marginal_likelihood(theta, self.sq_diff, self.y, self.kernel)
        except np.linalg.LinAlgError:
            return np.inf, np.zeros_like(theta)
        previous, near = self.best_lml, self._near_best(theta)
        if lml > previous:
            self.best_theta, self.best_lml, self._best_grad = theta.copy(), lml, grad
        if near and lml <= previous + cast(StallRule, self.stall).gain:
            raise _Stalled
        return -lml, -grad

    def in_units_of(self, sigma: float) -> Callable[[Array], tuple[float, Array]]:
        """This objective as a function of u = theta / sigma (its gradient times sigma)."""

        def scaled(u: Array) -> tuple[float, Array]:
            value, minus_grad = self(u * sigma)
            return value, minus_grad * sigma

        return scaled

    def _near_best(self, theta: Array) -> bool:
        if self.stall is None or self.best_theta is None:
            return False
        return bool(np.max(np.abs(theta - self.best_theta)) < self.stall.step)


WARM_FIRST_STEP = 1e-3
"""Largest component of the first trial step of a warm-started L-BFGS-B run, and of
each restart after a stall [log units] (:func:`_maximise_lml`): 10x the stall rule's
step, below the 1e-3..5e-3 by which 4 new points moved the optimum at n = 150-500. A
first step beyond the quasi-Newton step costs backtracking evaluations, one short of it
none (the second iteration's step, scaled by that first pair's curvature, goes the rest
of the way). Warm refits at 46 -> 50, 96 -> 100, 146 -> 150, 246 -> 250, 296 -> 300,
396 -> 400, 496 -> 500 points of the bench decision DoE took 52, 50, 43, 12, 24, 25, 18
evaluations against 65, 63, 56, 21, 47, 36, 29 with L-BFGS-B's own first step (1e-2:
72, 58, 50, 19, 30, 41, 30), their LMLs within 0.03 nats (the LML's rounding noise
there: 0.001-0.02 nats); docs/benchmarks.md, "Re-optimisation speed"."""


def _first_step_scale(objective: _Objective, x: Array, bounds: Array, step: float) -> float:
    """A power of two sigma such that L-BFGS-B on u = theta / sigma first tries a step of
    about ``step`` in theta's largest free component.

    On a problem with bounds on every variable L-BFGS-B's first iteration tries the
    whole projected steepest-descent step, -g (its Hessian model starts as the identity;
    Byrd, Lu, Nocedal & Zhu 1995, Sec. 4, and ``lnsrlb`` in scipy's lbfgsb.f). In u the
    gradient is sigma g and that step is -sigma^2 g in theta, so sigma^2 = step / |g|_inf
    (g projected: components pushing a parameter on its bound further out do not move).
    A warm start sits near the optimum, where that step is far too long (|g| ~ 10-30
    nats per log unit at n = 500 from the gradient's rounding and the components on a
    bound: its first trial moved theta by up to 3.4 and cost 3-4 backtracking
    evaluations, and so did each restart after a stall); after that first iteration the
    quasi-Newton scaling (y^T y / s^T y) makes the run independent of sigma. A power of
    two keeps u * sigma == theta to the bit, so the point the run starts from is
    answered from the objective's memory. 1 when the gradient vanishes or is not finite.
    """
    _, minus_grad = objective(x)
    grad = -minus_grad
    free = ~(((x <= bounds[:, 0]) & (grad < 0)) | ((x >= bounds[:, 1]) & (grad > 0)))
    largest = float(np.max(np.abs(grad[free]), initial=0.0))
    if not np.isfinite(largest) or largest == 0.0:
        return 1.0
    return float(2.0 ** np.round(0.5 * np.log2(step / largest)))


def _maximise_lml(
    sq_diff: Array | UpperPairs,
    y: Array,
    kernel: StationaryKernel,
    bounds: Array,
    starts: Array,
    options: dict[str, float],
    stall: StallRule | None = STALL_RULE,
    first_step: float | None = None,
) -> tuple[Array, int]:
    """Best theta evaluated over L-BFGS-B runs from each row of ``starts`` (each ending on
    scipy's tests in ``options`` or by ``stall``, see :class:`StallRule`; None: scipy's
    tests only) and the LML evaluation count. The best evaluated point, not scipy's last
    iterate: a line search that fails in rounding noise can end on a worse point than
    the one it started from. ``first_step`` [log units]: each run (and each restart
    after a stall) first tries a step of about this size (:func:`_first_step_scale`),
    for a start near the optimum; None: L-BFGS-B's own first step.
    """
    minimize = scipy_optimize("minimize", "_minimize")  # not the rest of scipy.optimize
    evaluations, best_lml, best_theta = 0, -np.inf, None
    sq_diff = UpperPairs.of(sq_diff)
    for x0 in starts:
        objective = _Objective(sq_diff, y, kernel, stall)
        x, at_last_stall = x0, -np.inf
        while True:
            sigma = (
                1.0 if first_step is None else _first_step_scale(objective, x, bounds, first_step)
            )
            try:
                minimize(
                    objective.in_units_of(sigma),
                    x / sigma,
                    jac=True,
                    method="L-BFGS-B",
                    bounds=bounds / sigma,
                    options=options,
                )
                break
            except _Stalled:
                gain = objective.best_lml - at_last_stall
                if gain <= cast(StallRule, stall).gain or np.array_equal(objective.best_theta, x):
                    break  # no gain, or no step: a restart from x would retrace this run
                x, at_last_stall = objective.best_theta, objective.best_lml
        evaluations += objective.evaluations
        if objective.best_lml > best_lml:
            best_lml, best_theta = objective.best_lml, objective.best_theta
    if best_theta is None:
        raise np.linalg.LinAlgError("the covariance matrix was singular at every optimiser start")
    return best_theta, evaluations


@cache
def _blas_threads() -> ThreadpoolController:
    """One controller per process: building one scans the loaded libraries (~2-4 ms)."""
    return ThreadpoolController()


def blas_policy() -> Any:
    """Context manager holding BLAS to :data:`BLAS_THREADS` (restored on exit): the one
    thread policy of every GP computation, for callers outside the bank's methods."""
    return _blas_threads().limit(limits=BLAS_THREADS, user_api="blas")


def fit_threads(configured: int) -> int:
    """Threads for the four GP fits: ``configured``, or for 0 one per CPU this process
    may run on (its affinity mask), at most one per output."""
    if configured > 0:
        return min(configured, N_Y)
    usable = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return max(1, min(usable or 1, N_Y))


BLAS_THREADS = 1
"""BLAS threads of every matrix operation of the bank (its one thread policy). At the
sizes of a study (n up to a few thousand, a few dozen query points) one thread is
faster on a shared 2-core machine: predict_variance took 9.7-10.4 ms per call with
OpenBLAS's two threads vs 2.8-3.0 ms with one under contention (issue 15)."""

THREADED_FIT_POINTS = 100
"""Training points from which :meth:`GPBank.fit` runs the four fits in threads. Below,
a likelihood evaluation is a few dozen GIL-holding numpy calls on small arrays, and two
threads only contend for the GIL: cold fits of the example ascent's DoE took 0.17-0.26 s
serial vs 0.28 s in 2 threads at n = 20, 0.31 vs 0.49-0.52 s at 40, 0.40-0.53 vs
0.53-0.55 s at 80, and 0.99-1.03 vs 0.82 s at 150 (wall, bit-identical thetas; 2026-12-21
20:14 UTC, load 1.9; the first fit of ``altraj study`` is at n = 20, issue 15)."""

_Method = TypeVar("_Method", bound=Callable[..., Any])
_T = TypeVar("_T")


def _blas_policy(method: _Method) -> _Method:
    """Run a bank method with BLAS held to BLAS_THREADS (restored afterwards). The
    single-row paths (mean_row, a one-row pitching_moment) do not take it: their BLAS
    calls are vector-sized and they run thousands of times per trajectory."""

    @wraps(method)
    def limited(*args: Any, **kwargs: Any) -> Any:
        with blas_policy():
            return method(*args, **kwargs)

    return cast(_Method, limited)


# --------------------------------------------------------------------------- training set


@dataclass(frozen=True)
class _TrainingSet:
    """A validated training set: z (n, 6) original and x (n, 6) unit-cube inputs,
    y_standard (n, 4) standardised outputs with their y_mean, y_std (4,) [original
    units]."""

    z: Array
    x: Array
    y_standard: Array
    y_mean: Array
    y_std: Array


def _training_set(z: Array, y: Array, domain: Domain) -> _TrainingSet:
    """Validate and prepare (z, y); ValueError naming the offending variable or output.

    The outputs are standardised with the mean and population standard deviation
    of each column, a zero std becoming 1 (scikit-learn's ``normalize_y``).
    """
    z = np.asarray(z, dtype=float)
    y = np.asarray(y, dtype=float)
    if z.ndim != 2 or z.shape[1] != N_Z:
        raise ValueError(f"training inputs must have shape (n, {N_Z}), got {z.shape}")
    if y.shape != (z.shape[0], N_Y):
        raise ValueError(f"training outputs must have shape ({z.shape[0]}, {N_Y}), got {y.shape}")
    if z.shape[0] < 2:
        raise ValueError(f"a GP needs at least 2 training points, got {z.shape[0]}")
    for names, values, kind in ((Z_NAMES, z, "input"), (Y_NAMES, y, "output")):
        for name, column in zip(names, values.T, strict=True):
            bad = np.flatnonzero(~np.isfinite(column))
            if bad.size:
                raise ValueError(
                    f"training {kind} {name} has {bad.size} non-finite value(s), "
                    f"first at row {bad[0]}: {column[bad[0]]}"
                )
    y_mean, std = y.mean(axis=0), y.std(axis=0)
    y_std = np.where(std < 10.0 * np.finfo(float).eps, 1.0, std)
    x = domain.to_unit(z)
    return _TrainingSet(z, x, (y - y_mean) / y_std, y_mean, y_std)


# --------------------------------------------------------------------------- posterior


@dataclass(frozen=True)
class _Posterior:
    """Everything prediction needs, precomputed once per fit (read-only).

    n training points; "4" runs over the outputs in Y_NAMES order.
    """

    theta: Array  # (4, N_THETA)
    factors: tuple[_Factor, ...]  # (4,)
    x: Array  # (n, 6) unit-cube training inputs
    y_standard: Array  # (n, 4) standardised training outputs
    scale: Array  # (4, 6) sqrt(distance_factor) / l: s = |scale_j * (x - x')|^2
    signal: Array  # (4,) s2, standardised units
    noise: Array  # (4,) sigma2, standardised units
    y_mean: Array  # (4,) original units
    y_std: Array  # (4,) original units
    coef: Array  # (n, 4) y_std * s2 * alpha: mean_j = y_mean_j + f_j @ coef[:, j]
    # single-row paths, on original-unit inputs: s = (z - z_train)^2 @ row_metric
    z: Array  # (n, 6) original-unit training inputs
    row_metric: Array  # (6, 4)
    row_coef: Array  # (4 n, 4) block diagonal: mean = y_mean + f.ravel() @ row_coef
    cm_metric: Array  # (6,) row_metric[:, IDX_CM]
    cm_coef: Array  # (n,) coef[:, IDX_CM]


def _mean_coefficients(alpha: Array, y_std: Array, signal: Array) -> dict[str, Array]:
    """The eq.-7 coefficients of :class:`_Posterior` from standardised weights alpha (n, 4)."""
    n = alpha.shape[0]
    coef = alpha * (y_std * signal)
    row_coef = np.zeros((n, N_Y, N_Y))
    row_coef[:, range(N_Y), range(N_Y)] = coef
    return {
        "coef": coef,
        "row_coef": row_coef.reshape(n * N_Y, N_Y),
        "cm_coef": coef[:, IDX_CM].copy(),
    }


def _posterior(
    data: _TrainingSet,
    theta: Array,
    factors: tuple[_Factor, ...],
    kernel: StationaryKernel,
    domain: Domain,
) -> _Posterior:
    scale = np.sqrt(kernel.distance_factor) * np.exp(-theta[:, :N_Z])
    signal = np.exp(theta[:, IDX_LOG_SIGNAL])
    inv_span = 1.0 / (np.asarray(domain.upper) - np.asarray(domain.lower))
    alpha = np.column_stack([factor.alpha for factor in factors])
    row_metric = np.ascontiguousarray(((scale * inv_span) ** 2).T)
    return _Posterior(
        theta=theta,
        factors=factors,
        x=data.x,
        y_standard=data.y_standard,
        scale=scale,
        signal=signal,
        noise=np.exp(theta[:, IDX_LOG_NOISE]),
        y_mean=data.y_mean,
        y_std=data.y_std,
        z=data.z,
        row_metric=row_metric,
        cm_metric=row_metric[:, IDX_CM].copy(),
        **_mean_coefficients(alpha, data.y_std, signal),
    )


# --------------------------------------------------------------------------- one row


class _DeltaLine:
    """The posterior means at one point z along the elevator axis, original units.

    The single-row paths of :class:`GPBank`: s_aj = sum_d (z_d - z_ad)^2 row_metric_dj
    is the scaled squared distance to every training point a for all four GPs in one
    product, then eq. 7 for all four as one product with the block-diagonal
    coefficients (Cm alone: ``cm_metric``, ``cm_coef``). The squared differences
    (n, 6) are kept, and a new delta recomputes only their delta column: the trim
    varies nothing else, and every number is computed by the same operations on the
    same operands as a fresh row would be, so the values are identical.
    """

    def __init__(self, post: _Posterior, profile: Callable[[Array], Array], z: Array) -> None:
        self.post, self.profile = post, profile
        self.squared = post.z - z.reshape(1, N_Z)
        self.squared *= self.squared
        self.delta = float(z.reshape(-1)[IDX_DELTA])
        """The delta [deg] the squared differences are at."""
        self._training_delta = np.ascontiguousarray(post.z[:, IDX_DELTA])

    def _squared_at(self, delta: float) -> Array:
        if delta != self.delta:
            column = self._training_delta - delta
            column *= column
            self.squared[:, IDX_DELTA] = column
            self.delta = delta
        return self.squared

    def pitching_moment(self, delta: float) -> float:
        """Cm at delta [deg]."""
        post = self.post
        f = self.profile(self._squared_at(delta) @ post.cm_metric)
        return float(post.y_mean[IDX_CM] + f @ post.cm_coef)

    def evaluate(self, delta: float) -> Array:
        """(4,) means at delta [deg]."""
        post = self.post
        f = self.profile(self._squared_at(delta) @ post.row_metric)
        return post.y_mean + f.reshape(-1) @ post.row_coef


# --------------------------------------------------------------------------- the bank


class GPBank:
    """Four independent GPs, one per output (CD, CL, Cm, mdot_air), behind one interface.

    Satisfies :class:`altraj.orchestrator.core.aero.AeroProvider`: ``evaluate`` returns the
    posterior means, ``pitching_moment`` the Cm mean. A fit replaces the posterior
    atomically; do not run two fits of one bank concurrently.

    Parameters
    ----------
    domain:
        Box mapping inputs onto the unit cube (the length scales' units).
    config:
        Kernel, cold-start restarts, bounds (length scales in unit-cube units,
        noise on the standardised noise variance) and the default warm-start policy.
    seed:
        Seeds the random optimiser restarts (reproducible per fit and output).
    warm_restarts:
        Random restarts on a warm-started fit.
    warm_ftol:
        L-BFGS-B relative LML tolerance on a warm-started fit; cold fits use
        scipy's default (2.2e-9, as scikit-learn). Every fit also ends on
        :data:`STALL_RULE`, which at a few hundred points ends it first.
    signal_variance_bounds:
        Bounds of s2 [standardised units^2].
    """

    def __init__(
        self,
        domain: Domain,
        config: SurrogateConfig | None = None,
        *,
        seed: int = 0,
        warm_restarts: int = 0,
        warm_ftol: float = 1e-7,
        signal_variance_bounds: tuple[float, float] = SIGNAL_VARIANCE_BOUNDS,
    ) -> None:
        self.domain = domain
        self.config = SurrogateConfig() if config is None else config
        self.kernel = KERNELS[self.config.kernel]
        self.seed = seed
        self.warm_restarts = warm_restarts
        self.warm_ftol = warm_ftol
        self.threads = fit_threads(self.config.fit_threads)
        """Threads fitting the four GPs concurrently (``surrogate.fit_threads``)."""
        self.bounds = _log_bounds(self.config, signal_variance_bounds)
        self._post: _Posterior | None = None
        self.fit_count = 0
        """Fits so far: seeds the next fit's random restarts, (seed, fit_count)."""
        self._factor_sizes: list[int] = []  # last full factorisation's n, then each growth's
        self.keeps_inverses = False
        """Whether every factorisation also keeps K^-1 for :meth:`projected_gradient`
        (:meth:`keep_inverses`)."""
        self._fit_order: list[int] = list(range(N_Y))  # the outputs' start order in a fit

    # ----------------------------------------------------------------- fitting

    @_blas_policy
    def fit(self, z: Array, y: Array, warm_start: bool | None = None) -> tuple[FitSummary, ...]:
        """Fit all four GPs' hyperparameters on z (n, 6), y (n, 4), original units.

        A warm start (default ``config.warm_start``; a cold one if nothing was fitted
        yet) runs L-BFGS-B from the previous hyperparameters plus ``warm_restarts``
        random starts, to ``warm_ftol``; a cold start from :func:`_initial_theta`
        plus ``config.restarts`` random starts uniform in the log bounds.
        The four GPs fit in :attr:`threads` threads (LAPACK without the GIL), each
        BLAS call held to BLAS_THREADS (as in every batch method); the result is
        the same to the bit whatever the thread count.
        Raises ValueError for fewer than 2 points or a non-finite value (naming it).
        """
        data = _training_set(z, y, self.domain)
        warm = (self.config.warm_start if warm_start is None else warm_start) and self.fitted
        if warm:
            first = np.clip(self.theta, self.bounds[:, 0], self.bounds[:, 1])
            n_random, options = self.warm_restarts, {"ftol": self.warm_ftol}
            first_step: float | None = WARM_FIRST_STEP
        else:
            first = np.tile(_initial_theta(self.bounds), (N_Y, 1))
            n_random, options, first_step = self.config.restarts, {}, None
        rng = np.random.default_rng((self.seed, self.fit_count))
        random = rng.uniform(self.bounds[:, 0], self.bounds[:, 1], (N_Y, n_random, N_THETA))
        self.fit_count += 1
        sq_diff = UpperPairs.of(squared_differences(data.x))

        def fit_output(j: int) -> tuple[Array, int, _Factor]:
            starts = np.vstack([first[j], random[j]])
            y_j = data.y_standard[:, j]
            theta_j, count = _maximise_lml(
                sq_diff, y_j, self.kernel, self.bounds, starts, options, first_step=first_step
            )
            return theta_j, count, self._factor_at(data, theta_j, j)

        threaded = data.z.shape[0] >= THREADED_FIT_POINTS
        results = self._per_output(fit_output, self._fit_order, threaded)
        counts = [count for _, count, _ in results]
        # longest first (the last fit's counts predict the next's): with 2 threads and
        # counts 11, 5, 6, 7 the wall time is that of 16 evaluations instead of 18
        self._fit_order = sorted(range(N_Y), key=lambda j: -counts[j])
        theta = np.array([theta_j for theta_j, _, _ in results])
        factors = tuple(factor for _, _, factor in results)
        return self._install(data, theta, counts, warm, factors)

    @_blas_policy
    def condition(self, z: Array, y: Array, theta: Array | None = None) -> tuple[FitSummary, ...]:
        """Condition on z (n, 6), y (n, 4) with fixed hyperparameters (no optimisation).

        ``theta`` (4, N_THETA) defaults to the current hyperparameters; the outputs
        are standardised on this y, so theta keeps its standardised meaning.
        """
        data = _training_set(z, y, self.domain)
        theta = self.theta if theta is None else np.array(theta, dtype=float)
        return self._install(data, theta.reshape(N_Y, N_THETA), [0] * N_Y, False)

    @_blas_policy
    def update(self, z: Array, y: Array) -> tuple[FitSummary, ...]:
        """Condition on z (n + k, 6), y (n + k, 4) whose first n inputs are the current
        training inputs, hyperparameters fixed, by growing each Cholesky factor by the k
        new points (:func:`_extend_factor`, O(n^2 k)) instead of refactorising (O(n^3)).

        The outputs are re-standardised on all of y, which changes the weights alpha
        (O(n^2) triangular solves) but not the factor: K + sigma2 I does not depend on
        y. The result equals :meth:`condition` at the current theta to rounding; it
        falls back to it when z does not extend the training inputs or the grown matrix
        needs more jitter than the current factor has.
        """
        post = self._state()
        data = _training_set(z, y, self.domain)
        n = post.x.shape[0]
        if data.z.shape[0] < n or not np.array_equal(data.z[:n], post.z):
            return self.condition(z, y)
        new = data.x[n:]

        def grow(j: int) -> _Factor:
            return _extend_factor(
                post.factors[j],
                _gram(post.x, new, post.scale[j], post.signal[j], self.kernel),
                _gram(new, new, post.scale[j], post.signal[j], self.kernel),
                post.noise[j],
                data.y_standard[:, j],
            )

        # serially: the same four growths in 2 threads took 0.9-1.7 s at n = 2000 against
        # 0.15 s serial (bench decision's copies, load 18, 2026-12-21; cause not found)
        try:
            factors = tuple(grow(j) for j in range(N_Y))
        except np.linalg.LinAlgError:
            return self._install(data, post.theta, [0] * N_Y, False)
        summaries = self._publish(data, post.theta, factors, [0] * N_Y, False)
        if new.shape[0]:
            self._factor_sizes.append(data.z.shape[0])
        return summaries

    def state_dict(self) -> dict[str, Any]:
        """JSON-able: what the next fit needs besides the training set (hyperparameters,
        the fit counter that seeds its restarts) and how the factors were built (the
        training-set sizes of the last full factorisation and of each growth since), so
        that :meth:`load_state` rebuilds them operation for operation; {} before a fit."""
        if not self.fitted:
            return {}
        return {
            "theta": self.theta.tolist(),
            "fit_count": self.fit_count,
            "factor_sizes": list(self._factor_sizes),
            "keeps_inverses": self.keeps_inverses,
        }

    def load_state(self, state: dict[str, Any], z: Array, y: Array) -> None:
        """Restore :meth:`state_dict` on the training set z, y whose leading rows are those
        the saved bank was built on: the bank a resumed study continues from, the same to
        the last bit as that of a study never stopped (so the same next decisions)."""
        if not state:
            return
        first, *grown = (int(n) for n in state["factor_sizes"])
        self.keeps_inverses = bool(state.get("keeps_inverses", False))
        self.condition(z[:first], y[:first], np.asarray(state["theta"], dtype=float))
        for n in grown:
            self.update(z[:n], y[:n])
        self.fit_count = int(state["fit_count"])

    def _install(
        self,
        data: _TrainingSet,
        theta: Array,
        evaluations: list[int],
        warm: bool,
        factors: tuple[_Factor, ...] | None = None,
    ) -> tuple[FitSummary, ...]:
        """Publish the posterior of every GP at theta (``factors`` at theta, or factorised
        here) on ``data`` as the bank's one factor block, and summarise."""
        if factors is None:
            factors = tuple(self._factor_at(data, theta[j], j) for j in range(N_Y))
        summaries = self._publish(data, theta, factors, evaluations, warm)
        self._factor_sizes = [data.z.shape[0]]
        return summaries

    def _factor_at(self, data: _TrainingSet, theta_j: Array, j: int) -> _Factor:
        """GP j factorised at its hyperparameters theta_j (N_THETA,) on ``data``, with its
        inverse when the bank keeps them."""
        scale = np.sqrt(self.kernel.distance_factor) * np.exp(-theta_j[:N_Z])
        K = _training_gram(data.x, scale, np.exp(theta_j[IDX_LOG_SIGNAL]), self.kernel)
        factor = _factor(K, np.exp(theta_j[IDX_LOG_NOISE]), data.y_standard[:, j])
        return self._with_inverse(factor)

    def _with_inverse(self, factor: _Factor) -> _Factor:
        if not self.keeps_inverses or factor.inverse is not None:
            return factor
        return replace(factor, inverse=_inverse_lower(factor.chol))

    @_blas_policy
    def keep_inverses(self) -> None:
        """From now on keep each GP's K^-1 next to its factor: computed once (``dpotri``,
        O(n^3), here for the current factors and at the end of every fit or
        conditioning) and grown with the factor by :meth:`update` in O(n^2 k), so that
        :meth:`projected_gradient` costs O(n^2) instead of O(n^3). For the ``gradient``
        update policy; (n, n) more memory per GP."""
        if self.keeps_inverses:
            return
        self.keeps_inverses = True
        if self._post is not None:
            factors = tuple(
                self._per_output(lambda j: self._with_inverse(self._state().factors[j]))
            )
            self._post = replace(self._post, factors=factors)

    def _publish(
        self,
        data: _TrainingSet,
        theta: Array,
        factors: tuple[_Factor, ...],
        evaluations: list[int],
        warm: bool,
    ) -> tuple[FitSummary, ...]:
        self._post = _posterior(data, theta, factors, self.kernel, self.domain)
        return tuple(
            FitSummary(name, theta[j], factors[j].log_marginal_likelihood, evaluations[j], warm)
            for j, name in enumerate(Y_NAMES)
        )

    def _per_output(
        self, work: Callable[[int], _T], order: Sequence[int] = range(N_Y), threaded: bool = True
    ) -> list[_T]:
        """``work(j)`` for the four outputs j (results in output order), in
        :attr:`threads` threads when more than one and ``threaded`` (LAPACK runs without
        the GIL, so the outputs overlap on the CPUs), started in ``order``."""
        if self.threads > 1 and threaded:
            with ThreadPoolExecutor(self.threads) as pool:
                futures = {j: pool.submit(work, j) for j in order}
                return [futures[j].result() for j in range(N_Y)]
        return [work(j) for j in range(N_Y)]

    @_blas_policy
    def projected_gradient(self) -> Array:
        """(4, N_THETA) gradient of each GP's log marginal likelihood at the current
        hyperparameters and training set [nats per log unit], from the current factors
        (one evaluation, no optimisation; O(n^2) with kept inverses, :meth:`keep_inverses`,
        else one O(n^3) ``dpotri`` per GP), with the components that push a parameter
        sitting on its bound further out set to zero (the L-BFGS-B projected gradient):
        zero at a converged fit, growing as new points pull the optimum away. With kept
        inverses the pairs' kernel weights stay stored for the next check
        (:func:`_kept_pair_weights`): the bank's factors record how many points they
        cover, the results are unchanged to the bit."""
        post = self._state()
        grad = np.array(
            self._per_output(
                lambda j: _gradient_at_factor(
                    post.theta[j], post.x, post.y_standard[:, j], post.factors[j], self.kernel
                )
            )
        )
        n = post.x.shape[0]
        stored = tuple(
            factor if factor.inverse is None else replace(factor, weights_kept=n)
            for factor in post.factors
        )
        self._post = replace(post, factors=stored)
        at_lower = post.theta <= self.bounds[:, 0] + 1e-8
        at_upper = post.theta >= self.bounds[:, 1] - 1e-8
        grad[(at_lower & (grad < 0)) | (at_upper & (grad > 0))] = 0.0
        return grad

    # ----------------------------------------------------------------- state

    @property
    def fitted(self) -> bool:
        return self._post is not None

    def _state(self) -> _Posterior:
        if self._post is None:
            raise RuntimeError("the GP bank has not been fitted")
        return self._post

    @property
    def theta(self) -> Array:
        """(4, N_THETA) hyperparameters, rows in Y_NAMES order (layout: module docstring)."""
        return self._state().theta.copy()

    @property
    def n_train(self) -> int:
        return self._state().x.shape[0]

    @property
    def output_mean(self) -> Array:
        """(4,) constant prior means = training-output means, original units."""
        return self._state().y_mean.copy()

    @property
    def output_scale(self) -> Array:
        """(4,) training-output standard deviations, original units."""
        return self._state().y_std.copy()

    @property
    def training_inputs(self) -> Array:
        """(n, 6) training inputs mapped onto the unit cube (the length scales' space)."""
        return self._state().x.copy()

    @property
    def noise_variance(self) -> Array:
        """(4,) variance on the diagonal of each factorised K: sigma2 + jitter, standardised."""
        post = self._state()
        return post.noise + np.array([factor.jitter for factor in post.factors])

    def cholesky_factor(self, j: int) -> Array:
        """(n, n) read-only lower Cholesky factor of GP j's K + (sigma2 + jitter) I, the
        one the posterior uses (standardised units)."""
        chol = self._state().factors[j].chol.view()
        chol.flags.writeable = False
        return chol

    def correlation(self, j: int, a: Array, b: Array) -> Array:
        """(m, k) prior correlation k_j / s2_j of GP j between unit-cube rows a (m, 6) and
        b (k, 6)."""
        return self._pair_profile(self._state(), a, b, j)

    @_blas_policy
    def solve(self, rhs: Array) -> Array:
        """(K_j + sigma2_j I)^-1 rhs[:, j] for every GP j: (n, 4) -> (n, 4), standardised
        units, by the fit's Cholesky factors (the weights of a pathwise sample)."""
        post = self._state()
        rhs = np.asarray(rhs, dtype=float)
        return np.column_stack(
            [dpotrs(f.chol, rhs[:, j], lower=1)[0] for j, f in enumerate(post.factors)]
        )

    @property
    def weights(self) -> Array:
        """(n, 4) standardised weights of the means: (K + sigma2 I)^-1 y after a fit, or
        those given to :meth:`with_weights`."""
        post = self._state()
        return post.coef / (post.y_std * post.signal)

    def with_weights(self, alpha: Array) -> GPBank:
        """A copy whose means are y_mean_j + y_std_j k_j(z, X) alpha[:, j] for the given
        standardised weights alpha (n, 4) instead of (K + sigma2 I)^-1 y; hyperparameters,
        factors and variances are shared. All mean paths (:meth:`mean_row`,
        :meth:`pitching_moment`, ...) then evaluate that kernel expansion: the update
        term of a pathwise posterior sample (:mod:`altraj.orchestrator.core.samples`)."""
        post = self._state()
        alpha = np.asarray(alpha, dtype=float).reshape(post.x.shape[0], N_Y)
        clone = copy.copy(self)
        clone._post = replace(post, **_mean_coefficients(alpha, post.y_std, post.signal))
        return clone

    # ----------------------------------------------------------------- means

    def mean_row(self, z: Array) -> Array:
        """Posterior means (4,) at one point z (6,) or (1, 6), original units: the fast
        path (:meth:`_DeltaLine.evaluate`)."""
        line = self.along_delta(z)
        return line.evaluate(line.delta)

    def along_delta(self, z: Array) -> _DeltaLine:
        """The posterior means along the elevator axis through the point z (6,) or
        (1, 6), original units (:class:`~altraj.orchestrator.core.aero.DeltaLine`, what
        the trim iterates on): bit for bit :meth:`mean_row` and :meth:`pitching_moment`
        of the point with its delta replaced."""
        return _DeltaLine(self._state(), self.kernel.profile, np.asarray(z, dtype=float))

    def _pair_profile(self, post: _Posterior, a: Array, b: Array, j: int) -> Array:
        """Kernel profile f of GP j between unit-cube points a (m, 6) and b (k, 6): (m, k)."""
        return _profile(a, b, post.scale[j], self.kernel)

    @_blas_policy
    def predict_mean(self, z: Array) -> Array:
        """Posterior means (m, 4) at z (m, 6), original units (R&W eq. 2.25, paper eq. 7)."""
        post = self._state()
        u = self.domain.to_unit(np.atleast_2d(z))
        return post.y_mean + np.column_stack(
            [self._pair_profile(post, u, post.x, j) @ post.coef[:, j] for j in range(N_Y)]
        )

    def evaluate(self, z: Array) -> Array:
        """AeroProvider: posterior means (n, 4) at z (n, 6); one row takes :meth:`mean_row`."""
        z = np.asarray(z, dtype=float)
        if z.size == N_Z:
            return self.mean_row(z)[None, :]
        return self.predict_mean(z)

    def pitching_moment(self, z: Array) -> Array:
        """AeroProvider: Cm posterior mean (n,) at z (n, 6), from the Cm GP only."""
        z = np.asarray(z, dtype=float)
        if z.size == N_Z:
            line = self.along_delta(z)
            return np.array([line.pitching_moment(line.delta)])
        post = self._state()
        u = self.domain.to_unit(np.atleast_2d(z))
        return post.y_mean[IDX_CM] + self._pair_profile(post, u, post.x, IDX_CM) @ post.cm_coef

    # ----------------------------------------------------------------- variances

    def _whitened_cross(self, post: _Posterior, u: Array, j: int) -> Array:
        """V = L_j^-1 k_j(X, u): (n, m), the whitened cross-covariance of GP j at u (m, 6)."""
        k = post.signal[j] * self._pair_profile(post, u, post.x, j)
        return solve_triangular(post.factors[j].chol, k.T, lower=True, check_finite=False)

    def _standard_variance(self, post: _Posterior, u: Array, j: int) -> tuple[Array, Array]:
        """(variance (m,), V (n, m)) of GP j at u, standardised units (R&W eq. 2.26)."""
        V = self._whitened_cross(post, u, j)
        return post.signal[j] - np.einsum("nm,nm->m", V, V), V

    @_blas_policy
    def predict_variance(self, z: Array) -> Array:
        """Latent posterior variances (m, 4) at z (m, 6), original units squared (eq. 8)."""
        post = self._state()
        u = self.domain.to_unit(np.atleast_2d(z))
        var = np.column_stack([self._standard_variance(post, u, j)[0] for j in range(N_Y)])
        return np.maximum(var, 0.0) * post.y_std**2

    @_blas_policy
    def predict_covariance(self, z: Array) -> Array:
        """Latent posterior covariances (4, m, m) of each GP between the rows of z (m, 6),
        original units squared (R&W eq. 2.24): s2 f(x_a, x_b) - V_a . V_b, V = L^-1 k(X, .)."""
        post = self._state()
        u = self.domain.to_unit(np.atleast_2d(z))
        return np.stack([self._output_moments(post, u, j)[1] for j in range(N_Y)])

    @_blas_policy
    def predict_output_moments(self, z: Array, j: int) -> tuple[Array, Array]:
        """Posterior mean (m,) and latent covariance (m, m) of GP ``j`` alone at the rows
        of z (m, 6), original units: column j of :meth:`predict_mean` and
        :meth:`predict_covariance`'s j-th matrix, sharing one cross-kernel k(z, X)
        (R&W eqs. 2.25 and 2.24). For mixtures whose draws weigh per output."""
        post = self._state()
        return self._output_moments(post, self.domain.to_unit(np.atleast_2d(z)), j)

    def _output_moments(self, post: _Posterior, u: Array, j: int) -> tuple[Array, Array]:
        """GP j's mean (m,) and latent covariance (m, m) at unit-cube u (m, 6), original
        units, from one cross-kernel (:meth:`predict_output_moments`)."""
        chol, coef = post.factors[j].chol, post.coef[:, j]
        offset, cov = latent_moments(
            self.kernel, post.scale[j], post.signal[j], chol, coef, post.x, u
        )
        return post.y_mean[j] + offset, cov * post.y_std[j] ** 2

    @_blas_policy
    def conditioned_variance(self, z_query: Array, z_extra: Array) -> Array:
        """Variances (m, 4) at z_query (m, 6) if z_extra (k, 6) joined the training set.

        Hyperparameters and output scale stay fixed; no outputs are needed, since
        a GP variance does not depend on them. With C the current posterior
        covariance and E the extra points (observed with noise sigma2),
        var'(q) = var(q) - C(q, E) (C(E, E) + sigma2 I)^-1 C(E, q), through the
        Cholesky factor of the (k, k) matrix: the block update of the training
        factor, not a refit. k = 0 gives :meth:`predict_variance`.
        """
        post = self._state()
        q = self.domain.to_unit(np.atleast_2d(z_query))
        e = self.domain.to_unit(np.asarray(z_extra, dtype=float).reshape(-1, N_Z))
        columns = []
        for j in range(N_Y):
            var, Vq = self._standard_variance(post, q, j)
            if e.shape[0]:
                Ve = self._whitened_cross(post, e, j)
                C_ee = post.signal[j] * self._pair_profile(post, e, e, j) - Ve.T @ Ve
                C_qe = post.signal[j] * self._pair_profile(post, q, e, j) - Vq.T @ Ve
                L_ee, _ = cholesky_with_jitter(_add_to_diagonal(C_ee, post.noise[j]))
                G = solve_triangular(L_ee, C_qe.T, lower=True, check_finite=False)
                var = var - np.einsum("km,km->m", G, G)
            columns.append(var)
        return np.maximum(np.column_stack(columns), 0.0) * post.y_std**2
