"""Posterior function samples of the GP bank that can be evaluated anywhere.

A sample trajectory needs one *function* per GP, drawn from its posterior, that the
trimmed dynamics can call at whatever points the adaptive RK45 and the trim visit.
Pointwise sampling (a multivariate normal over a fixed set of points) cannot do
that; a weight-space prior plus a pathwise update can (Wilson et al. 2020,
"Efficiently sampling functions from Gaussian process posteriors", ICML, eq. 13):

    f_post(x) = f_prior(x) + k(x, X) (K + sigma2 I)^-1 (y - f_prior(X) - eps),
    eps ~ N(0, sigma2 I),                                           (Matheron's rule)

in the standardised units of :mod:`altraj.orchestrator.core.gp`, with

* f_prior(x) = sqrt(2 s2 / F) sum_i w_i cos(omega_i . (x / l) + b_i), w_i ~ N(0, 1),
  b_i ~ U(0, 2 pi) and omega_i drawn from the kernel's normalised spectral density
  (Rahimi & Recht 2007, "Random features for large-scale kernel machines"; Bochner's
  theorem): a standard normal for the RBF kernel exp(-r^2 / 2), and for Matérn-5/2
  the density proportional to (2 nu + |omega|^2)^-(nu + d/2), nu = 5/2 (Rasmussen &
  Williams 2006, eq. 4.15, with omega = 2 pi s and l = 1): a multivariate Student-t
  with 2 nu = 5 degrees of freedom and identity scale, i.e. omega = g / sqrt(u / 5),
  g ~ N(0, I_6), u ~ chi2_5 (Matérn-3/2 likewise with 2 nu = 3). r = |x - x'| / l is the distance of
  :mod:`altraj.orchestrator.core.kernels` (s = c r^2);
* k(x, X) the exact kernel (not its features) and (K + sigma2 I)^-1 applied by the
  fit's Cholesky factors, so the update is exact ("decoupled" sampling).

Number of features. Every sample draws its own (omega, b, w). Then f_prior has the
kernel as its covariance *exactly* in expectation over the features, and since the
update is linear in f_prior, the sampler's mean and covariance are the GP
posterior's at every set of points, whatever F (the tests check this). F only sets
how Gaussian one sample path is: given its features a path is Gaussian with the
feature kernel k_F, whose error at a pair of points has standard deviation
s2 sqrt((1 + (1 + k(2 tau)) / 2 - k(tau)^2) / F) <= s2 sqrt(1.5 / F) (R&R 2007,
Claim 1 for the variance); over the features the marginal is a Gaussian scale
mixture with excess kurtosis O(1 / F). With the default F = 1024: 3.8 % of s2 at
worst in k_F, ~1e-3 excess kurtosis at one point. A trajectory, though, sees only
the few low frequencies of a path that vary along it, so its quantiles are those of
a scale mixture of far fewer terms: measured on the long ascent (M = 200 per F,
docs/band.md, cost section) F <= 128 narrows the 5-95 % trajectory band by ~20 %
against F = 1024, beyond the Monte Carlo error; F = 256 by up to 14 %. A row costs one
(4F, 6) matrix-vector product, 4F cosines and a dot product: ~100 µs at F = 1024,
nearly all in the cosines, on top of the mean's kernel expansion (~20 µs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_CM, N_Y, N_Z
from altraj.orchestrator.core.gp import IDX_LOG_SIGNAL, GPBank
from altraj.orchestrator.core.kernels import MATERN32, MATERN52, RBF, StationaryKernel

Array = NDArray[np.float64]

DEFAULT_FEATURES = 1024
"""Random Fourier features per GP and sample (the module docstring's justification)."""
MATERN_DOF: dict[str, float] = {MATERN52.name: 5.0, MATERN32.name: 3.0}
"""Degrees of freedom 2 nu of the Student-t spectral density of each Matérn kernel."""


def spectral_frequencies(
    kernel: StationaryKernel, n_features: int, rng: np.random.Generator, n_dims: int = N_Z
) -> Array:
    """Frequencies omega (n_features, n_dims) from the normalised spectral density of
    ``kernel`` at unit length scales: E[cos(omega . tau)] = f(c |tau|^2) (Bochner).

    RBF: omega ~ N(0, I). Matérn-nu: multivariate Student-t with 2 nu degrees of freedom
    (module docstring; R&W eq. 4.15). Raises ValueError for another kernel.
    """
    g = rng.standard_normal((n_features, n_dims))
    if kernel.name == RBF.name:
        return g
    if kernel.name in MATERN_DOF:
        dof = MATERN_DOF[kernel.name]
        u = rng.chisquare(dof, size=(n_features, 1))
        return g / np.sqrt(u / dof)
    raise ValueError(f"no spectral density for kernel {kernel.name!r}")


@dataclass(frozen=True)
class FourierPrior:
    """One prior function per GP, f_j(x) = a_j sum_i w_ji cos(W_j[i] . x + b_ji), on
    unit-cube inputs x, standardised outputs (Rahimi & Recht 2007).

    ``frequencies`` (4, F, 6) are omega / l_j [1 / unit-cube unit], ``phases`` (4, F)
    [rad], ``weights`` (4, F) = a_j w_ji with a_j = sqrt(2 s2_j / F).
    """

    frequencies: Array
    phases: Array
    weights: Array

    @classmethod
    def draw(cls, bank: GPBank, n_features: int, rng: np.random.Generator) -> FourierPrior:
        """Fresh features for every GP of a fitted ``bank`` (its kernel and theta)."""
        theta = bank.theta
        omega = np.stack([spectral_frequencies(bank.kernel, n_features, rng) for _ in range(N_Y)])
        frequencies = omega * np.exp(-theta[:, None, :N_Z])
        phases = rng.uniform(0.0, 2.0 * np.pi, (N_Y, n_features))
        amplitude = np.sqrt(2.0 * np.exp(theta[:, IDX_LOG_SIGNAL]) / n_features)
        weights = amplitude[:, None] * rng.standard_normal((N_Y, n_features))
        return cls(frequencies, phases, weights)

    @property
    def n_features(self) -> int:
        return self.phases.shape[1]

    def features(self, x: Array) -> Array:
        """cos(W_j x + b_j): (m, 4, F) at unit-cube x (m, 6)."""
        n_outputs, n_features, n_dims = self.frequencies.shape
        phase = x @ self.frequencies.reshape(n_outputs * n_features, n_dims).T
        return np.cos(phase.reshape(-1, n_outputs, n_features) + self.phases)

    def __call__(self, x: Array) -> Array:
        """Prior function values (m, 4) at unit-cube x (m, 6), standardised units."""
        return np.einsum("mjf,jf->mj", self.features(np.atleast_2d(x)), self.weights)

    def kernel_estimate(self, x: Array, x2: Array) -> Array:
        """The feature kernel k_F(x, x2) = (2 / F) phi(x) . phi(x2) per GP, (4, m, k), in
        units of s2 (R&R 2007: E k_F = k / s2). For testing the feature count."""
        a, b = self.features(np.atleast_2d(x)), self.features(np.atleast_2d(x2))
        return 2.0 / self.n_features * np.einsum("mjf,kjf->jmk", a, b)


class PosteriorSample:
    """One pathwise posterior sample of all four GPs, an :class:`AeroProvider`.

    y_j(z) = y_mean_j + y_std_j (f_prior_j(x) + k_j(x, X) v_j), x the unit-cube image
    of z, v_j the Matheron weights (module docstring). The kernel term is evaluated by
    a :meth:`GPBank.with_weights` copy of the bank (its fast single-row and Cm-only
    paths); the prior term by features folded into original units:
    W_z = W / span, b_z = b + W_z . (centre - lower) mod 2 pi, c = y_std a w, and
    phase = W_z (z - centre) + b_z with centre the middle of the domain (small
    arguments: faster, more accurate cosines), so that one row is one (4F, 6)
    matrix-vector product, 4F cosines and a (4F,) x (4F, 4) product.
    """

    def __init__(self, bank: GPBank, prior: FourierPrior, weights: Array) -> None:
        self.update = bank.with_weights(weights)
        self.prior = prior
        lower, upper = (np.asarray(b, dtype=float) for b in (bank.domain.lower, bank.domain.upper))
        W = prior.frequencies / (upper - lower)  # (4, F, 6) per original unit
        self._centre = 0.5 * (lower + upper)
        b = np.mod(prior.phases + W @ (self._centre - lower), 2.0 * np.pi)  # (4, F)
        F = prior.n_features
        coef = prior.weights * bank.output_scale[:, None]  # (4, F)
        self._W = np.ascontiguousarray(W.reshape(N_Y * F, N_Z))
        self._b = b.reshape(N_Y * F)
        block = np.zeros((N_Y, F, N_Y))
        block[range(N_Y), :, range(N_Y)] = coef
        self._coef = block.reshape(N_Y * F, N_Y)  # block diagonal: prior = cos(...) @ coef
        self._W_cm = np.ascontiguousarray(W[IDX_CM])
        self._b_cm = b[IDX_CM].copy()
        self._coef_cm = coef[IDX_CM].copy()

    def _prior_rows(self, z: Array) -> Array:
        """y_std * f_prior (m, 4) at z (m, 6), original units."""
        return np.cos((z - self._centre) @ self._W.T + self._b) @ self._coef

    def evaluate(self, z: Array) -> Array:
        """AeroProvider: the sample's outputs (n, 4) at z (n, 6), original units."""
        z = np.asarray(z, dtype=float)
        if z.size == N_Z:
            row = z.reshape(N_Z)
            prior = np.cos(self._W @ (row - self._centre) + self._b) @ self._coef
            return (self.update.mean_row(row) + prior)[None, :]
        z = np.atleast_2d(z)
        return self.update.predict_mean(z) + self._prior_rows(z)

    def pitching_moment(self, z: Array) -> Array:
        """AeroProvider: the sample's Cm (n,) at z (n, 6), from the Cm GP only."""
        z = np.asarray(z, dtype=float)
        if z.size == N_Z:
            row = z.reshape(N_Z)
            prior = np.cos(self._W_cm @ (row - self._centre) + self._b_cm) @ self._coef_cm
            return self.update.pitching_moment(row) + prior
        z = np.atleast_2d(z)
        prior = np.cos((z - self._centre) @ self._W_cm.T + self._b_cm) @ self._coef_cm
        return self.update.pitching_moment(z) + prior


def matheron_weights(bank: GPBank, prior: FourierPrior, rng: np.random.Generator) -> Array:
    """v (n, 4) = (K + sigma2 I)^-1 (y - f_prior(X) - eps), standardised (Wilson et al.
    2020, eq. 13), eps_j ~ N(0, sigma2_j + jitter_j), as alpha - (K + sigma2 I)^-1
    (f_prior(X) + eps) with the fit's alpha = (K + sigma2 I)^-1 y."""
    x = bank.training_inputs
    eps = rng.standard_normal((x.shape[0], N_Y)) * np.sqrt(bank.noise_variance)
    return bank.weights - bank.solve(prior(x) + eps)


def draw_posterior_samples(
    bank: GPBank,
    n_samples: int,
    seed: int | Sequence[int] = 0,
    n_features: int = DEFAULT_FEATURES,
    banks: Sequence[GPBank] = (),
) -> list[PosteriorSample]:
    """``n_samples`` independent pathwise samples of a fitted bank, each with its own
    features; reproducible for a given ``seed`` (an int or a sequence of ints, e.g.
    (study seed, iteration)). With ``banks`` (the bank conditioned at hyperparameter
    draws, :mod:`altraj.orchestrator.core.calibration`) sample i is drawn from
    ``banks[i % len(banks)]``: samples of the hyperparameter mixture."""
    if n_samples < 1 or n_features < 1:
        raise ValueError("need at least one sample and one feature")
    children = np.random.SeedSequence(seed).spawn(n_samples)
    samples = []
    for i, child in enumerate(children):
        rng = np.random.default_rng(child)
        source = banks[i % len(banks)] if banks else bank
        prior = FourierPrior.draw(source, n_features, rng)
        samples.append(PosteriorSample(source, prior, matheron_weights(source, prior, rng)))
    return samples
