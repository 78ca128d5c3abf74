"""Adapted LHS (paper Sec. 3.1.2): stratification, corridor mapping, clipping, seeds."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import IDX_ALPHA, IDX_DELTA, IDX_FAR, IDX_H, IDX_MACH, IDX_MPROP, Domain
from altraj.orchestrator.config import DomainConfig, PriorCorridor
from altraj.orchestrator.core.doe import (
    _lhs,
    adapted_lhs,
    corridor_design,
    corridor_map,
    prior_at,
    unit_lhs,
)

DOMAIN = DomainConfig().to_domain()
# wide enough in h, M, m_prop that the corridor never touches it
WIDE = Domain(lower=(0.0, 0.0, -4.0, -20.0, 0.0, -1e5), upper=(1e5, 50.0, 10.0, 20.0, 0.04, 1e5))
PRIOR = PriorCorridor(
    times_s=[0.0, 60.0, 120.0],
    altitude_m=[20_000.0, 26_000.0, 30_000.0],
    mach=[5.0, 6.0, 8.0],
    propellant_kg=[1000.0, 700.0, 400.0],
    half_width_altitude_m=2000.0,
    half_width_mach=0.4,
    half_width_propellant_kg=100.0,
)


def assert_stratified(u: np.ndarray) -> None:
    """Each column holds exactly one point in each of the n strata [i/n, (i+1)/n)."""
    n = u.shape[0]
    assert np.all((u >= 0) & (u < 1))
    for col in np.atleast_2d(u.T):
        assert sorted(np.floor(col * n).astype(int)) == list(range(n))


@pytest.mark.parametrize("n", [1, 7, 20, 64])
def test_unit_lhs_has_one_point_per_stratum(n: int) -> None:
    u = unit_lhs(n, seed=3)
    assert u.shape == (n, 6)
    assert_stratified(u)


def test_corridor_design_unit_and_along_track_are_stratified() -> None:
    unit, s = corridor_design(30, seed=5)
    assert unit.shape == (30, 6) and s.shape == (30,)
    assert_stratified(unit)
    assert_stratified(s[:, None])


def test_seeded_reproducibility() -> None:
    a = adapted_lhs(20, PRIOR, DOMAIN, seed=11)
    np.testing.assert_array_equal(a, adapted_lhs(20, PRIOR, DOMAIN, seed=11))
    assert not np.allclose(a, adapted_lhs(20, PRIOR, DOMAIN, seed=12))
    np.testing.assert_array_equal(unit_lhs(9, 4), unit_lhs(9, 4))


def test_prior_at_interpolates_the_time_table() -> None:
    # s = 0.25 -> t = 30 s, halfway through the first segment; s = 0.75 -> t = 90 s
    got = prior_at(np.array([0.0, 0.25, 0.5, 0.75, 1.0]), PRIOR)
    expected = [
        [20_000.0, 5.0, 1000.0],
        [23_000.0, 5.5, 850.0],
        [26_000.0, 6.0, 700.0],
        [28_000.0, 7.0, 550.0],
        [30_000.0, 8.0, 400.0],
    ]
    np.testing.assert_allclose(got, expected)


def test_one_point_prior_is_constant() -> None:
    prior = PriorCorridor(times_s=[0.0], altitude_m=[25_000.0], mach=[6.0], propellant_kg=[500.0])
    np.testing.assert_allclose(prior_at(np.array([0.0, 0.6]), prior), [[25_000, 6, 500]] * 2)


def test_corridor_offsets_follow_the_prior_at_the_along_track_position() -> None:
    unit, s = corridor_design(40, seed=2)
    z = corridor_map(unit, s, PRIOR, WIDE)
    centre = prior_at(s, PRIOR)
    half = [PRIOR.half_width_altitude_m, PRIOR.half_width_mach, PRIOR.half_width_propellant_kg]
    for c, col in enumerate((IDX_H, IDX_MACH, IDX_MPROP)):
        offset = z[:, col] - centre[:, c]
        assert np.all(np.abs(offset) <= half[c])
        np.testing.assert_allclose(offset, (2 * unit[:, col] - 1) * half[c])
        # the corridor is spread across its whole width, not collapsed on the prior
        assert offset.min() < -0.9 * half[c] and offset.max() > 0.9 * half[c]


def test_adapted_lhs_is_corridor_map_of_corridor_design() -> None:
    unit, s = corridor_design(20, seed=8)
    np.testing.assert_array_equal(
        adapted_lhs(20, PRIOR, WIDE, seed=8), corridor_map(unit, s, PRIOR, WIDE)
    )


def test_alpha_delta_far_span_the_full_domain() -> None:
    n = 20
    z = adapted_lhs(n, PRIOR, DOMAIN, seed=0)
    u = DOMAIN.to_unit(z)
    for col in (IDX_ALPHA, IDX_DELTA, IDX_FAR):
        assert_stratified(u[:, [col]])  # one point per 1/n of the whole range


def test_altitude_stays_in_the_corridor_not_the_domain() -> None:
    z = adapted_lhs(50, PRIOR, DOMAIN, seed=1)
    assert z[:, IDX_H].min() >= 20_000.0 - 2000.0
    assert z[:, IDX_H].max() <= 30_000.0 + 2000.0
    assert z[:, IDX_MACH].max() <= 8.4


def test_everything_is_clipped_to_the_domain() -> None:
    broad = PriorCorridor(
        half_width_altitude_m=50_000.0, half_width_mach=10.0, half_width_propellant_kg=1e4
    )
    z = adapted_lhs(40, broad, DOMAIN, seed=4)
    DOMAIN.check(z)  # raises if any value is outside
    bounds = DOMAIN.bounds
    for col in (IDX_H, IDX_MACH, IDX_MPROP):
        # such a broad corridor must be pushing points onto both bounds
        assert np.any(z[:, col] == bounds[col, 0]) and np.any(z[:, col] == bounds[col, 1])


def test_rejects_an_empty_design() -> None:
    with pytest.raises(ValueError, match="at least one point"):
        unit_lhs(0, seed=0)


@pytest.mark.parametrize(("n", "d", "seed"), [(1, 6, 0), (20, 6, 3), (57, 7, 11)])
def test_lhs_is_scipys_latin_hypercube_point_for_point(n: int, d: int, seed: int) -> None:
    from scipy.stats import qmc

    expected = qmc.LatinHypercube(d=d, rng=np.random.default_rng(seed)).random(n)
    np.testing.assert_array_equal(_lhs(n, d, seed), expected)
