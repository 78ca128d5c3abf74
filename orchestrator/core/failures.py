"""Failure-aware infill: which candidate points to keep away from, given the points
that failed (docs/adapters.md, "Failure-aware infill").

Applied to the candidates before any infill strategy picks among them, so it works
with every strategy. Distances are in the unit cube of the domain (each variable
scaled by its domain width, as the duplicate test of :mod:`.infill`).

* **Neighbourhood.** A candidate within ``radius`` of a failed point is never
  requested: without it a study asks again and again for points 1e-6 apart around
  a point that cannot be computed. The default 0.02 is 2 % of each domain width
  (e.g. 0.12 in Mach, 0.28 deg in alpha on the example domain): far above the
  spacing of successive requests near a failure, far below the spacing of a
  20-point initial DoE (~0.5 in 6-D).
* **Failure model.** A Nadaraya-Watson kernel estimate of the probability of
  failure, P(z) = K_f(z) / (K_f(z) + K_s(z) + eps), with K_f, K_s sums of Gaussian
  kernels of width ``bandwidth`` over the failed and the successful points (Hastie,
  Tibshirani & Friedman, *The Elements of Statistical Learning*, Sec. 6.1 and 6.6.2:
  kernel density classification). ``eps`` = 1e-3 is a prior weight of success, so
  that far from every evaluated point P -> 0: the model only steers away from
  regions where failures dominate. Candidates with P > ``threshold`` are dropped.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Z, Domain

PRIOR_SUCCESS_WEIGHT = 1e-3


def _unit(domain: Domain, z: NDArray[np.float64]) -> NDArray[np.float64]:
    z = np.asarray(z, dtype=float).reshape(-1, N_Z)
    return domain.to_unit(z) if z.shape[0] else np.empty((0, N_Z))


def _sq_distances(u: NDArray[np.float64], ref: NDArray[np.float64]) -> NDArray[np.float64]:
    return ((u[:, None, :] - ref[None, :, :]) ** 2).sum(axis=-1)


def failure_probability(
    z: NDArray[np.float64],
    failed: NDArray[np.float64],
    succeeded: NDArray[np.float64],
    domain: Domain,
    bandwidth: float,
) -> NDArray[np.float64]:
    """(m,) kernel estimate of P(fail) at the rows of ``z`` (m, 6) (module docstring)."""
    u, uf, us = _unit(domain, z), _unit(domain, failed), _unit(domain, succeeded)
    k_f = np.exp(-0.5 * _sq_distances(u, uf) / bandwidth**2).sum(axis=1)
    k_s = np.exp(-0.5 * _sq_distances(u, us) / bandwidth**2).sum(axis=1)
    return k_f / (k_f + k_s + PRIOR_SUCCESS_WEIGHT)


def avoid_mask(
    z: NDArray[np.float64],
    failed: NDArray[np.float64],
    succeeded: NDArray[np.float64],
    domain: Domain,
    *,
    radius: float,
    bandwidth: float | None,
    threshold: float = 0.5,
) -> NDArray[np.bool_]:
    """(m,) True where a candidate row of ``z`` (m, 6) must not be requested: within
    ``radius`` of a ``failed`` point, or (``bandwidth`` given) where the failure model
    puts P(fail) above ``threshold``."""
    u, uf = _unit(domain, z), _unit(domain, failed)
    if uf.shape[0] == 0 or u.shape[0] == 0:
        return np.zeros(u.shape[0], dtype=bool)
    avoid = _sq_distances(u, uf).min(axis=1) < radius**2
    if bandwidth is not None:
        avoid |= failure_probability(z, failed, succeeded, domain, bandwidth) > threshold
    return avoid
