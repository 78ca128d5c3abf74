"""Goal-oriented infill: the points whose exact evaluation most reduces the estimated
trajectory error (Cangelosi & Heinkenschloss, SIAM J. Sci. Comput. 2025: weight the
surrogate's pointwise uncertainty by the trajectory's sensitivity to it).

Objective. With the linearised estimate (:mod:`altraj.orchestrator.core.error_estimate`),
dq(t_i) = sum_j R_q,j[i] e_j for q in (h, Mach), the expected mean squared relative
error of the trajectory is

    J = (1 / N) sum_q sum_i Var(dq(t_i)) / q(t_i)^2,   Var(dq(t_i)) = sum_j R_q,j[i] C_j R_q,j[i]^T.

Evaluating the exact code at node c observes every output there, with noise
sigma2_j. A GP's posterior covariance does not depend on the observed value, so the
reduction is known before the call (exact, not an expectation): conditioning C_j on
node c subtracts C_j[:, c] C_j[c, :] / (C_j[c, c] + sigma2_j), and

    dJ(c) = (1 / N) sum_j sum_q sum_i (R_q,j[i] . C_j[:, c])^2 / q(t_i)^2 / (C_j[c, c] + sigma2_j).

Greedy batch: take the node of largest dJ, condition every C_j on it, repeat. Points
in flight (async mode) are conditioned on first, through the covariance between them
and the nodes. Candidates are the nodes: the continuous trajectory at most
``NODE_SPACING_S`` apart, not only the integrator's steps.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y
from altraj.orchestrator.core.error_estimate import ErrorEstimate

Array = NDArray[np.float64]

MAX_POINTS = 4
"""Points of a synchronous iteration at most (the paper's 1-4)."""
MIN_SHARE = 0.1
"""A synchronous iteration's further point must reduce J by at least this share of
what the first one did; below, the next iteration (refitted) chooses better."""


def error_reduction(estimate: ErrorEstimate, covariance: Array, noise: Array) -> Array:
    """dJ (N,) of observing each node, for output covariances (4, N, N) at the nodes
    and noise variances (4,) (original units squared); see the module docstring."""
    rows, values = estimate.linearisation.rows, estimate.values
    n = len(values)
    weight = 1.0 / (n * values.T**2)  # (2, N)
    out = np.zeros(n)
    for j in range(N_Y):
        C = covariance[j]
        denominator = np.maximum(np.diag(C) + noise[j], np.finfo(float).tiny)
        for q in range(rows.shape[0]):
            M = rows[q, :, :, j] @ C  # (N_i, N_c)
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
    eligible: NDArray[np.bool_],
    k: int,
    noise: Array,
    covariance: Array | None = None,
    min_share: float = 0.0,
) -> list[int]:
    """Up to ``k`` node indices chosen greedily by :func:`error_reduction` among the
    ``eligible`` (N,) nodes, on ``covariance`` (4, N, N; default the estimate's), each
    pick conditioning the next. Stops early when a pick would reduce J by less than
    ``min_share`` of the first pick's reduction, or by nothing."""
    C = np.array(estimate.output_covariance if covariance is None else covariance, dtype=float)
    eligible = np.array(eligible, dtype=bool)
    chosen: list[int] = []
    first = None
    while len(chosen) < k and eligible.any():
        gain = np.where(eligible, error_reduction(estimate, C, noise), -np.inf)
        c = int(np.argmax(gain))
        if not gain[c] > 0.0 or (first is not None and gain[c] < min_share * first):
            break
        first = gain[c] if first is None else first
        chosen.append(c)
        eligible[c] = False
        for j in range(N_Y):
            col = C[j, :, c].copy()
            C[j] -= np.outer(col, col) / (C[j, c, c] + noise[j])
    return chosen
