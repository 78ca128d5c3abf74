"""The scipy functions of the first iteration, without the rest of their packages.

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
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import threading
from collections.abc import Callable
from functools import cache
from types import ModuleType
from typing import Any

import numpy as np
from numpy.typing import NDArray

_lock = threading.RLock()  # the four fits run in threads
_deferred: set[str] = set()  # packages whose __init__ has not run yet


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
        module.__spec__.loader.exec_module(module)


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
def _sqeuclidean_kernel() -> Callable[[NDArray[np.float64], NDArray[np.float64]], Any]:
    try:
        return submodule("scipy.spatial", "_distance_pybind").cdist_sqeuclidean  # type: ignore[no-any-return]
    except (ImportError, AttributeError):
        from scipy.spatial.distance import cdist

        return lambda a, b: cdist(a, b, "sqeuclidean")


def sqeuclidean(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``scipy.spatial.distance.cdist(a, b, "sqeuclidean")``: (m, k) squared Euclidean
    distances between the rows of a (m, d) and b (k, d); the kernel cdist calls for
    this metric, without its argument checks (the bank's arrays are 2-D float64)."""
    return _sqeuclidean_kernel()(np.asarray(a), np.asarray(b))  # type: ignore[no-any-return]
