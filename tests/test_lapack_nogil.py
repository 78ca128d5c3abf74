"""orchestrator/core/lapack.py: scipy's LAPACK without the GIL, bit for bit."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import pytest
from scipy.linalg.lapack import dpotrf, dpotri, dpotrs
from threadpoolctl import threadpool_limits

from altraj.orchestrator.core.lapack import potrf, potri, potrs, syrk_lower


def spd(n: int, seed: int = 0) -> np.ndarray:
    a = np.random.default_rng(seed).normal(size=(n, n))
    return a @ a.T + n * np.eye(n)


@pytest.mark.parametrize("n", [1, 7, 120])
def test_factor_inverse_and_solve_equal_scipys_to_the_bit(n: int) -> None:
    K = spd(n)
    L = np.asfortranarray(np.tril(K))
    assert potrf(L) == 0
    expected, info = dpotrf(K, lower=1, clean=1)
    assert info == 0
    np.testing.assert_array_equal(L, expected)
    b = np.random.default_rng(1).normal(size=(n, 3))
    np.testing.assert_array_equal(potrs(L, b), dpotrs(expected, b, lower=1)[0])
    np.testing.assert_array_equal(potrs(L, b[:, 0]), dpotrs(expected, b[:, 0], lower=1)[0])
    assert potri(L) == 0
    np.testing.assert_array_equal(L, dpotri(expected, lower=1)[0])
    np.testing.assert_allclose(np.tril(L) + np.tril(L, -1).T, np.linalg.inv(K), rtol=1e-10)


def test_a_matrix_that_is_not_positive_definite_reports_its_minor() -> None:
    K = np.asfortranarray(np.diag([1.0, 2.0, -1.0, 3.0]))
    assert potrf(K) == 3


def test_wrong_layouts_and_types_are_refused() -> None:
    with pytest.raises(ValueError, match="Fortran"):
        potrf(np.ascontiguousarray(spd(4)))  # C order
    with pytest.raises(ValueError, match="square float64"):
        potrf(np.asfortranarray(np.eye(3, 4)))
    with pytest.raises(ValueError, match="square float64"):
        potri(np.asfortranarray(np.eye(3, dtype=np.float32)))
    with pytest.raises(ValueError, match="rows"):
        potrs(np.asfortranarray(np.eye(3)), np.ones(4))


def woke_during(call: Callable[[], object]) -> bool:
    """Whether the main thread, sleeping 10 ms after another thread entered ``call``,
    woke (so ran Python) before ``call`` returned: it cannot while the call holds the GIL."""
    ready, times = threading.Event(), {}

    def worker() -> None:
        ready.set()
        call()
        times["end"] = time.perf_counter()

    thread = threading.Thread(target=worker)
    thread.start()
    ready.wait()
    time.sleep(0.01)
    woke = time.perf_counter()
    thread.join()
    return woke < times["end"]


def test_another_thread_runs_python_while_lapack_inverts() -> None:
    """A 2000 x 2000 inverse takes ~0.3 s; the main thread wakes from its 10 ms sleep
    meanwhile. With scipy.linalg.lapack's dpotri or dpotrf in its place (``overwrite``
    set, so that f2py makes no copy, which numpy does without the GIL) it wakes only
    after the call, 4 times out of 4 (checked by hand, 2026-12-20)."""
    L = np.asfortranarray(np.tril(spd(2000)))
    assert potrf(L) == 0
    with threadpool_limits(1, "blas"):
        assert woke_during(lambda: potri(L))


def test_the_rank_k_update_adds_a_a_transpose_to_the_lower_triangle_only() -> None:
    """syrk_lower against numpy's c + a a^T (scipy's f2py dsyrk holds the GIL)."""
    rng = np.random.default_rng(3)
    c = np.asfortranarray(rng.standard_normal((7, 7)))
    a = np.asfortranarray(rng.standard_normal((7, 3)))
    expected = c + a @ a.T
    before = c.copy()
    syrk_lower(c, a)
    np.testing.assert_allclose(np.tril(c), np.tril(expected), rtol=1e-13, atol=1e-13)
    np.testing.assert_array_equal(np.triu(c, 1), np.triu(before, 1))
    with pytest.raises(ValueError, match="Fortran-ordered"):
        syrk_lower(c, np.ascontiguousarray(a))
    with pytest.raises(ValueError, match="Fortran-ordered"):
        syrk_lower(c, np.asfortranarray(a[:5]))
