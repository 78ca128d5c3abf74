"""Infill: which points of the current surrogate trajectory to evaluate exactly next
(paper Sec. 3.4 and the baselines of Sec. 4.4).

Candidates are the inputs z(t_k) (N, 6) at the N accepted steps t_k of the surrogate
trajectory. Every strategy returns ``(indices, z_selected)``: the chosen step indices
(m,) into ``z_k`` and the chosen rows (m, 6), m possibly 0 when every step duplicates
a known point (the caller decides what an iteration without a new point means).

Duplicates. A candidate whose distance in the unit cube of the domain (each variable
scaled by its domain width) to a DoE point, a pending point or an already chosen
point is below ``dedup_tol`` (default 1e-6, far below any spacing the integrator
produces and far above rounding) is a duplicate: evaluating it again would add no
information to a GP (its variance there is the noise already) and would make its
kernel matrix singular in the noise-free limit.

Strategies:

* :func:`select_gp`, the paper's "GP infill": per output, the step of maximum
  predictive variance;
* :func:`select_random`, the paper's "Random infill": random steps, as many as GP
  infill would have taken;
* :func:`select_batch`, our pool-filling extension (DESIGN.md): k points chosen
  greedily, each on the variance conditioned on the pending and already chosen points;
* the paper's "No infill" needs no selection: it is a fresh
  :func:`altraj.orchestrator.core.doe.adapted_lhs` of the size compared against.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Z, Domain

#: (z_query (m, 6), z_extra (p, 6)) -> (m, 4): each GP's predictive variance at z_query
#: with the extra inputs z_extra added to its training inputs. The variance of a GP
#: does not depend on the observed values, so no values are needed for z_extra.
ConditionedVariance = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]

DEDUP_TOL = 1e-6

Selection = tuple[NDArray[np.intp], NDArray[np.float64]]


def _rows(z: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """An (m, 6) array, or None or an empty array for no points, -> (m, 6) float array."""
    z = np.asarray([] if z is None else z, dtype=float)
    if z.size == 0:
        return np.empty((0, N_Z))
    if z.ndim != 2 or z.shape[1] != N_Z:
        raise ValueError(f"points must be an (m, {N_Z}) array, got shape {z.shape}")
    return z


def _near(u: NDArray[np.float64], u_ref: NDArray[np.float64], tol: float) -> NDArray[np.bool_]:
    """(N,) whether each unit-cube row of ``u`` (N, 6) lies within ``tol`` of a row of
    ``u_ref`` (m, 6)."""
    if u_ref.shape[0] == 0:
        return np.zeros(u.shape[0], dtype=bool)
    distances = np.linalg.norm(u[:, None, :] - u_ref[None, :, :], axis=-1)
    return distances.min(axis=1) < tol


def _selection(z_k: NDArray[np.float64], chosen: list[int]) -> Selection:
    indices = np.asarray(chosen, dtype=np.intp)
    return indices, z_k[indices]


class _Candidates:
    """The trajectory's steps in the unit cube, which of them duplicate a known point,
    and the duplicate test against the steps chosen so far."""

    def __init__(
        self, z_k: NDArray[np.float64], Z_known: NDArray[np.float64], domain: Domain, tol: float
    ) -> None:
        self.z_k = _rows(z_k)
        self.u = domain.to_unit(self.z_k)
        self.tol = tol
        self.known = _near(self.u, domain.to_unit(_rows(Z_known)), tol)

    def __len__(self) -> int:
        return self.z_k.shape[0]

    def near_chosen(self, chosen: list[int]) -> NDArray[np.bool_]:
        """(N,) whether each step duplicates one of the ``chosen`` steps."""
        return _near(self.u, self.u[chosen], self.tol)


def select_gp(
    z_k: NDArray[np.float64],
    variance: NDArray[np.float64],
    Z_known: NDArray[np.float64],
    domain: Domain,
    dedup_tol: float = DEDUP_TOL,
) -> Selection:
    """The paper's GP infill (Sec. 3.4): t_opt(j) = argmax_k variance[k, j] per output j.

    Parameters
    ----------
    z_k:
        (N, 6) inputs at the accepted steps of the surrogate trajectory.
    variance:
        (N, 4) predictive variance of each output's GP at ``z_k`` (any units: only
        the argmax per column matters).
    Z_known:
        (n, 6) DoE inputs, pending ones included.

    Outputs whose optimum falls on the same point are merged (1 to 4 points). A
    step that duplicates a known point (module docstring) is skipped and that output
    takes its next-best step instead: the paper is silent on this case; we take the
    next best so that an iteration always adds information. Outputs are visited in
    order j = 0..3; a tie in variance goes to the earliest step.
    """
    candidates = _Candidates(z_k, Z_known, domain, dedup_tol)
    variance = np.asarray(variance, dtype=float)
    if variance.shape[0] != len(candidates):
        raise ValueError(f"{len(candidates)} trajectory steps but {variance.shape[0]} variances")
    chosen: list[int] = []
    for column in variance.T:
        order = np.argsort(-column, kind="stable")
        fresh = order[~candidates.known[order]]
        if fresh.size and not candidates.near_chosen(chosen)[fresh[0]]:
            chosen.append(int(fresh[0]))
    return _selection(candidates.z_k, chosen)


def select_random(
    z_k: NDArray[np.float64],
    count: int,
    Z_known: NDArray[np.float64],
    domain: Domain,
    rng: np.random.Generator,
    dedup_tol: float = DEDUP_TOL,
) -> Selection:
    """The paper's Random infill (Sec. 4.4): ``count`` distinct steps of the current
    trajectory drawn uniformly at random, duplicates of known points (``Z_known``
    (n, 6), pending included) and of each other skipped. For the paper's comparison
    ``count`` is the number of points :func:`select_gp` picks at the same iteration.
    Fewer are returned only if fewer non-duplicate steps exist."""
    candidates = _Candidates(z_k, Z_known, domain, dedup_tol)
    chosen: list[int] = []
    for k in rng.permutation(len(candidates)):
        if len(chosen) == count:
            break
        if not (candidates.known[k] or candidates.near_chosen(chosen)[k]):
            chosen.append(int(k))
    return _selection(candidates.z_k, chosen)


def _best(score: NDArray[np.float64], eligible: NDArray[np.bool_]) -> int:
    """The eligible row of ``score`` (N, 4) with the largest maximum over outputs;
    among rows tied on it (each output's own optimum scores exactly 1 before any
    conditioning), the one with the largest sum over outputs."""
    peak = np.where(eligible, score.max(axis=1), -np.inf)
    tied = peak == peak.max()
    return int(np.argmax(np.where(tied, score.sum(axis=1), -np.inf)))


def select_batch(
    z_k: NDArray[np.float64],
    k: int,
    conditioned_variance: ConditionedVariance,
    Z_known: NDArray[np.float64],
    domain: Domain,
    pending: NDArray[np.float64] | None = None,
    dedup_tol: float = DEDUP_TOL,
) -> Selection:
    """Greedy batch of ``k`` steps for the idle workers (pool-filling, DESIGN.md).

    Parameters
    ----------
    z_k:
        (N, 6) inputs at the accepted steps of the surrogate trajectory.
    conditioned_variance:
        The GP bank's :data:`ConditionedVariance`, its training inputs being the DoE.
    Z_known:
        (n, 6) DoE inputs (for the duplicate test only).
    pending:
        (p, 6) inputs dispatched but not yet returned: the variance is conditioned
        on them, and they count as known for the duplicate test.

    Criterion. Output j's variance is divided by its maximum over the trajectory
    given the DoE alone, v_j(z) / max_k v_j(z_k), so that outputs in different units
    (CD, Cm, mdot_air [kg/s]) weigh alike and each output's own optimum scores 1; a
    point's score is the maximum over outputs. Each pick maximises the score of the
    variance conditioned on the pending points and the picks so far; ties (the
    outputs' optima before any conditioning) go to the larger sum over outputs. With
    no pending points, k = 4 and optima far enough apart not to shadow each other,
    this reduces to the paper's per-output argmax; conditioning is what stops a batch
    from piling k points into one region. An output whose variance vanishes on the
    whole trajectory scores 0. Fewer than ``k`` are returned only if fewer
    non-duplicate steps exist.
    """
    candidates = _Candidates(z_k, np.vstack([_rows(Z_known), _rows(pending)]), domain, dedup_tol)
    pending = _rows(pending)
    z_k = candidates.z_k
    peak = np.asarray(conditioned_variance(z_k, np.empty((0, N_Z))), dtype=float).max(axis=0)
    scale = np.where(peak > 0.0, peak, np.inf)
    chosen: list[int] = []
    for _ in range(k):
        eligible = ~candidates.known & ~candidates.near_chosen(chosen)
        if not eligible.any():
            break
        variance = conditioned_variance(z_k, np.vstack([pending, z_k[chosen]]))
        chosen.append(_best(np.asarray(variance, dtype=float) / scale, eligible))
    return _selection(z_k, chosen)
