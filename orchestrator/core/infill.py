"""Infill: which points of the current surrogate trajectory to evaluate exactly next
(paper Sec. 3.4 and the baselines of Sec. 4.4).

Candidates are inputs z (N, 6) along the continuous surrogate trajectory
(:func:`trajectory_candidates`: its accepted steps and a fine grid in t between them,
from the integrator's dense output), not only the accepted steps (issue 11). Every
strategy returns ``(indices, z_selected)``: the chosen candidate indices (m,) into
``z_k`` and the chosen rows (m, 6), m possibly 0 when every candidate duplicates a
known point; :func:`select_farthest` is the fallback that keeps a study going then.

Duplicates. Distances are measured in the unit cube of the domain (each variable
scaled by its domain width) divided per variable by ``dedup_tol``: a candidate is a
duplicate of a DoE point, a pending point or an already chosen point when
||(u - u') / dedup_tol|| < 1. ``dedup_tol`` is a number (an isotropic radius in
the unit cube) or one radius per variable (6,). The study uses
:func:`dedup_tolerance`: a fraction :data:`DEDUP_LENGTH_FRACTION` of the fitted GP
length scales, the distance below which a new point adds almost nothing: next to one
known point at scaled distance d the posterior variance is ~ d^2 of the prior (for
the squared-exponential and Matern 5/2 kernels, to leading order), 0.25 % at d = 0.05.
:data:`DEDUP_TOL` (1e-6, far below any spacing of candidates and far above
rounding) is the default: exact repeats only, which would make a kernel matrix
singular in the noise-free limit.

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

from altraj.common.domain import IDX_DELTA, N_Z, Domain

#: (z_query (m, 6), z_extra (p, 6)) -> (m, 4): each GP's predictive variance at z_query
#: with the extra inputs z_extra added to its training inputs. The variance of a GP
#: does not depend on the observed values, so no values are needed for z_extra.
ConditionedVariance = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]

DEDUP_TOL = 1e-6
DEDUP_LENGTH_FRACTION = 0.05
"""Duplicate radius as a fraction of the GP length scales (module docstring)."""

CANDIDATE_STEP_S = 0.5
"""Default spacing [s] of the candidate grid along the trajectory."""

Tolerance = float | NDArray[np.float64]

Selection = tuple[NDArray[np.intp], NDArray[np.float64]]


def _rows(z: NDArray[np.float64] | None) -> NDArray[np.float64]:
    """An (m, 6) array, or None or an empty array for no points, -> (m, 6) float array."""
    z = np.asarray([] if z is None else z, dtype=float)
    if z.size == 0:
        return np.empty((0, N_Z))
    if z.ndim != 2 or z.shape[1] != N_Z:
        raise ValueError(f"points must be an (m, {N_Z}) array, got shape {z.shape}")
    return z


def _scaled_distance(
    u: NDArray[np.float64], u_ref: NDArray[np.float64], tol: Tolerance
) -> NDArray[np.float64]:
    """(N,) distance of each unit-cube row of ``u`` (N, 6) to the nearest row of
    ``u_ref`` (m, 6), per variable in units of ``tol``; inf when ``u_ref`` is empty."""
    if u_ref.shape[0] == 0:
        return np.full(u.shape[0], np.inf)
    tol = np.broadcast_to(np.asarray(tol, dtype=float), (N_Z,))
    d = np.full(u.shape[0], np.inf)
    for start in range(0, u_ref.shape[0], 256):  # bounded memory for long trajectories
        block = (u[:, None, :] - u_ref[None, start : start + 256, :]) / tol
        d = np.minimum(d, np.linalg.norm(block, axis=-1).min(axis=1))
    return d


def _near(u: NDArray[np.float64], u_ref: NDArray[np.float64], tol: Tolerance) -> NDArray[np.bool_]:
    """(N,) whether each unit-cube row of ``u`` (N, 6) is a duplicate of a row of
    ``u_ref`` (m, 6) (module docstring)."""
    return _scaled_distance(u, u_ref, tol) < 1.0


def dedup_tolerance(
    length_scales: NDArray[np.float64], fraction: float = DEDUP_LENGTH_FRACTION
) -> NDArray[np.float64]:
    """(6,) duplicate radii in the unit cube: ``fraction`` times the smallest length
    scale over the outputs' GPs, per variable (``length_scales`` (n_outputs, 6), in
    unit-cube units); never above the domain's width (1) nor below :data:`DEDUP_TOL`."""
    smallest = np.min(np.asarray(length_scales, dtype=float).reshape(-1, N_Z), axis=0)
    return np.clip(fraction * smallest, DEDUP_TOL, 1.0)


def _selection(z_k: NDArray[np.float64], chosen: list[int]) -> Selection:
    indices = np.asarray(chosen, dtype=np.intp)
    return indices, z_k[indices]


class _Candidates:
    """The trajectory's steps in the unit cube, which of them duplicate a known point,
    and the duplicate test against the steps chosen so far."""

    def __init__(
        self,
        z_k: NDArray[np.float64],
        Z_known: NDArray[np.float64],
        domain: Domain,
        tol: Tolerance,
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
    dedup_tol: Tolerance = DEDUP_TOL,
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
    dedup_tol: Tolerance = DEDUP_TOL,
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


def select_farthest(
    z_k: NDArray[np.float64],
    Z_known: NDArray[np.float64],
    domain: Domain,
    dedup_tol: Tolerance = DEDUP_TOL,
    count: int = 1,
) -> Selection:
    """Up to ``count`` candidates, each the one farthest from every known point
    (``Z_known`` (n, 6)) and the ones picked before it (greedy maximin), in the scaled
    distance of the duplicate test: the fallback when a strategy found fewer candidates
    outside the duplicate radius than asked for, so that a study goes on while its
    budget and stop rule say so (issue 11) and idle workers get a job (issue 15).
    Fewer only when every other candidate repeats a known or picked point exactly
    (scaled distance below :data:`DEDUP_TOL` / ``dedup_tol``)."""
    z_k = _rows(z_k)
    if z_k.shape[0] == 0:
        return _selection(z_k, [])
    u = domain.to_unit(z_k)
    d = _scaled_distance(u, domain.to_unit(_rows(Z_known)), dedup_tol)
    exact = DEDUP_TOL / np.max(np.broadcast_to(np.asarray(dedup_tol, float), (N_Z,)))
    chosen: list[int] = []
    for _ in range(count):
        k = int(np.argmax(d))
        if d[k] < exact:
            break
        chosen.append(k)
        d = np.minimum(d, _scaled_distance(u, u[[k]], dedup_tol))
    return _selection(z_k, chosen)


def trajectory_candidates(
    t_steps: NDArray[np.float64],
    z_steps: NDArray[np.float64],
    states_at: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    aero_input: Callable[[float, NDArray[np.float64], float], NDArray[np.float64]],
    step_s: float = CANDIDATE_STEP_S,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Candidate times (m,) [s] and inputs z (m, 6) along a continuous trajectory.

    The times are the accepted steps ``t_steps`` (N,) and a grid of spacing
    ``step_s`` [s] over [t_0, t_N-1]; the states there come from the dense output
    ``states_at`` (times (m,) -> states (m, 5)) and the flight condition from
    ``aero_input(t, x, delta)`` (the dynamics' :meth:`TrimmedDynamics.aero_input`,
    clamped onto the domain). Between the steps the trimmed elevator ``z_steps[:, 3]``
    is interpolated linearly (the trim is only known where the integrator solved it;
    the caller re-trims a selected candidate on the surrogate). At the steps the
    candidates are ``z_steps`` themselves.
    """
    t_steps = np.asarray(t_steps, dtype=float)
    z_steps = _rows(z_steps)
    grid = np.arange(t_steps[0], t_steps[-1], step_s) if t_steps.size > 1 else t_steps[:0]
    off_step = grid[~np.isin(grid, t_steps)]
    t = np.concatenate([t_steps, off_step])
    order = np.argsort(t, kind="stable")
    if off_step.size == 0:
        return t_steps, z_steps
    delta = np.interp(off_step, t_steps, z_steps[:, IDX_DELTA])
    states = states_at(off_step)
    z_off = np.vstack(
        [
            aero_input(float(ti), x, float(d))
            for ti, x, d in zip(off_step, states, delta, strict=True)
        ]
    )
    return t[order], np.vstack([z_steps, z_off])[order]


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
    dedup_tol: Tolerance = DEDUP_TOL,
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
