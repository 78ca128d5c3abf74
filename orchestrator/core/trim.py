"""Elevator trim: the deflection delta [deg] with Cm(h, M, alpha, delta, far, m_prop) = 0.

The trim runs at every right-hand-side evaluation, on the exact model (each Cm is an
exact call) or on the surrogate's mean of Cm, so it is built to need few calls:

* **Warm start.** Successive right-hand sides are close in state, so the previous
  delta and the previous slope dCm/ddelta (kept in a :class:`TrimState`) give a
  Newton step that is already good; further steps are secant steps. Convergence is
  superlinear: about three calls per trim, the last of which is the full evaluation.
* **Accept at an evaluated point.** A point d is accepted when its own Newton
  correction |Cm(d) / slope| is at most ``tol_deg``, so the outputs there are the
  outputs at the trimmed delta. When the next point is predicted to be the last one
  it is evaluated with ``provider.evaluate`` (all four outputs) rather than
  ``provider.pitching_moment``, which saves the separate final evaluation. A call
  is a row either way; the prediction only decides how much surrogate work is done.
* **One flight condition.** The provider is called along the elevator axis through
  the row (:func:`~altraj.orchestrator.core.aero.delta_line`), so a surrogate can keep
  what does not depend on delta between the calls of one trim.
* **Safeguard.** When a secant step leaves [lo, hi] or the sign-change bracket known
  so far, or does not converge in a few steps, Brent's method (``scipy.optimize.brentq``)
  runs on the tightest bracket found among the points already evaluated (they are
  cached, never recomputed), after evaluating the range's ends if no sign change is
  known yet. If Cm has the same sign at both ends there is no trim: :class:`TrimError`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_ALPHA, IDX_CM, IDX_DELTA, IDX_H, IDX_MACH
from altraj.orchestrator.core.aero import AeroProvider, delta_line
from altraj.orchestrator.core.scipy_lean import scipy_optimize

WARM_EVALUATIONS = 5
"""Secant evaluations tried from the warm start before falling back on Brent's method."""

ROW_NEWTON_STEPS = 8
"""Newton steps tried on all rows together (:meth:`ElevatorTrim.solve_rows`) before the
rows still open are trimmed one by one."""

FIRST_CONVERGENCE_RATIO = 0.05
"""Assumed |step_1 / step_0| when predicting whether the second point is the last: the
relative error of the carried-over slope between neighbouring right-hand sides."""


class TrimError(RuntimeError):
    """Cm does not change sign over the elevator range: the vehicle cannot be trimmed.

    Attributes hold the time [s], the flight condition row z (6,), the elevator
    range [deg] and Cm at its two ends.
    """

    def __init__(
        self,
        t: float,
        z: NDArray[np.float64],
        delta_range: tuple[float, float],
        cm_ends: tuple[float, float],
    ) -> None:
        self.t = float(t)
        self.z = np.array(z, dtype=float)
        self.delta_range = delta_range
        self.cm_ends = cm_ends
        lo, hi = delta_range
        super().__init__(
            f"no trim in delta [{lo:g}, {hi:g}] deg at t={t:.6g} s, h={z[IDX_H]:.6g} m, "
            f"M={z[IDX_MACH]:.5g}, alpha={z[IDX_ALPHA]:.5g} deg: "
            f"Cm({lo:g})={cm_ends[0]:.5g}, Cm({hi:g})={cm_ends[1]:.5g}"
        )


@dataclass
class TrimState:
    """What one trim hands to the next: the trimmed delta [deg] and dCm/ddelta [1/deg]
    there (``None`` before the first trim), plus counters for diagnostics."""

    delta_deg: float | None = None
    slope_per_deg: float | None = None
    solves: int = 0
    evaluations: int = 0  # provider rows, Cm-only and full


class _Evaluations:
    """The trim's view of the provider on one row z (1, 6), through its
    :func:`~altraj.orchestrator.core.aero.delta_line`: Cm or all outputs at a delta,
    every point cached so that a fallback never pays for it twice. z's delta column
    holds the last delta evaluated."""

    def __init__(self, provider: AeroProvider, z: NDArray[np.float64]) -> None:
        self.line = delta_line(provider, z)
        self.z = z
        self.cm: dict[float, float] = {}
        self.calls = 0

    def pitching_moment(self, delta: float) -> float:
        if delta not in self.cm:
            self.z[0, IDX_DELTA] = delta
            self.cm[delta] = self.line.pitching_moment(delta)
            self.calls += 1
        return self.cm[delta]

    def full(self, delta: float) -> NDArray[np.float64]:
        self.z[0, IDX_DELTA] = delta
        y = self.line.evaluate(delta)
        self.cm[delta] = float(y[IDX_CM])
        self.calls += 1
        return y

    def bracket(self, near: float) -> tuple[float, float] | None:
        """The sign-change interval between adjacent evaluated points closest to
        ``near`` [deg], or ``None`` if Cm has one sign at every point so far."""
        points = sorted(self.cm.items())
        brackets = [(a, b) for (a, ca), (b, cb) in pairwise(points) if ca * cb <= 0.0]
        if not brackets:
            return None
        return min(brackets, key=lambda ab: abs(0.5 * (ab[0] + ab[1]) - near))

    def slope_near(self, delta: float) -> float:
        """Secant dCm/ddelta through the two evaluated points nearest ``delta``."""
        (a, ca), (b, cb) = sorted(self.cm.items(), key=lambda p: abs(p[0] - delta))[:2]
        return (cb - ca) / (b - a)


class ElevatorTrim:
    """Solves Cm = 0 for delta in ``delta_range`` [deg] to ``tol_deg`` [deg]."""

    def __init__(
        self, provider: AeroProvider, delta_range: tuple[float, float], tol_deg: float
    ) -> None:
        self.provider = provider
        self.lo, self.hi = float(delta_range[0]), float(delta_range[1])
        self.tol = float(tol_deg)

    def solve(self, t: float, z: NDArray[np.float64], state: TrimState) -> NDArray[np.float64]:
        """Trim the single row ``z`` (1, 6) at time t [s] in place (its delta column) and
        return the provider's outputs y (4,) there; ``state`` is read and updated.

        Raises :class:`TrimError` if Cm has the same sign at both ends of the range.
        """
        ev = _Evaluations(self.provider, z)
        warm = self._warm(ev, state)
        if warm is None:
            delta, slope = self._bracketed(t, ev, state)
            y = ev.full(delta)
        else:
            delta, slope, y = warm
        state.delta_deg, state.slope_per_deg = delta, slope
        state.solves += 1
        state.evaluations += ev.calls
        return y

    def solve_rows(self, t: NDArray[np.float64], z: NDArray[np.float64], step_deg: float) -> None:
        """Trim many rows z (k, 6) at times t (k,) [s] in place (their delta column, which
        holds the starting guesses) to ``tol_deg``: Newton steps with forward-difference
        slopes (step ``step_deg`` [deg]) on all open rows together, one Cm evaluation of
        2 x (open rows) per step; a row is accepted at delta + its Newton correction once
        that correction is at most ``tol_deg`` (as :meth:`solve`). Rows that do not
        converge in :data:`ROW_NEWTON_STEPS` steps, leave the range or meet a slope a
        Newton step cannot divide by are trimmed one by one by :meth:`solve` (cold,
        bracketed). Raises :class:`TrimError` as :meth:`solve`."""
        open_rows = np.arange(len(z))
        alone: list[int] = []
        for _ in range(ROW_NEWTON_STEPS):
            rows = z[open_rows]
            shifted = rows.copy()
            shifted[:, IDX_DELTA] += step_deg
            cm = self.provider.pitching_moment(np.concatenate([rows, shifted]))
            cm0, cm1 = cm[: len(rows)], cm[len(rows) :]
            slope = (cm1 - cm0) / step_deg
            usable = np.isfinite(slope) & (slope != 0.0)
            proposal = rows[:, IDX_DELTA] - cm0 / np.where(usable, slope, 1.0)
            failed = ~usable | (proposal < self.lo) | (proposal > self.hi)
            done = ~failed & (np.abs(proposal - rows[:, IDX_DELTA]) <= self.tol)
            z[open_rows[~failed], IDX_DELTA] = proposal[~failed]
            alone.extend(open_rows[failed].tolist())
            open_rows = open_rows[~failed & ~done]
            if not len(open_rows):
                break
        for i in [*alone, *open_rows.tolist()]:
            self.solve(float(t[i]), z[i : i + 1], TrimState())

    def _warm(
        self, ev: _Evaluations, state: TrimState
    ) -> tuple[float, float, NDArray[np.float64]] | None:
        """Newton then secant steps from the previous trim: (delta, slope, y) on
        convergence, ``None`` when the safeguard must take over."""
        delta, slope = state.delta_deg, state.slope_per_deg
        if delta is None or not _usable(slope):
            return None
        delta = min(max(delta, self.lo), self.hi)
        previous: tuple[float, float] | None = None
        step_before = None
        full = False
        for _ in range(WARM_EVALUATIONS):
            y = ev.full(delta) if full else None
            cm = ev.pitching_moment(delta)  # cached when full
            if previous is not None and delta != previous[0]:
                secant = (cm - previous[1]) / (delta - previous[0])
                if _usable(secant):
                    slope = secant
            step = -cm / slope
            if abs(step) <= self.tol:
                if y is None:
                    delta = min(max(delta + step, self.lo), self.hi)
                    y = ev.full(delta)
                return delta, slope, y
            proposal = delta + step
            bracket = ev.bracket(delta)
            outside_range = not self.lo <= proposal <= self.hi
            outside_bracket = bracket is not None and not bracket[0] < proposal < bracket[1]
            if outside_range or outside_bracket:
                return None
            ratio = FIRST_CONVERGENCE_RATIO if step_before is None else abs(step / step_before)
            full = abs(step) * min(ratio, 1.0) <= self.tol
            previous, step_before, delta = (delta, cm), step, proposal
        return None

    def _bracketed(
        self, t: float, ev: _Evaluations, state: TrimState
    ) -> tuple[float, float | None]:
        """Brent's method on the tightest sign-change bracket: (delta, slope there, or
        the previous slope if the local secant is degenerate)."""
        near = state.delta_deg if state.delta_deg is not None else 0.5 * (self.lo + self.hi)
        bracket = ev.bracket(near)
        if bracket is None:
            cm_ends = (ev.pitching_moment(self.lo), ev.pitching_moment(self.hi))
            bracket = ev.bracket(near)
            if bracket is None:
                raise TrimError(t, ev.z[0], (self.lo, self.hi), cm_ends)
        brentq = scipy_optimize("brentq", "_zeros_py")  # not the rest of scipy.optimize
        root = float(brentq(ev.pitching_moment, *bracket, xtol=self.tol))
        slope = ev.slope_near(root)
        return root, (slope if _usable(slope) else state.slope_per_deg)


def _usable(slope: float | None) -> bool:
    """A slope that a Newton step can divide by."""
    return slope is not None and slope != 0.0 and math.isfinite(slope)
