"""Start-up (issue 15): scipy's L-BFGS-B, brentq and cdist kernel without the rest of
scipy.optimize and scipy.spatial (orchestrator/core/scipy_lean.py), the same functions
as the public ones; a package completed later is the whole package. And the four fits
of a small training set run serially (two threads only contend for the GIL there)."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial.distance import cdist

from altraj.orchestrator.config import DomainConfig, SurrogateConfig
from altraj.orchestrator.core import gp
from altraj.orchestrator.core.scipy_lean import sqeuclidean

# imported by scipy.optimize's and scipy.spatial's __init__, not by what the GP uses
REST_OF_SCIPY = (
    "scipy.optimize._linprog",
    "scipy.optimize._shgo",
    "scipy.optimize._differentialevolution",
    "scipy.spatial.distance",
    "scipy.spatial.transform",
    "scipy.special",
    "scipy.fft",
)


def _fresh(code: str) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    return done.stdout.strip().splitlines()[-1]


def test_the_squared_distances_are_cdists_to_the_bit() -> None:
    rng = np.random.default_rng(3)
    for m, k in ((1, 1), (1, 20), (20, 20), (37, 5), (300, 41)):
        a = rng.uniform(size=(m, 6)) * 10.0 ** rng.uniform(-3, 3, 6)
        b = rng.uniform(size=(k, 6)) * 10.0 ** rng.uniform(-3, 3, 6)
        np.testing.assert_array_equal(sqeuclidean(a, b), cdist(a, b, "sqeuclidean"))
    c = rng.uniform(size=(30, 12))[::2, ::2]  # strided views, as the bank's slices
    np.testing.assert_array_equal(sqeuclidean(c, c[3:]), cdist(c, c[3:], "sqeuclidean"))


def test_a_fit_and_a_trim_safeguard_import_only_what_they_use_then_the_rest_on_demand() -> None:
    code = (
        "import sys\n"
        "import numpy as np\n"
        "from altraj.orchestrator.config import DomainConfig, SurrogateConfig\n"
        "from altraj.orchestrator.core.gp import GPBank\n"
        "from altraj.orchestrator.core.scipy_lean import scipy_optimize\n"
        "rng = np.random.default_rng(0)\n"
        "u = rng.uniform(size=(12, 6))\n"
        "domain = DomainConfig().to_domain()\n"
        "bank = GPBank(domain, SurrogateConfig(restarts=1), seed=1)\n"
        "bank.fit(domain.from_unit(u), np.column_stack([u[:, 0], u[:, 1], u[:, 2], u[:, 3]]))\n"
        "bank.predict_variance(domain.from_unit(u[:3]))\n"
        "root = scipy_optimize('brentq', '_zeros_py')(lambda x: x - 0.25, 0.0, 1.0)\n"
        f"lean = [m for m in {REST_OF_SCIPY!r} if m in sys.modules]\n"
        "import scipy.optimize, scipy.spatial\n"
        "from scipy.optimize import brentq, minimize, shgo\n"
        "from scipy.spatial.distance import cdist\n"
        "same = (minimize is scipy_optimize('minimize', '_minimize')\n"
        "        and brentq is scipy_optimize('brentq', '_zeros_py'))\n"
        "whole = callable(shgo) and callable(scipy.spatial.KDTree) and callable(cdist)\n"
        "print(lean, round(root, 12), same, whole)\n"
    )
    assert _fresh(code) == "[] 0.25 True True"


def test_an_imported_package_is_used_as_it_is() -> None:
    code = (
        "import scipy.optimize\n"
        "from altraj.orchestrator.core.scipy_lean import scipy_optimize\n"
        "print(scipy_optimize('minimize', '_minimize') is scipy.optimize.minimize)\n"
    )
    assert _fresh(code) == "True"


def test_a_scipy_without_the_private_module_falls_back_on_the_public_name() -> None:
    code = (
        "from altraj.orchestrator.core.scipy_lean import scipy_optimize\n"
        "brentq = scipy_optimize('brentq', '_no_such_module')\n"
        "import scipy.optimize\n"
        "print(brentq is scipy.optimize.brentq, callable(scipy.optimize.shgo))\n"
    )
    assert _fresh(code) == "True True"


@pytest.mark.parametrize("n, threaded", [(20, False), (gp.THREADED_FIT_POINTS, True)])
def test_the_four_fits_run_in_threads_only_from_threaded_fit_points(
    monkeypatch: pytest.MonkeyPatch, n: int, threaded: bool
) -> None:
    pools: list[int] = []

    class Recorded(gp.ThreadPoolExecutor):
        def __init__(self, workers: int) -> None:
            pools.append(workers)
            super().__init__(workers)

    monkeypatch.setattr(gp, "ThreadPoolExecutor", Recorded)
    domain = DomainConfig().to_domain()
    u = np.random.default_rng(4).uniform(size=(n, 6))
    bank = gp.GPBank(domain, SurrogateConfig(restarts=0, fit_threads=2), seed=1)
    bank.fit(domain.from_unit(u), np.column_stack([u[:, 0], u[:, 1] ** 2, u[:, 2], u[:, 3]]))
    assert pools == ([2] if threaded else [])


def test_numpys_tools_copied_by_scipy_are_imported_at_their_first_use_only() -> None:
    code = (
        "import sys\n"
        "from altraj.orchestrator.core.scipy_lean import NUMPY_TOOLS, defer_numpy_tools\n"
        "defer_numpy_tools()  # what the altraj command does first\n"
        "import altraj.orchestrator.study\n"
        "import numpy as np, scipy.linalg\n"
        "kinds = {n: type(sys.modules[f'numpy.{n}']).__name__ for n in NUMPY_TOOLS}\n"
        "lazy = {'f2py', 'testing'} <= {n for n, kind in kinds.items() if kind == '_LazyModule'}\n"
        "heavy = [m for m in ('numpy.f2py.crackfortran', 'unittest') if m in sys.modules]\n"
        "from numpy.testing import assert_array_equal\n"
        "assert_array_equal(np.polynomial.Polynomial([1, 2])(np.arange(2.0)), [1.0, 3.0])\n"
        "print(lazy, heavy, callable(np.f2py.run_main))\n"
    )
    assert _fresh(code) == "True [] True"


def test_importing_the_library_leaves_numpys_import_machinery_alone() -> None:
    code = (
        "import sys\n"
        "import altraj.orchestrator.study, altraj.orchestrator.core.gp\n"
        "from altraj.orchestrator.core.scipy_lean import NUMPY_TOOLS\n"
        "print(sorted(n for n in NUMPY_TOOLS if f'numpy.{n}' in sys.modules\n"
        "      and type(sys.modules[f'numpy.{n}']).__name__ == '_LazyModule'))\n"
    )
    assert _fresh(code) == "[]"
