"""Infill selection (paper Sec. 3.4, 4.4) and the greedy pool-filling batch."""

from __future__ import annotations

import numpy as np
import pytest

from altraj.common.domain import IDX_H, N_Y, N_Z
from altraj.orchestrator.config import DomainConfig
from altraj.orchestrator.core.infill import select_batch, select_gp, select_random

DOMAIN = DomainConfig().to_domain()
WIDTH = DOMAIN.bounds[:, 1] - DOMAIN.bounds[:, 0]


def trajectory(n: int = 10, seed: int = 0) -> np.ndarray:
    return DOMAIN.from_unit(np.random.default_rng(seed).uniform(0.1, 0.9, (n, N_Z)))


def variance_with_argmax(n: int, argmax: list[int], seed: int = 1) -> np.ndarray:
    """(n, 4) distinct variances in [0, 1) whose column j peaks (at 2) at step argmax[j]."""
    v = np.random.default_rng(seed).permutation(n * N_Y).reshape(n, N_Y) / (n * N_Y)
    v[argmax, range(N_Y)] = 2.0
    return v


# --------------------------------------------------------------------------- GP infill


def test_gp_picks_the_argmax_per_output_and_merges_equal_indices() -> None:
    z_k = trajectory()
    variance = variance_with_argmax(10, [3, 7, 3, 1])
    indices, z_sel = select_gp(z_k, variance, np.empty((0, N_Z)), DOMAIN)
    assert indices.tolist() == [3, 7, 1]
    np.testing.assert_array_equal(z_sel, z_k[[3, 7, 1]])


def test_gp_picks_one_point_when_all_outputs_agree() -> None:
    z_k = trajectory()
    indices, _ = select_gp(z_k, variance_with_argmax(10, [4] * 4), None, DOMAIN)
    assert indices.tolist() == [4]


def test_gp_skips_a_known_point_and_takes_that_outputs_next_best() -> None:
    z_k = trajectory()
    variance = variance_with_argmax(10, [3, 7, 5, 1])
    variance[8, 1] = 1.5  # output 1's second best: a step no other output picks
    known = z_k[[7]] + 1e-9 * WIDTH  # 1e-9 apart in the unit cube: the same point
    indices, _ = select_gp(z_k, variance, known, DOMAIN)
    assert indices.tolist() == [3, 8, 5, 1]


def test_gp_dedup_tolerance_is_in_the_unit_cube() -> None:
    z_k = trajectory()
    variance = variance_with_argmax(10, [3, 3, 3, 3])
    close_but_new = z_k[[3]].copy()
    close_but_new[0, IDX_H] += 1e-4 * WIDTH[IDX_H]  # 2.5 m in altitude: new information
    assert select_gp(z_k, variance, close_but_new, DOMAIN)[0].tolist() == [3]
    assert select_gp(z_k, variance, close_but_new, DOMAIN, dedup_tol=1e-3)[0].tolist() != [3]


def test_gp_fallback_that_lands_on_a_chosen_point_merges() -> None:
    z_k = trajectory()
    variance = variance_with_argmax(10, [3, 7, 3, 3])
    variance[2, [0, 2, 3]] = 1.5  # the second best of outputs 0, 2 and 3 is step 2
    indices, _ = select_gp(z_k, variance, z_k[[3]], DOMAIN)
    assert indices.tolist() == [2, 7]  # outputs 2 and 3 fall back on step 2 and merge


def test_gp_treats_repeated_trajectory_points_as_one() -> None:
    z_k = trajectory()
    z_k[6] = z_k[3]  # a stalled integrator: two steps, one point
    variance = variance_with_argmax(10, [3, 6, 3, 3])
    assert select_gp(z_k, variance, None, DOMAIN)[0].tolist() == [3]


def test_gp_returns_nothing_when_every_step_is_known() -> None:
    z_k = trajectory()
    indices, z_sel = select_gp(z_k, variance_with_argmax(10, [0, 1, 2, 3]), z_k, DOMAIN)
    assert indices.shape == (0,) and z_sel.shape == (0, N_Z)


def test_gp_checks_shapes() -> None:
    with pytest.raises(ValueError, match="10 trajectory steps but 9"):
        select_gp(trajectory(), np.ones((9, N_Y)), None, DOMAIN)
    with pytest.raises(ValueError, match="shape"):
        select_gp(trajectory(), np.ones((10, N_Y)), np.ones((2, 5)), DOMAIN)


# ----------------------------------------------------------------------- random infill


def test_random_picks_count_distinct_trajectory_steps_not_known() -> None:
    z_k = trajectory(30)
    known = z_k[:10]
    indices, z_sel = select_random(z_k, 4, known, DOMAIN, np.random.default_rng(3))
    assert len(indices) == 4 == len(set(indices.tolist()))
    assert np.all(indices >= 10)
    np.testing.assert_array_equal(z_sel, z_k[indices])


def test_random_is_reproducible_and_actually_random() -> None:
    z_k = trajectory(30)
    draws = {
        tuple(select_random(z_k, 3, None, DOMAIN, np.random.default_rng(s))[0]) for s in range(20)
    }
    assert len(draws) > 10
    a = select_random(z_k, 3, None, DOMAIN, np.random.default_rng(7))[0]
    np.testing.assert_array_equal(
        a, select_random(z_k, 3, None, DOMAIN, np.random.default_rng(7))[0]
    )


def test_random_returns_fewer_when_few_steps_are_new() -> None:
    z_k = trajectory(5)
    z_k[4] = z_k[3]
    indices, _ = select_random(z_k, 4, z_k[:2], DOMAIN, np.random.default_rng(0))
    assert sorted(indices.tolist()) in ([2, 3], [2, 4])


# ------------------------------------------------------------------------ greedy batch


class ExactGP:
    """Noise-free-ish GP variances with an ARD RBF kernel in the unit cube, recomputed
    from scratch on the DoE plus the extra points: what the GP bank's
    conditioned-variance callable must return."""

    def __init__(self, Z: np.ndarray, length_scales: np.ndarray, amplitudes: np.ndarray) -> None:
        self.U = DOMAIN.to_unit(Z)
        self.length_scales = np.broadcast_to(length_scales, (N_Y, N_Z))
        self.amplitudes = np.asarray(amplitudes, dtype=float)

    def _kernel(self, j: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = (a[:, None, :] - b[None, :, :]) / self.length_scales[j]
        return self.amplitudes[j] * np.exp(-0.5 * np.sum(d**2, axis=-1))

    def __call__(self, z_query: np.ndarray, z_extra: np.ndarray) -> np.ndarray:
        X = np.vstack([self.U, DOMAIN.to_unit(z_extra.reshape(-1, N_Z))])
        q = DOMAIN.to_unit(z_query)
        out = np.empty((q.shape[0], N_Y))
        for j in range(N_Y):
            K = self._kernel(j, X, X) + 1e-10 * self.amplitudes[j] * np.eye(len(X))
            kq = self._kernel(j, q, X)
            out[:, j] = self.amplitudes[j] - np.sum(kq * np.linalg.solve(K, kq.T).T, axis=1)
        return out


def line(u_h: np.ndarray) -> np.ndarray:
    """Points with unit altitude u_h and every other unit coordinate 0.5."""
    u = np.full((len(u_h), N_Z), 0.5)
    u[:, IDX_H] = u_h
    return DOMAIN.from_unit(u)


def test_batch_first_pick_is_the_max_variance_point() -> None:
    z_k = trajectory(25, seed=4)
    Z = trajectory(8, seed=5)
    gp = ExactGP(Z, np.full(N_Z, 0.4), np.ones(N_Y))
    indices, z_sel = select_batch(z_k, 1, gp, Z, DOMAIN)
    assert indices.tolist() == [int(np.argmax(gp(z_k, np.empty((0, N_Z)))[:, 0]))]
    np.testing.assert_array_equal(z_sel, z_k[indices])


def test_batch_second_pick_uses_the_variance_conditioned_on_the_first() -> None:
    u_h = np.linspace(0.1, 0.9, 17)
    z_k = line(u_h)
    Z = line(np.array([0.45]))
    gp = ExactGP(Z, np.full(N_Z, 0.2), np.ones(N_Y))
    unconditioned = gp(z_k, np.empty((0, N_Z)))[:, 0]
    first, second_unconditioned = np.argsort(-unconditioned)[:2]
    assert u_h[first] == pytest.approx(0.9) and u_h[second_unconditioned] == pytest.approx(0.85)
    indices, _ = select_batch(z_k, 2, gp, Z, DOMAIN)
    # conditioned on u_h = 0.9, its neighbour is well known: the other end goes next
    assert indices.tolist() == [first, 0]


def test_batch_conditions_on_pending_points_and_never_repeats_them() -> None:
    u_h = np.linspace(0.1, 0.9, 17)
    z_k = line(u_h)
    Z = line(np.array([0.45]))
    gp = ExactGP(Z, np.full(N_Z, 0.2), np.ones(N_Y))
    indices, _ = select_batch(z_k, 1, gp, Z, DOMAIN, pending=z_k[[16]])
    assert indices.tolist() == [0]


def test_batch_returns_fewer_when_few_steps_are_new() -> None:
    z_k = line(np.array([0.2, 0.5, 0.8]))
    gp = ExactGP(z_k[:1], np.full(N_Z, 0.2), np.ones(N_Y))
    indices, _ = select_batch(z_k, 5, gp, z_k[:1], DOMAIN, pending=z_k[[2]])
    assert indices.tolist() == [1]


class TableVariance:
    """A fixed variance table that conditioning zeroes at the extra points only:
    isolates the selection criterion from the GP."""

    def __init__(self, z_k: np.ndarray, table: np.ndarray) -> None:
        self.z_k, self.table = z_k, table

    def __call__(self, z_query: np.ndarray, z_extra: np.ndarray) -> np.ndarray:
        out = self.table.copy()
        for z in z_extra:
            out[np.all(z_query == z, axis=1)] = 0.0
        return out


def table(columns: list[list[float]]) -> np.ndarray:
    t = np.zeros((len(columns[0]), N_Y))
    t[:, : len(columns)] = np.array(columns).T
    return t


def test_batch_normalises_each_output_by_its_own_maximum() -> None:
    # output 0 in large units peaks at step 0, output 1 in tiny units at step 3
    z_k = trajectory(4)
    t = table([[100.0, 90.0, 80.0, 1.0], [1e-6, 2e-6, 3e-6, 1e-5]])
    indices, _ = select_batch(z_k, 2, TableVariance(z_k, t), None, DOMAIN)
    assert indices.tolist() == [0, 3]  # raw variances would have picked 0 then 1


def test_batch_breaks_ties_on_the_maximum_by_the_sum_over_outputs() -> None:
    z_k = trajectory(4)
    t = table([[100.0, 90.0, 80.0, 50.0], [1e-6, 2e-6, 3e-6, 1e-5]])
    # steps 0 and 3 both score 1 (each an output's optimum); step 3 sums 1.5, step 0 1.1
    assert select_batch(z_k, 1, TableVariance(z_k, t), None, DOMAIN)[0].tolist() == [3]


def test_batch_ignores_an_output_with_no_variance() -> None:
    z_k = trajectory(3)
    t = table([[1.0, 3.0, 2.0], [0.0, 0.0, 0.0]])
    assert select_batch(z_k, 1, TableVariance(z_k, t), None, DOMAIN)[0].tolist() == [1]


# --------------------------------------------------------------------------- continuous candidates


def test_scaled_dedup_tolerance_per_variable() -> None:
    from altraj.orchestrator.core.infill import dedup_tolerance

    scales = np.array([[0.5, 2.0, 0.1, 1e-9, 30.0, 1.0], [0.2, 4.0, 0.3, 1.0, 30.0, 1.0]])
    np.testing.assert_allclose(
        dedup_tolerance(scales), [0.01, 0.1, 0.005, 1e-6, 1.0, 0.05], rtol=1e-12
    )
    z_k = trajectory()
    variance = variance_with_argmax(10, [3, 3, 3, 3])
    near = z_k[[3]].copy()
    near[0, IDX_H] += 0.004 * WIDTH[IDX_H]  # inside 0.005 in altitude, outside 0.001
    tol = np.full(N_Z, 0.001)
    assert select_gp(z_k, variance, near, DOMAIN, tol)[0].tolist() == [3]
    tol[IDX_H] = 0.005
    assert select_gp(z_k, variance, near, DOMAIN, tol)[0].tolist() != [3]


def test_farthest_is_the_fallback_and_empty_only_for_exact_repeats() -> None:
    from altraj.orchestrator.core.infill import select_farthest

    z_k = trajectory()
    known = z_k[[0, 1, 2, 3, 4, 5, 6, 7, 8]] + 1e-5 * WIDTH  # near every step but step 9
    assert select_gp(z_k, variance_with_argmax(10, [0, 1, 2, 3]), known, DOMAIN, 0.5)[0].size
    indices, z_sel = select_farthest(z_k, known, DOMAIN, 0.5)
    assert indices.tolist() == [9] and np.array_equal(z_sel, z_k[[9]])
    assert select_farthest(z_k, z_k, DOMAIN, 0.5)[0].size == 0
    assert select_farthest(z_k, None, DOMAIN)[0].size == 1


def test_farthest_tops_up_greedily_each_pick_counting_the_ones_before() -> None:
    """count > 1: greedy maximin along a line of candidates; the second pick is the
    far end from the first, not the first's neighbour (the one-at-a-time farthest)."""
    from altraj.orchestrator.core.infill import select_farthest

    line = np.linspace(0.1, 0.9, 9)[:, None] * np.ones(N_Z)  # a diagonal of the cube
    z_k = DOMAIN.from_unit(line)
    known = z_k[[0]]  # one end known
    indices, _ = select_farthest(z_k, known, DOMAIN, 0.5, count=3)
    assert indices[:2].tolist() == [8, 4]  # the far end, then the middle of the gap
    assert indices[2] in (2, 6)  # then a middle of one of the two equal gaps
    assert select_farthest(z_k, known, DOMAIN, 0.5, count=1)[0].tolist() == [8]
    # asked for more than there are: every candidate not an exact repeat, once
    many, _ = select_farthest(z_k, known, DOMAIN, 0.5, count=20)
    assert sorted(many.tolist()) == list(range(1, 9))


def test_candidates_follow_the_dense_trajectory_between_steps() -> None:
    from altraj.orchestrator.core.infill import trajectory_candidates

    t_steps = np.array([0.0, 1.0, 2.5])
    z_steps = np.column_stack([t_steps * 10, t_steps, t_steps, [0.0, 1.0, 4.0], t_steps, t_steps])

    def states_at(t):
        return np.column_stack([t**2, t, t, t, t])

    def aero_input(t, x, delta):
        return np.array([[x[0], t, t, delta, t, t]])

    t, z = trajectory_candidates(t_steps, z_steps, states_at, aero_input, step_s=0.5)
    np.testing.assert_allclose(t, [0.0, 0.5, 1.0, 1.5, 2.0, 2.5])
    np.testing.assert_array_equal(z[[0, 2, 5]], z_steps)  # the steps themselves
    np.testing.assert_allclose(z[[1, 3, 4], 0], [0.25, 2.25, 4.0])  # from the dense states
    np.testing.assert_allclose(z[[1, 3, 4], 3], [0.5, 2.0, 3.0])  # elevator interpolated
