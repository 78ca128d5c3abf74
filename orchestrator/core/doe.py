"""Initial design of experiments: the adapted Latin hypercube (paper Sec. 3.1.2, 4.1).

A classical LHS is drawn in the unit cube [0, 1]^6, one column per variable of
z = (h [m], M [-], alpha [deg], delta [deg], far [-], m_prop [kg]). The columns of
(alpha, delta, far) are mapped linearly onto the whole domain: the trim decides
delta and the guidance decides alpha and far, so all their values matter. The
columns of (h, M, m_prop) are mapped onto a *flight corridor* around a prior
trajectory, so that no exact call is spent at, say, very high altitude and very
low Mach number together.

Corridor mapping
----------------
The corridor is a tube around the prior curve c(s) = (h, M, m_prop)_prior(s),
where s in [0, 1] is the along-track position: the prior's time span
[t_0, t_end] scaled to [0, 1], the prior's tables interpolated linearly in time.
A point of the tube needs four numbers: s and one cross-track offset per
corridor variable. Tying s to one of the three coordinates (say s = u_M, M on
the prior curve) would give Mach no cross-track spread, leave
``half_width_mach`` unused, and place the points on a 2-D surface of the 3-D
(h, M, m_prop) space, so a true trajectory that reaches a given Mach number
with another propellant mass than the prior would have no DoE point near it.
So s gets its own stratified coordinate: the design is drawn as one LHS in
[0, 1]^7 whose first six columns are the unit design (itself an LHS in
[0, 1]^6, as in the paper) and whose seventh column is s. Then

    h      = h_prior(s)      + (2 u_h - 1) * half_width_altitude_m
    M      = M_prior(s)      + (2 u_M - 1) * half_width_mach
    m_prop = m_prior(s)      + (2 u_m - 1) * half_width_propellant_kg

and every point is clipped to the domain. Both the offsets and the along-track
positions are stratified: the points are spread evenly along the prior, one per
1/n of its time span. Clipping (rather than reflecting) keeps the corridor where
the prior puts it; points the corridor pushes outside the domain land on its
boundary.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_H, IDX_MACH, IDX_MPROP, N_Z, Domain
from altraj.orchestrator.config import PriorCorridor

#: Columns scattered in the corridor around the prior, in the order of :func:`prior_at`;
#: the others (alpha, delta, far) are mapped onto the whole domain.
CORRIDOR_COLUMNS: tuple[int, ...] = (IDX_H, IDX_MACH, IDX_MPROP)


def _lhs(n: int, d: int, seed: int) -> NDArray[np.float64]:
    """(n, d) scrambled Latin hypercube in [0, 1)^d, reproducible from ``seed``.

    McKay, Beckman & Conover (1979): column j is (pi_j - u_j) / n with pi_j a random
    permutation of 1..n and u_j uniform on [0, 1). The draws are those of
    ``scipy.stats.qmc.LatinHypercube(d, rng=default_rng(seed)).random(n)`` (from the
    child Generator scipy spawns: all of u, then one shuffle per column), so the design
    is the same point for point (a test checks it); written out because importing
    ``scipy.stats`` costs ~0.6 s of start-up.
    """
    if n < 1:
        raise ValueError(f"a design needs at least one point, got n = {n}")
    # scipy draws from a child spawned off the Generator it is given
    rng = np.random.default_rng(np.random.SeedSequence(seed).spawn(1)[0])
    jitter = rng.uniform(size=(n, d))
    strata = np.tile(np.arange(1, n + 1), (d, 1))
    for column in strata:
        rng.shuffle(column)
    return (strata.T - jitter) / n


def unit_lhs(n: int, seed: int) -> NDArray[np.float64]:
    """(n, 6) Latin hypercube in the unit cube: each column has exactly one point in
    each of the n strata [i/n, (i+1)/n)."""
    return _lhs(n, N_Z, seed)


def prior_at(s: NDArray[np.float64], prior: PriorCorridor) -> NDArray[np.float64]:
    """The prior trajectory at along-track positions s in [0, 1], shape (n,) -> (n, 3):
    columns altitude [m], Mach [-], propellant [kg], linear in the prior's time table
    (a one-point table is a constant prior)."""
    times = np.asarray(prior.times_s, dtype=float)
    t = times[0] + np.asarray(s, dtype=float) * (times[-1] - times[0])
    return np.column_stack(
        [
            np.interp(t, times, table)
            for table in (prior.altitude_m, prior.mach, prior.propellant_kg)
        ]
    )


def corridor_map(
    unit: NDArray[np.float64],
    along_track: NDArray[np.float64],
    prior: PriorCorridor,
    domain: Domain,
) -> NDArray[np.float64]:
    """Map a unit design onto the corridor and the domain (see the module docstring).

    Parameters
    ----------
    unit:
        (n, 6) points in [0, 1]^6, columns in :data:`altraj.common.domain.Z_NAMES` order.
    along_track:
        (n,) along-track positions s in [0, 1] on the prior trajectory.

    Returns
    -------
    (n, 6) inputs z in physical units, inside ``domain``.
    """
    unit = np.asarray(unit, dtype=float)
    z = domain.from_unit(unit)
    half_widths = np.array(
        [prior.half_width_altitude_m, prior.half_width_mach, prior.half_width_propellant_kg]
    )
    offsets = (2.0 * unit[:, CORRIDOR_COLUMNS] - 1.0) * half_widths
    z[:, CORRIDOR_COLUMNS] = prior_at(along_track, prior) + offsets
    bounds = domain.bounds
    return np.clip(z, bounds[:, 0], bounds[:, 1])


def corridor_design(n: int, seed: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The unit design of the adapted LHS and its along-track positions.

    One LHS in [0, 1]^7, reproducible from ``seed``: returns its columns 0-5, the
    (n, 6) unit design (an LHS in [0, 1]^6), and its column 6, the (n,) along-track
    positions s (stratified too).
    """
    design = _lhs(n, N_Z + 1, seed)
    return design[:, :N_Z], design[:, N_Z]


def adapted_lhs(n: int, prior: PriorCorridor, domain: Domain, seed: int) -> NDArray[np.float64]:
    """(n, 6) adapted-LHS design (paper Sec. 3.1.2, 4.1), reproducible from ``seed``:
    :func:`corridor_design` mapped by :func:`corridor_map`.

    The "No infill" baseline (paper Sec. 4.4) is this function called with the size
    of the DoE it is compared against (a fresh design per size: an LHS is not nested).
    """
    unit, along_track = corridor_design(n, seed)
    return corridor_map(unit, along_track, prior, domain)
