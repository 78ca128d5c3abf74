"""scipy at start-up: the functions of the first iteration without the rest of their
packages, and without numpy's tools that scipy's first import would import.

``scipy.optimize``'s ``__init__`` imports every solver it offers (linprog with HiGHS,
shgo with ``scipy.spatial``, differential evolution, ...) and ``scipy.spatial``'s its
kd-trees, qhull, rotations and, through ``distance``, ``scipy.special``: together
~0.2-0.3 s of ``altraj study``'s start-up (issue 15), for a first iteration that uses
L-BFGS-B (``minimize``, from ``scipy.optimize._minimize``) for the GP fit, ``brentq``
(``scipy.optimize._zeros_py``) for the trim's safeguard, both by
:func:`scipy_optimize`, and the squared-Euclidean kernel of ``cdist``
(:func:`sqeuclidean`, ``scipy.spatial._distance_pybind``) alone. They are scipy's own
functions, so results are the same to the bit; where scipy's layout differs (another
version), they are taken from the public modules instead.

:func:`submodule` imports ``package.name`` with the package's ``__init__`` deferred:
the package's module object is created from its spec and put in ``sys.modules``
(what the import system does just before it runs ``__init__``), ``name`` is imported
under it, and the ``__init__`` runs, in that same module object, the first time a
public attribute the package does not have yet is asked for (a PEP 562
``__getattr__``; private names are the submodules the import system probes for):
``from scipy.optimize import root`` or ``scipy.spatial.KDTree`` anywhere later
completes the package, whose ``__init__`` reuses the submodules already imported.

:func:`defer_numpy_tools` leaves :data:`NUMPY_TOOLS` to their first use.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
from collections.abc import Callable
from functools import cache, partial
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

NUMPY_TOOLS = ("f2py", "testing", "polynomial", "ctypeslib", "rec", "char", "strings")
"""numpy submodules that ``import numpy`` leaves to their first use, but that scipy's
array-API layer imports all the same at scipy's first import: it copies numpy's
namespace (``scipy._lib.array_api_compat.numpy``: ``from numpy import *`` and
``hasattr`` on every name of ``dir(numpy)``, numpy's lazy ``__getattr__`` then importing
each). f2py (its Fortran-parsing regular expressions), the test tools (unittest) and the
others: 0.10-0.14 s of CPU of ``import scipy.linalg`` (0.26-0.30 s -> 0.14-0.16 s with
these and ``numpy.ma``, 2026-12-21 20:37 UTC, load 10); none is used by a study
(``numpy.ma`` is: scipy.linalg's argument checks ask ``np.ma.isMaskedArray``)."""

_lock = threading.RLock()  # the four fits run in threads
_deferred: set[str] = set()  # packages whose __init__ has not run yet


def defer_numpy_tools() -> None:
    """Put those of :data:`NUMPY_TOOLS` not imported yet in ``sys.modules`` (and on
    ``numpy``) as lazy modules (:class:`importlib.util.LazyLoader`): each is executed at
    its first attribute access, as it would be imported at its first use, and copying
    the module object (what scipy does) does not execute it. Call before scipy is first
    imported; the ``altraj`` command does, first thing (importing the library does not:
    a library leaves its user's import machinery alone)."""
    with _lock:
        for name in NUMPY_TOOLS:
            full = f"numpy.{name}"
            if full in sys.modules or name in vars(np):
                continue
            spec = importlib.util.find_spec(full)
            if spec is None or spec.loader is None:
                continue
            loader = importlib.util.LazyLoader(spec.loader)
            spec.loader = loader
            module = importlib.util.module_from_spec(spec)
            sys.modules[full] = module
            loader.exec_module(module)
            setattr(np, name, module)  # as the import system binds a submodule


def submodule(package: str, name: str) -> ModuleType:
    """``package.name``, importing as little of ``package`` as it needs (module doc);
    a plain import when ``package`` is imported already."""
    with _lock:
        if package not in sys.modules:
            _defer_init(package)
        try:
            return importlib.import_module(f"{package}.{name}")
        except BaseException:
            complete(package)  # no half-imported package is left behind
            raise


def _defer_init(package: str) -> None:
    spec = importlib.util.find_spec(package)
    if spec is None or spec.loader is None or spec.submodule_search_locations is None:
        return  # not a package from files: imported normally by the caller
    module = importlib.util.module_from_spec(spec)

    def missing(attr: str) -> Any:  # the module's __getattr__: attributes it lacks
        if attr.startswith("_") and not attr.endswith("__"):
            # a private submodule the import system is about to import
            # (``from . import _lbfgsb`` asks hasattr first): not a reason to complete
            raise AttributeError(f"module {package!r} has no attribute {attr!r}")
        complete(package)
        return getattr(module, attr)  # an AttributeError here if __init__ lacks it too

    module.__getattr__ = missing  # type: ignore[method-assign]
    _deferred.add(package)
    sys.modules[package] = module
    parent, _, child = package.rpartition(".")
    if parent:
        setattr(sys.modules[parent], child, module)  # as the import system binds it


def complete(package: str) -> None:
    """Run the deferred ``__init__`` of ``package`` (nothing if it ran or was never
    deferred)."""
    with _lock:
        if package not in _deferred:
            return
        _deferred.discard(package)
        module = sys.modules[package]
        del module.__getattr__
        assert module.__spec__ is not None and module.__spec__.loader is not None
        try:
            module.__spec__.loader.exec_module(module)
        except BaseException:
            del sys.modules[package]  # as the import system drops a module that failed
            raise


@cache
def scipy_optimize(name: str, defined_in: str) -> Callable[..., Any]:
    """``scipy.optimize.<name>`` (the same function), from ``scipy.optimize.<defined_in>``,
    the private module defining it: e.g. ``("minimize", "_minimize")``,
    ``("brentq", "_zeros_py")``."""
    try:
        return getattr(submodule("scipy.optimize", defined_in), name)  # type: ignore[no-any-return]
    except (ImportError, AttributeError):  # another layout of scipy: the public name
        return getattr(importlib.import_module("scipy.optimize"), name)  # type: ignore[no-any-return]


@cache
def _distance_kernel(function: str) -> Callable[..., Any]:
    """The squared-Euclidean kernel ``scipy.spatial.distance.<function>`` (``"cdist"`` or
    ``"pdist"``) calls for that metric; where scipy's layout differs (another version),
    the public function with the metric."""
    try:
        return getattr(submodule("scipy.spatial", "_distance_pybind"), f"{function}_sqeuclidean")  # type: ignore[no-any-return]
    except (ImportError, AttributeError):
        public = getattr(importlib.import_module("scipy.spatial.distance"), function)
        return partial(public, metric="sqeuclidean")


def sqeuclidean(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``scipy.spatial.distance.cdist(a, b, "sqeuclidean")``: (m, k) squared Euclidean
    distances between the rows of a (m, d) and b (k, d); the kernel cdist calls for
    this metric, without its argument checks (the bank's arrays are 2-D float64)."""
    return _distance_kernel("cdist")(np.asarray(a), np.asarray(b))  # type: ignore[no-any-return]


def pairwise_sqeuclidean(u: NDArray[np.float64]) -> NDArray[np.float64]:
    """``scipy.spatial.distance.pdist(u, "sqeuclidean")``: the n (n - 1) / 2 squared
    Euclidean distances between the rows of u (n, d), pairs (a, b), a < b, in row order;
    the kernel pdist calls for this metric, without its argument checks."""
    return _distance_kernel("pdist")(np.asarray(u))  # type: ignore[no-any-return]
