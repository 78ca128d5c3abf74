"""Stationary ARD covariance kernels written as profiles of a scaled squared distance.

Every kernel here has the form k(x, x') = s2 * f(s) with

    s = c * r2,    r2 = sum_d (x_d - x'_d)^2 / l_d^2,

where s2 is the signal variance, l_d the length scale of input d (automatic
relevance determination) and c a kernel constant folded into the distance so
that the profile f is as cheap as possible:

* Matérn 5/2 (Rasmussen & Williams 2006, eq. 4.17): c = 5,
  f(s) = (1 + sqrt(s) + s / 3) exp(-sqrt(s)),
* Matérn 3/2 (R&W eq. 4.17): c = 3, f(s) = (1 + sqrt(s)) exp(-sqrt(s)),
* squared exponential / RBF (R&W eq. 4.9 with ARD, eq. 5.1): c = 1 / 2,
  f(s) = exp(-s).

For the gradient of the marginal likelihood the kernel also returns the weight
w(s) = -2 f'(s), because with s_d = c (x_d - x'_d)^2 / l_d^2 the derivative with
respect to a log length scale is dk / d(log l_d) = s2 * w(s) * s_d (chain rule on
ds / d(log l_d) = -2 s_d). This matches scikit-learn's ``Matern(nu=2.5)`` and
``RBF`` kernel gradients with respect to ``log(length_scale)``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Profile = Callable[[NDArray[np.float64]], NDArray[np.float64]]
ProfileAndWeight = Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64]]]
Weight = Profile


@dataclass(frozen=True)
class StationaryKernel:
    """A kernel profile f(s) of the scaled squared distance s = ``distance_factor`` * r2.

    ``profile(s)`` returns f(s); ``profile_and_weight(s)`` returns (f(s), -2 f'(s));
    ``weight(s)`` -2 f'(s) alone (the length-scale terms of a gradient whose signal
    term needs no f, ``gp._gradient_at_factor``), rounded as in profile_and_weight.
    All elementwise on arrays of any shape; s >= 0 [-].
    """

    name: str
    distance_factor: float
    profile: Profile
    profile_and_weight: ProfileAndWeight
    weight: Weight


def _matern52_profile(s: NDArray[np.float64]) -> NDArray[np.float64]:
    r = np.sqrt(s)
    return (1.0 + r + s / 3.0) * np.exp(-r)


def _matern_parts(s: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(1 + r, e) with r = sqrt(s), e = exp(-r), two new arrays: the common part of the
    Matern 5/2 and 3/2 profiles and weights. float64 exp has no SIMD path below AVX-512 in numpy and
    costs ~10 ns an element (the fit's inner loop), so the passes are kept in place."""
    one_plus_r = np.sqrt(s)
    e = np.negative(one_plus_r)
    np.exp(e, out=e)
    one_plus_r += 1.0
    return one_plus_r, e


def _matern52_profile_and_weight(
    s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """f = (1 + r + s/3) e and w = (1 + r) e / 3 (:func:`_matern_parts`), in four arrays
    and nine passes, each result rounded as the textbook expression rounds it."""
    one_plus_r, e = _matern_parts(s)
    w = np.multiply(one_plus_r, e)
    w /= 3.0
    f = np.divide(s, 3.0)
    f += one_plus_r
    f *= e
    return f, w


def _matern52_weight(s: NDArray[np.float64]) -> NDArray[np.float64]:
    """w = (1 + r) exp(-r) / 3, r = sqrt(s), rounded as :func:`_matern52_profile_and_weight`."""
    one_plus_r, e = _matern_parts(s)
    one_plus_r *= e
    one_plus_r /= 3.0
    return one_plus_r


def _matern32_profile(s: NDArray[np.float64]) -> NDArray[np.float64]:
    one_plus_r, e = _matern_parts(s)
    one_plus_r *= e
    return one_plus_r


def _matern32_profile_and_weight(
    s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """f = (1 + r) e and w = -2 f'(s) = e (d/ds of (1 + r) exp(-r) is -exp(-r) / 2)."""
    one_plus_r, e = _matern_parts(s)
    return one_plus_r * e, e


def _matern32_weight(s: NDArray[np.float64]) -> NDArray[np.float64]:
    e = np.sqrt(s)
    np.negative(e, out=e)
    np.exp(e, out=e)
    return e


def _rbf_profile(s: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.exp(-s)


def _rbf_profile_and_weight(
    s: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    f = np.exp(-s)
    return f, 2.0 * f


def _rbf_weight(s: NDArray[np.float64]) -> NDArray[np.float64]:
    w = np.negative(s)
    np.exp(w, out=w)
    w *= 2.0
    return w


MATERN52 = StationaryKernel(
    "matern52", 5.0, _matern52_profile, _matern52_profile_and_weight, _matern52_weight
)
MATERN32 = StationaryKernel(
    "matern32", 3.0, _matern32_profile, _matern32_profile_and_weight, _matern32_weight
)
RBF = StationaryKernel("rbf", 0.5, _rbf_profile, _rbf_profile_and_weight, _rbf_weight)

KERNELS: dict[str, StationaryKernel] = {k.name: k for k in (MATERN52, MATERN32, RBF)}
"""Kernels by the name :class:`altraj.orchestrator.config.SurrogateConfig` uses."""
