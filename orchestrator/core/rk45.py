"""Dormand-Prince 5(4) with FSAL, step-size control identical to scipy's ``RK45``.

Why our own instead of ``scipy.integrate.solve_ivp``:

* **z at every step for free.** The right-hand side returns ``(dy/dt, aux)``; with
  FSAL the last stage of an accepted step is the derivative at the new point, so its
  ``aux`` (for the trajectory: the aero input z with the trimmed elevator) is the
  value at every accepted step t_k, with no extra aero call. solve_ivp discards it.
* **Our counters and our state.** Trim warm start and call counts stay in the
  dynamics object; nothing is re-evaluated behind our back.
* **Lower overhead per step** than solve_ivp's generic machinery, and room for a
  batched / ensemble variant later (trajectory error bars).

The numerics follow scipy (``scipy/integrate/_ivp/rk.py`` and ``common.py``,
scipy 1.17) operation for operation, so that accepted step times agree to rounding:
tableau of Dormand & Prince (J. Comput. Appl. Math. 6(1), 1980), dense output of
Shampine (Math. Comp. 46(173), 1986); error norm RMS(err / (atol + rtol max(|y|,
|y_new|))); factor safety * norm^(-1/5) limited to [0.2, 10], no growth right after
a rejection; initial step of Hairer, Norsett & Wanner (Solving ODEs I, Sec. II.4).
Only forward integration (t_final > t0) is supported.

Terminal events are guard functions g(t, y) >= 0 that must hold while integrating.
They are checked at accepted steps; when one becomes negative its crossing is
located on the step's dense output, and the integration ends there.

Boundaries are regions where fun itself cannot be evaluated (for the trajectory: the
elevator cannot trim, :class:`~altraj.orchestrator.core.trim.TrimError`). An exception
of a ``boundary`` type raised at any Runge-Kutta stage of an attempt is treated as a
rejected step: the step is halved and retried, so the integration creeps up to the
boundary by bisection on the step size and ends at an accepted step within
``boundary_tol`` [s] of the first time fun fails (status "boundary").

Every accepted step keeps its dense output, so :class:`Solution` carries a
:class:`DenseSolution`: the continuous solution y(t) at any t in [t0, t_end].
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

RHS = Callable[[float, NDArray[np.float64]], tuple[NDArray[np.float64], Any]]
"""fun(t, y) -> (dy/dt (n,), aux): the derivative and anything to keep with it."""
Guard = Callable[[float, NDArray[np.float64]], float]
"""g(t, y): the integration may go on while g >= 0 (NaN counts as failed)."""

SAFETY = 0.9
MIN_FACTOR = 0.2
MAX_FACTOR = 10.0
ERROR_EXPONENT = -1.0 / 5.0  # -1 / (error estimator order 4 + 1)
EPS = float(np.finfo(float).eps)
# Absolute step floor of :func:`integrate`, as a fraction of the whole span: near t = 0
# ten spacings of floats at t is ~1e-322 s, so a stiff or garbage right-hand side
# could shrink the step forever (issue 16 saw h ~ 4e-24 s at t ~ 2e-18 s, 100 % CPU).
MIN_STEP_FRACTION = 1e-12

# Dormand-Prince 5(4) tableau, written as in scipy so that the floats are identical.
C = np.array([0, 1 / 5, 3 / 10, 4 / 5, 8 / 9, 1])
A = np.array(
    [
        [0, 0, 0, 0, 0],
        [1 / 5, 0, 0, 0, 0],
        [3 / 40, 9 / 40, 0, 0, 0],
        [44 / 45, -56 / 15, 32 / 9, 0, 0],
        [19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729, 0],
        [9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656],
    ]
)
B = np.array([35 / 384, 0, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84])
E = np.array([-71 / 57600, 0, 71 / 16695, -71 / 1920, 17253 / 339200, -22 / 525, 1 / 40])
P = np.array(  # dense output, Shampine's optimum c_6
    [
        [1, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432],
        [0, 0, 0, 0],
        [
            0,
            131558114200 / 32700410799,
            -68118460800 / 10900136933,
            87487479700 / 32700410799,
        ],
        [
            0,
            -1754552775 / 470086768,
            14199869525 / 1410260304,
            -10690763975 / 1880347072,
        ],
        [
            0,
            127303824393 / 49829197408,
            -318862633887 / 49829197408,
            701980252875 / 199316789632,
        ],
        [0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844],
        [0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423],
    ]
)


class StepSizeTooSmall(ArithmeticError):
    """The step size fell below ten spacings of floating-point numbers at t, or below
    the stepper's absolute ``min_step``."""


class BoundaryReached(ArithmeticError):
    """fun failed with a boundary exception at a step no longer than the boundary
    tolerance: the boundary lies within that tolerance after ``t`` [s]. ``cause``
    is fun's exception."""

    def __init__(self, t: float, h: float, cause: BaseException) -> None:
        self.t, self.h, self.cause = float(t), float(h), cause
        super().__init__(f"fun fails within {h:.3g} s after t = {t:.9g} s: {cause}")


def rms_norm(x: NDArray[np.float64]) -> float:
    """Root-mean-square norm (scipy ``_ivp.common.norm``)."""
    return float(np.linalg.norm(x) / x.size**0.5)


class DenseStep:
    """Quartic interpolant of one accepted step [t_old, t_new] (Shampine 1986)."""

    def __init__(
        self, t_old: float, t_new: float, y_old: NDArray[np.float64], K: NDArray[np.float64]
    ) -> None:
        self.t_old, self.t_new = t_old, t_new
        self.h = t_new - t_old
        self.y_old = y_old
        self.Q = K.T.dot(P)

    def __call__(self, t: float) -> NDArray[np.float64]:
        """y(t) (n,) for one t [s] in the step."""
        x = (t - self.t_old) / self.h
        return self.y_old + self.h * self.Q.dot(np.cumprod(np.full(4, x)))

    def coefficients(self, t_end: float) -> NDArray[np.float64]:
        """(n, 4) C with y(t) = y_old + C (s, s^2, s^3, s^4), s = (t - t_old) / (t_end -
        t_old), on the part [t_old, t_end] of the step (t_end <= t_new: a step cut short
        at an event keeps its own interpolant, rescaled)."""
        ratio = (t_end - self.t_old) / self.h
        return self.h * self.Q * ratio ** np.arange(1, 5)


class DenseSolution:
    """The continuous solution y(t): one quartic per interval [t_k, t_k+1] between
    accepted points (each step's own Dormand-Prince interpolant, Shampine 1986; the
    same interpolant scipy's ``dense_output`` gives), like scipy's ``OdeSolution``.

    ``t`` (N,) nodes [s], ``y`` (N, n) states there, ``coefficients`` (N-1, n, 4) in
    the normalised time of each interval (:meth:`DenseStep.coefficients`). Outside
    [t_0, t_N-1] the end state is held: a solution that stopped early stays where it
    stopped (the callers count that as wrong, not as missing).
    """

    def __init__(self, t: ArrayLike, y: ArrayLike, coefficients: ArrayLike | None = None) -> None:
        self.t = np.asarray(t, dtype=float)
        self.y = np.asarray(y, dtype=float).reshape(self.t.size, -1)
        n = self.y.shape[1]
        if coefficients is None:
            coefficients = np.empty((0, n, 4))
        self.coefficients = np.asarray(coefficients, dtype=float).reshape(-1, n, 4)
        if self.coefficients.shape[0] != max(self.t.size - 1, 0):
            raise ValueError(
                f"{self.t.size} nodes need {max(self.t.size - 1, 0)} intervals, "
                f"got {self.coefficients.shape[0]}"
            )

    @classmethod
    def linear(cls, t: ArrayLike, y: ArrayLike) -> DenseSolution:
        """Straight lines between the nodes: for stored trajectories that kept no
        interpolant (files written before the dense output was stored)."""
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float).reshape(t.size, -1)
        coefficients = np.zeros((max(t.size - 1, 0), y.shape[1], 4))
        coefficients[:, :, 0] = np.diff(y, axis=0)
        return cls(t, y, coefficients)

    def __call__(self, t: ArrayLike) -> NDArray[np.float64]:
        """y at the times ``t`` (M,) [s] -> (M, n); the end states held outside the span."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        out = np.empty((t.size, self.y.shape[1]))
        if self.t.size == 1:
            out[:] = self.y[0]
            return out
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        out[t < self.t[0]] = self.y[0]
        out[t > self.t[-1]] = self.y[-1]
        k, s, _ = self._locate(t[inside])
        powers = s[:, None] ** np.arange(1, 5)
        out[inside] = self.y[k] + np.einsum("mnj,mj->mn", self.coefficients[k], powers)
        return out

    def derivative(self, t: ArrayLike) -> NDArray[np.float64]:
        """dy/dt at the times ``t`` (M,) [s] inside the span -> (M, n): the derivative of
        each interval's polynomial (two or more nodes)."""
        k, s, width = self._locate(np.atleast_1d(np.asarray(t, dtype=float)))
        powers = np.arange(1, 5) * s[:, None] ** np.arange(4)  # d/ds of (s, s^2, s^3, s^4)
        return np.einsum("mnj,mj->mn", self.coefficients[k], powers) / width[:, None]

    def _locate(
        self, t: NDArray[np.float64]
    ) -> tuple[NDArray[np.intp], NDArray[np.float64], NDArray[np.float64]]:
        """For times ``t`` (M,) in the span: each one's interval k, its normalised time s
        in it and the interval's width [s]."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, self.t.size - 2)
        width = self.t[k + 1] - self.t[k]
        return k, (t - self.t[k]) / width, width


class DormandPrince45:
    """The stepper: ``step()`` makes one accepted step (rejected attempts included).

    Attributes after each step: ``t``, ``y``, ``f`` (dy/dt at t), ``aux`` (the second
    value ``fun`` returned at (t, y)), ``t_old``, ``y_old``, ``nfev`` (calls of fun),
    ``rejected`` (rejected attempts so far).
    """

    def __init__(
        self,
        fun: RHS,
        t0: float,
        y0: ArrayLike,
        t_final: float,
        *,
        rtol: float,
        atol: float | Sequence[float],
        max_step: float = math.inf,
        first_step: float | None = None,
        min_step: float = 0.0,
        boundary: tuple[type[BaseException], ...] = (),
        boundary_tol: float = 1e-3,
    ) -> None:
        if not t_final > t0:
            raise ValueError(f"t_final = {t_final} must exceed t0 = {t0}")
        if not max_step > 0:
            raise ValueError(f"max_step = {max_step} must be positive")
        self.fun = fun
        self.t = float(t0)
        self.y = np.array(y0, dtype=float)
        self.t_final = float(t_final)
        self.rtol = max(float(rtol), 100 * EPS)  # scipy's floor on rtol
        self.atol = np.broadcast_to(np.asarray(atol, dtype=float), self.y.shape)
        self.max_step = float(max_step)
        self.min_step = float(min_step)  # absolute floor [units of t]
        self.boundary, self.boundary_tol = boundary, float(boundary_tol)
        self.nfev = 0
        self.rejected = 0
        self.t_old: float | None = None
        self.y_old: NDArray[np.float64] | None = None
        self.K = np.empty((len(C) + 1, self.y.size))
        self.f, self.aux = self.call(self.t, self.y)
        self.h_abs = self._initial_step() if first_step is None else float(first_step)

    def call(self, t: float, y: NDArray[np.float64]) -> tuple[NDArray[np.float64], Any]:
        """fun(t, y), counted in ``nfev``."""
        self.nfev += 1
        return self.fun(t, y)

    def _initial_step(self) -> float:
        """scipy ``select_initial_step`` (Hairer, Norsett & Wanner, Sec. II.4), order 4."""
        interval = self.t_final - self.t
        scale = self.atol + np.abs(self.y) * self.rtol
        d0 = rms_norm(self.y / scale)
        d1 = rms_norm(self.f / scale)
        h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
        h0 = min(h0, interval)
        f1, _ = self.call(self.t + h0, self.y + h0 * self.f)
        d2 = rms_norm((f1 - self.f) / scale) / h0
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1 / 5)
        return min(100 * h0, h1, interval, self.max_step)

    def _attempt(self, h: float) -> tuple[NDArray[np.float64], NDArray[np.float64], Any]:
        """One Runge-Kutta step of size h from (t, y): (y_new, f_new, aux_new); K filled."""
        t, y, K = self.t, self.y, self.K
        K[0] = self.f
        for s in range(1, len(C)):
            dy = np.dot(K[:s].T, A[s, :s]) * h
            K[s], _ = self.call(t + C[s] * h, y + dy)
        y_new = y + h * np.dot(K[:-1].T, B)
        f_new, aux_new = self.call(t + h, y_new)
        K[-1] = f_new
        return y_new, f_new, aux_new

    def step(self) -> None:
        """Advance by one accepted step, never beyond ``t_final``.

        Raises :class:`StepSizeTooSmall`, or :class:`BoundaryReached` when a
        ``boundary`` exception of fun persists down to a step of ``boundary_tol``;
        other exceptions of ``fun`` propagate. Either leaves the stepper at its last
        accepted step.
        """
        t = self.t
        min_step = max(10 * abs(np.nextafter(t, math.inf) - t), self.min_step)
        h_abs = min(max(self.h_abs, min_step), self.max_step)
        rejected = False
        while True:
            if h_abs < min_step:
                raise StepSizeTooSmall(f"step size {h_abs:.3g} s too small at t = {t:.9g} s")
            t_new = t + h_abs
            if t_new > self.t_final:
                t_new = self.t_final
            h = t_new - t
            h_abs = abs(h)
            try:
                y_new, f_new, aux_new = self._attempt(h)
            except self.boundary as exc:  # fun fails inside the step: bisect towards it
                if h_abs <= self.boundary_tol or 0.5 * h_abs < min_step:
                    raise BoundaryReached(t, h_abs, exc) from exc
                h_abs *= 0.5
                rejected = True
                self.rejected += 1
                continue
            scale = self.atol + np.maximum(np.abs(self.y), np.abs(y_new)) * self.rtol
            error_norm = rms_norm(np.dot(self.K.T, E) * h / scale)
            if error_norm < 1:
                factor = (
                    MAX_FACTOR
                    if error_norm == 0
                    else min(MAX_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)
                )
                self.h_abs = h_abs * (min(1.0, factor) if rejected else factor)
                break
            h_abs *= max(MIN_FACTOR, SAFETY * error_norm**ERROR_EXPONENT)
            rejected = True
            self.rejected += 1
        self.t_old, self.y_old = t, self.y
        self.t, self.y, self.f, self.aux = t_new, y_new, f_new, aux_new

    def dense_output(self) -> DenseStep:
        """The interpolant of the last accepted step."""
        if self.t_old is None or self.y_old is None:
            raise RuntimeError("no step taken yet")
        return DenseStep(self.t_old, self.t, self.y_old, self.K)


def locate_crossing(guard: Guard, dense: DenseStep, t_in: float, t_out: float) -> float:
    """The last time [s] at which ``guard`` still holds, given guard >= 0 at t_in and
    < 0 at t_out, on the dense output: Illinois regula falsi, bracket kept, to a few
    ulps of t. The result is on the admissible side, so the state there is too."""
    g_in, g_out = guard(t_in, dense(t_in)), guard(t_out, dense(t_out))
    xtol = 4 * EPS * max(1.0, abs(t_out))
    side = 0
    for _ in range(200):
        if t_out - t_in <= xtol:
            break
        t = (t_in * g_out - t_out * g_in) / (g_out - g_in)
        if not t_in < t < t_out:
            t = 0.5 * (t_in + t_out)
        g = guard(t, dense(t))
        if g >= 0:
            t_in, g_in = t, g
            if side == -1:
                g_out *= 0.5
            side = -1
        else:
            t_out, g_out = t, g
            if side == 1:
                g_in *= 0.5
            side = 1
    return t_in


Status = Literal["finished", "event", "boundary", "failed"]


@dataclass(frozen=True)
class Solution:
    """The accepted points of an integration.

    ``t`` (N,) [s] and ``y`` (N, n) start at t0; ``aux`` holds what fun returned at
    each point; ``dense`` is the continuous solution over [t0, t[-1]]. ``status``:
    "finished" (reached t_final), "event" (guard number ``event`` failed; the last
    point is its located crossing, where fun was evaluated once more for its aux),
    "boundary" (fun raised a ``boundary`` exception, ``error``, at every step longer
    than ``boundary_tol`` beyond the last point: the boundary is located to within
    that tolerance) or "failed" (``error`` raised by fun, or :class:`StepSizeTooSmall`;
    the points end at the last accepted step).
    """

    t: NDArray[np.float64]
    y: NDArray[np.float64]
    aux: list[Any]
    status: Status
    event: int | None
    error: BaseException | None
    nfev: int
    rejected: int
    dense: DenseSolution


def integrate(
    fun: RHS,
    t0: float,
    y0: ArrayLike,
    t_final: float,
    *,
    rtol: float,
    atol: float | Sequence[float],
    max_step: float = math.inf,
    guards: Sequence[Guard] = (),
    catch: tuple[type[BaseException], ...] = (),
    breakpoints: Sequence[float] = (),
    min_step: float | None = None,
    boundary: tuple[type[BaseException], ...] = (),
    boundary_tol: float = 1e-3,
) -> Solution:
    """Integrate y' = f(t, y) from t0 to t_final, stopping at the first failed guard.

    A guard that fails at (t0, y0) already gives the single point t0 (aux ``None``,
    fun never called). Exceptions of the types in ``catch`` raised by ``fun`` end the
    integration with status "failed" instead of propagating; so does a step size too
    small. If the very first evaluation fails, the solution holds (t0, y0), aux ``None``.
    Exceptions of the types in ``boundary`` raised inside a step are located (module
    docstring) to within ``boundary_tol`` [s] and end it with status "boundary"; at
    t0 itself (or the restart at a breakpoint) they count as "failed".

    ``breakpoints`` are times where f has a kink (e.g. the corners of piecewise-linear
    control tables): the integration steps exactly onto each and restarts there (two
    more evaluations each), because an embedded error estimate across a kink is
    wrong and makes the result converge erratically with the tolerance (Hairer,
    Norsett & Wanner, Solving ODEs I, Sec. II.6, "discontinuities").

    ``min_step`` is an absolute floor on the step (default :data:`MIN_STEP_FRACTION`
    of the span): a step that would have to be smaller ends the integration "failed".
    """
    y0 = np.array(y0, dtype=float)
    floor = MIN_STEP_FRACTION * (t_final - t0) if min_step is None else float(min_step)
    g_old = [guard(t0, y0) for guard in guards]
    ts, ys, auxs = [float(t0)], [y0], [None]
    coefficients: list[NDArray[np.float64]] = []
    catch = (*catch, *boundary)

    def dense() -> DenseSolution:
        return DenseSolution(ts, ys, np.array(coefficients).reshape(-1, y0.size, 4))

    for i, g in enumerate(g_old):
        if not g >= 0:
            return Solution(np.array(ts), np.array(ys), auxs, "event", i, None, 0, 0, dense())
    first_end = min([float(b) for b in breakpoints if t0 < b < t_final] + [t_final])
    options = dict(rtol=rtol, atol=atol, max_step=max_step, boundary=boundary, min_step=floor)
    try:
        stepper = DormandPrince45(fun, t0, y0, first_end, boundary_tol=boundary_tol, **options)
    except catch as exc:
        return Solution(np.array(ts), np.array(ys), auxs, "failed", None, exc, 1, 0, dense())
    auxs[0] = stepper.aux

    nfev, rejected = 0, 0  # of the steppers of the segments before the current one

    def solution(status: Status, event: int | None, error: BaseException | None) -> Solution:
        return Solution(
            np.array(ts),
            np.array(ys),
            auxs,
            status,
            event,
            error,
            nfev + stepper.nfev,
            rejected + stepper.rejected,
            dense(),
        )

    stops = sorted({float(b) for b in breakpoints if t0 < b < t_final})
    while stepper.t < t_final:
        if stops and stepper.t >= stops[0]:
            segment_end = stops[0]
            stops = [b for b in stops if b > segment_end]
            nfev, rejected = nfev + stepper.nfev, rejected + stepper.rejected
            try:
                stepper = DormandPrince45(
                    fun,
                    stepper.t,
                    stepper.y,
                    stops[0] if stops else t_final,
                    boundary_tol=boundary_tol,
                    **options,
                )
            except catch as exc:
                return solution("failed", None, exc)
        try:
            stepper.step()
        except BoundaryReached as exc:
            return solution("boundary", None, exc.cause)
        except (StepSizeTooSmall, *catch) as exc:
            return solution("failed", None, exc)
        g_new = [guard(stepper.t, stepper.y) for guard in guards]
        failed = [i for i, g in enumerate(g_new) if not g >= 0]
        step = stepper.dense_output()
        if failed:
            crossings = {
                i: locate_crossing(guards[i], step, stepper.t_old, stepper.t) for i in failed
            }
            event = min(crossings, key=crossings.__getitem__)
            t_event = crossings[event]
            y_event = step(t_event)
            try:
                _, aux = stepper.call(t_event, y_event)
            except catch as exc:
                return solution("failed", None, exc)
            ts.append(t_event)
            ys.append(y_event)
            auxs.append(aux)
            coefficients.append(step.coefficients(t_event))
            return solution("event", event, None)
        ts.append(stepper.t)
        ys.append(stepper.y)
        auxs.append(stepper.aux)
        coefficients.append(step.coefficients(stepper.t))
    return solution("finished", None, None)
