"""Goal-oriented infill: the points whose exact evaluation most reduces the estimated
trajectory error (Cangelosi & Heinkenschloss, SIAM J. Sci. Comput. 2025: weight the
surrogate's pointwise uncertainty by the trajectory's sensitivity to it).

Objective. With the linearised estimate (:mod:`altraj.orchestrator.core.error_estimate`),
dq(t_i) = sum_j R_q,j[i] e_j for q in (h, Mach), the expected mean squared relative
error of the trajectory is

    J = (1 / N) sum_q sum_i Var(dq(t_i)) / q(t_i)^2,   Var(dq(t_i)) = sum_j R_q,j[i] C_j R_q,j[i]^T.

Evaluating the exact code at a candidate c observes every output there, with noise
sigma2_j. A GP's posterior covariance does not depend on the observed value, so the
reduction is known before the call (exact, not an expectation): conditioning the
node covariance C_j on c subtracts k_j(c) k_j(c)^T / (v_j(c) + sigma2_j), with k_j(c)
(N,) the covariance between the nodes and c and v_j(c) the variance at c, and

    dJ(c) = (1 / N) sum_j sum_q sum_i (R_q,j[i] . k_j(c))^2 / q(t_i)^2 / (v_j(c) + sigma2_j).

Candidates. The study's own candidates along the continuous trajectory (every
``infill.candidate_step_s``, failed regions left out: the set every strategy picks
from), not only the estimate's nodes (<= ``NODE_SPACING_S`` apart): the nodes are the
discretisation of the error e, and a candidate between two nodes reaches them through
k_j(c). On the example ascent the 4 s nodes alone ran out of points outside the
duplicate radius after 17 infill points (docs/benchmarks.md, issue 12).

Greedy batch: take the candidate of largest dJ, condition the joint covariance of
nodes and candidates on it, repeat. Points in flight (async mode) are conditioned on
first, through their covariance with the nodes and candidates.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y

if TYPE_CHECKING:  # error_estimate (and its LOO calibration) is imported when estimated
    from altraj.orchestrator.core.error_estimate import ErrorEstimate

Array = NDArray[np.float64]

MAX_POINTS = 4
"""Points of a synchronous iteration at most (the paper's 1-4)."""
MIN_SHARE = 0.1
"""A synchronous iteration's further point must reduce J by at least this share of
what the first one did; below, the next iteration (refitted) chooses better."""


def error_reduction(estimate: ErrorEstimate, cross: Array, variance: Array, noise: Array) -> Array:
    """dJ (m,) of observing each of m candidates, from the covariances ``cross`` (4, N, m)
    between the N nodes and the candidates, the candidates' variances ``variance``
    (4, m) and the noise variances ``noise`` (4,) (original units squared); see the
    module docstring."""
    rows, values = estimate.linearisation.rows, estimate.values
    n = len(values)
    weight = 1.0 / (n * values.T**2)  # (2, N)
    out = np.zeros(cross.shape[2])
    for j in range(N_Y):
        denominator = np.maximum(variance[j] + noise[j], np.finfo(float).tiny)
        for q in range(rows.shape[0]):
            M = rows[q, :, :, j] @ cross[j]  # (N_i, m)
            out += (weight[q] @ (M * M)) / denominator
    return out


def condition_on(joint: Array, n: int, noise: Array) -> Array:
    """Output covariances (4, n, n) at the first n of the points of ``joint`` (4, n + p,
    n + p) after observing every output at the other p (with noise (4,))."""
    out = np.empty((N_Y, n, n))
    for j in range(N_Y):
        joint_j = joint[j]
        C_np = joint_j[:n, n:]
        C_pp = joint_j[n:, n:] + noise[j] * np.eye(joint_j.shape[0] - n)
        out[j] = joint_j[:n, :n] - C_np @ np.linalg.solve(C_pp, C_np.T)
    return out


def goal_selection(
    estimate: ErrorEstimate,
    joint: Array,
    eligible: NDArray[np.bool_],
    k: int,
    noise: Array,
    min_share: float = 0.0,
) -> list[int]:
    """Up to ``k`` candidate indices chosen greedily by :func:`error_reduction` among the
    ``eligible`` (m,) candidates, on ``joint`` (4, N + m, N + m): the output covariance
    at the estimate's N nodes, then the m candidates. Each pick conditions the next.
    Stops early when a pick would reduce J by less than ``min_share`` of the first
    pick's reduction, or by nothing."""
    n = len(estimate.values)
    C = np.array(joint, dtype=float)
    eligible = np.array(eligible, dtype=bool)
    chosen: list[int] = []
    first = None
    while len(chosen) < k and eligible.any():
        variance = np.einsum("jcc->jc", C[:, n:, n:])
        gain = np.where(eligible, error_reduction(estimate, C[:, :n, n:], variance, noise), -np.inf)
        c = int(np.argmax(gain))
        if not gain[c] > 0.0 or (first is not None and gain[c] < min_share * first):
            break
        first = gain[c] if first is None else first
        chosen.append(c)
        eligible[c] = False
        for j in range(N_Y):
            col = C[j, :, n + c].copy()
            C[j] -= np.outer(col, col) / (C[j, n + c, n + c] + noise[j])
    return chosen
