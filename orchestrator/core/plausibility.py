"""The plausibility gate: is a finite result of the exact code believable?

Two checks, both pure (no I/O), applied by the study loop before a result enters the
DoE (docs/adapters.md, "Plausibility gate"):

* **bounds**, per output: a value outside [lo, hi] is rejected (``implausible``);
* **outlier**, against the current surrogate: an output more than ``sigma`` predictive
  standard deviations from the GP mean is suspect (re-evaluated once or quarantined,
  per policy, by the loop).

Default bounds (used where the study config leaves one unset), for y = (CD, CL, Cm,
mdot_air) with coefficients on q S (Cm on q S c):

* |CD|, |CL|, |Cm| <= 5. No surface of a body in hypersonic flow carries a pressure
  coefficient above the stagnation value, Cp_max = 1.84 for gamma = 1.4 as M -> inf
  and below 2 at every Mach number (modified Newtonian theory; Anderson, *Hypersonic
  and High-Temperature Gas Dynamics*, 2nd ed., Sec. 3.2-3.3): a force on q S above
  2 needs a projected area above S. The factor 2.5 on that covers vehicles whose
  reference area is smaller than their projected area, and the net thrust in CD
  (drag minus thrust). A code returning 1e6 or 1e30 is caught; a factor-of-two error
  is the outlier check's job.
* 0 <= mdot_air <= rho V S at the densest, fastest corner of the domain (lowest
  altitude, highest Mach; US76 density and speed of sound): an inlet cannot swallow
  more than the free stream through a tube of the vehicle's reference (planform)
  area S, which is larger than any air-breather's inlet capture area.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from altraj.common.atmosphere import atmosphere
from altraj.common.domain import IDX_H, IDX_MACH, N_Y, Y_NAMES, Domain

COEFFICIENT_LIMIT = 5.0  # 2.5 x the Newtonian stagnation Cp bound of 2 (module docstring)
_SLACK = 1e-9  # relative to a bound's span: rounding just outside a bound is not garbage


@dataclass(frozen=True)
class OutputBounds:
    """[lo, hi] of each output (4,), in the units of y."""

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]

    def violation(self, y: NDArray[np.float64]) -> str | None:
        """Why ``y`` (4,) lies outside the bounds (one line), or None."""
        y = np.asarray(y, dtype=float)
        slack = _SLACK * (self.hi - self.lo)
        bad = (y < self.lo - slack) | (y > self.hi + slack)
        if not bad.any():
            return None
        parts = [
            f"{Y_NAMES[j]} = {y[j]:.6g} outside [{self.lo[j]:.6g}, {self.hi[j]:.6g}]"
            for j in np.flatnonzero(bad)
        ]
        return "implausible: " + "; ".join(parts)


def default_bounds(domain: Domain, reference_area_m2: float) -> OutputBounds:
    """The physics defaults of the module docstring for this domain and vehicle."""
    air = atmosphere(domain.lower[IDX_H])
    v_max = domain.upper[IDX_MACH] * air.speed_of_sound_m_s
    mdot_max = air.density_kg_m3 * v_max * reference_area_m2
    c = COEFFICIENT_LIMIT
    return OutputBounds(np.array([-c, -c, -c, 0.0]), np.array([c, c, c, mdot_max]))


def bounds_with_overrides(
    defaults: OutputBounds, overrides: tuple[tuple[float, float] | None, ...]
) -> OutputBounds:
    """``defaults`` with each output's (lo, hi) replaced where ``overrides`` gives one."""
    if len(overrides) != N_Y:
        raise ValueError(f"need {N_Y} overrides (None to keep a default), got {len(overrides)}")
    lo, hi = defaults.lo.copy(), defaults.hi.copy()
    for j, pair in enumerate(overrides):
        if pair is not None:
            lo[j], hi[j] = pair
    return OutputBounds(lo, hi)


def outlier_reason(
    y: NDArray[np.float64],
    mean: NDArray[np.float64],
    variance: NDArray[np.float64],
    sigma: float,
) -> str | None:
    """Why ``y`` (4,) is an outlier against a predictive ``mean`` and ``variance`` (4,)
    (more than ``sigma`` standard deviations away in some output), or None.

    A variance of 0 (a GP interpolating exactly) makes any difference an outlier; the
    loop re-evaluates before it believes that (policy ``reevaluate``)."""
    y, mean = np.asarray(y, dtype=float), np.asarray(mean, dtype=float)
    std = np.sqrt(np.maximum(np.asarray(variance, dtype=float), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.abs(y - mean) / std
    score = np.where(y == mean, 0.0, score)
    j = int(np.argmax(score))
    if not score[j] > sigma:
        return None
    return (
        f"outlier: {Y_NAMES[j]} = {y[j]:.6g} is {score[j]:.3g} predictive standard "
        f"deviations from the surrogate's {mean[j]:.6g} (limit {sigma:g})"
    )
