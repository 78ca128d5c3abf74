"""A greedy oracle infill: the bound on what any one-step-greedy strategy can do.

At each iteration the oracle evaluates the loop's own candidates (along the surrogate
trajectory, the set every strategy picks from) with the EXACT model, conditions the
GPs on each with the hyperparameters fixed (the fantasy), and picks the one candidate
whose fantasy surrogate trajectory has the smallest TRUE error against the reference
(the headline: the larger of the altitude and Mach mean relative errors, on the
metric's grid). One point per iteration: the loop refits between points, as it would
for any strategy that asked for one.

Integrating one fantasy trajectory per candidate (~400-700 candidates at the loop's
0.5 s spacing) costs a surrogate trajectory each; the oracle integrates only the
:data:`SCREEN` candidates ranked best by a linearised look-ahead, which needs none:

* the current true error at the error estimate's nodes t_i, d(t_i) = q(t_i) -
  q_ref(t_i) (q = h, Mach; the reference's dense output), is known exactly;
* conditioning GP j on the exact outputs y_j(c) at a candidate c moves its mean at the
  node inputs by k_j(nodes, c) (y_j(c) - mu_j(c)) / (v_j(c) + sigma2_j) (R&W eq. 2.25
  with one more training point, hyperparameters fixed);
* the trajectory moves by the estimate's sensitivities R_q,j (Cangelosi & Heinkenschloss
  2025, Sec. 3; :mod:`altraj.orchestrator.core.error_estimate`), so the fantasy error is
  d + sum_j R_q,j dmu_j to first order, scored as mean_i |.| / |q_ref(t_i)|.

Only the change is linearised, not the error itself. The screen's best
:data:`SCREEN` are then integrated in full and the true best of them is taken, so
the screen can only cost the oracle a candidate the linearisation ranked below
:data:`SCREEN` others. The oracle's exact evaluations of candidates are not counted
as calls (it is a bound, not a strategy); the chosen point is evaluated by the loop
and counted as every strategy's is.

Used by ``altraj bench robustness --strategies oracle`` (:mod:`altraj.bench.robustness`).
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, N_Z
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.core.aero import AeroProvider
from altraj.orchestrator.core.error_estimate import ErrorEstimate
from altraj.orchestrator.core.metrics import AccuracyMetric, flight_values
from altraj.orchestrator.core.strategies import InfillContext, InfillStrategy, not_repeated
from altraj.orchestrator.core.trajectory import integrate_trajectory
from altraj.orchestrator.reference import dense_of
from altraj.orchestrator.store import TrajectoryArrays

Array = NDArray[np.float64]

SCREEN = 8
"""Candidates ranked best by the linearised look-ahead that are integrated in full."""


def linearised_fantasy_error(
    estimate: ErrorEstimate,
    reference_values: Array,
    cross: Array,
    variance: Array,
    innovation: Array,
    noise: Array,
) -> Array:
    """(m,) linearised headline error [%] after observing each of m candidates.

    ``reference_values`` (N, 2) h [m] and Mach at the estimate's nodes; ``cross`` (4,
    N, m) the covariances between the nodes and the candidates, ``variance`` (4, m) the
    candidates' variances, ``innovation`` (4, m) exact minus GP mean at the candidates,
    ``noise`` (4,) the noise variances (original units). Module docstring."""
    rows = estimate.linearisation.rows  # (2, N, N, 4)
    error = (estimate.values - reference_values).T[:, :, None]  # (2, N, 1)
    gain = innovation / np.maximum(variance + noise[:, None], np.finfo(float).tiny)  # (4, m)
    moved = np.repeat(error, cross.shape[2], axis=2)
    for j in range(N_Y):
        shift = cross[j] * gain[j]  # (N, m): node-mean change of output j per candidate
        for q in range(rows.shape[0]):
            moved[q] += rows[q, :, :, j] @ shift
    relative = np.abs(moved) / np.abs(reference_values.T[:, :, None])
    return 100.0 * relative.mean(axis=1).max(axis=0)


class OracleInfill(InfillStrategy):
    """The greedy oracle (module docstring): one candidate per iteration, the one whose
    exact evaluation gives the fantasy surrogate trajectory of least true error.

    ``exact`` is the exact aero model, ``reference`` the tight direct trajectory,
    ``metric`` its error metric and ``training`` returns the loop's current training
    set (Z (n, 6), Y (n, 4)): the fantasy conditions on it plus the candidate."""

    needs_error_estimate = True

    def __init__(
        self,
        config: StudyConfig,
        exact: AeroProvider,
        reference: TrajectoryArrays,
        metric: AccuracyMetric,
        training: Callable[[], tuple[Array, Array]],
        screen: int = SCREEN,
    ) -> None:
        super().__init__(config)
        self.exact, self.metric, self.training = exact, metric, training
        self.reference = dense_of(reference)
        self.screen = screen
        self.predicted: list[dict[str, float]] = []
        """Per pick: training size before it (``n``) and the fantasy's true error [%]
        (``error_pct``): what the pick gives with the hyperparameters fixed, before the
        loop's refit."""

    def _screened(self, context: InfillContext, index: NDArray[np.intp], y: Array) -> Array:
        """Indices into ``index`` of the :attr:`screen` best by the linearised look-ahead
        (all of them, evenly spaced, when there is no error estimate)."""
        estimate = context.extra.get("error_estimate")
        if estimate is None or context.extra.get("trajectory_status") == "no_trim":
            return np.unique(np.linspace(0, len(index) - 1, self.screen).round().astype(int))
        bank, nodes = context.bank, estimate.linearisation.z
        z = context.candidates[index]
        joint = bank.predict_covariance(np.vstack([nodes, z]))
        n = len(nodes)
        variance = np.einsum("jcc->jc", joint[:, n:, n:])
        innovation = (y - bank.predict_mean(z)).T
        noise = bank.noise_variance * bank.output_scale**2
        reference_values = flight_values(self.reference(estimate.t))
        score = linearised_fantasy_error(
            estimate, reference_values, joint[:, :n, n:], variance, innovation, noise
        )
        return np.argsort(score)[: self.screen]

    def fantasy_error(self, z: Array, y: Array, bank_template: object) -> float:
        """True headline error [%] of the surrogate trajectory after conditioning a copy
        of the bank on the training set plus (z (6,), y (4,)), hyperparameters fixed;
        inf where the fantasy trajectory cannot be integrated."""
        Z, Y = self.training()
        bank = copy.deepcopy(bank_template)
        bank.condition(np.vstack([Z, z]), np.vstack([Y, y]))
        try:
            traj = integrate_trajectory(self.config, bank)
        except (ValueError, ArithmeticError):
            return float("inf")
        return self.metric.errors(traj.solution)["error_pct"]

    def _exact(self, z: Array) -> Array:
        """The exact outputs (4,) at z (6,); NaN where the model refuses the point."""
        try:
            return self.exact.evaluate(z.reshape(1, N_Z))[0]
        except (ValueError, ArithmeticError):
            return np.full(N_Y, np.nan)

    def select(self, context: InfillContext) -> Array:
        index = np.flatnonzero(not_repeated(context))  # as goal's candidates
        if index.size == 0:
            return np.empty((0, N_Z))
        z = context.candidates[index]
        y = np.array([self._exact(row) for row in z]).reshape(-1, N_Y)
        ok = np.all(np.isfinite(y), axis=1)
        index, z, y = index[ok], z[ok], y[ok]
        if index.size == 0:
            return np.empty((0, N_Z))
        short = self._screened(context, index, y)
        errors = [self.fantasy_error(z[k], y[k], context.bank) for k in short]
        best = int(np.argmin(errors))
        self.predicted.append({"n": len(self.training()[0]), "error_pct": float(errors[best])})
        return z[short[best]].reshape(1, N_Z)

    def select_batch(self, context: InfillContext, k: int) -> Array:
        """Asynchronous mode is not part of the bound: one point, as :meth:`select`."""
        return self.select(context)[:k]
