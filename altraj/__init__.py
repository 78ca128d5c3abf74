"""altraj: active-learning trajectory simulation of an air-breathing hypersonic vehicle.

The installed distribution has one namespace: ``altraj.common`` (what both sides
speak), ``altraj.orchestrator`` (science core and service), ``altraj.worker``
(worker and adapters) and ``altraj.bench`` (benchmarks). In a checkout these are the
top-level folders ``common/``, ``orchestrator/``, ``worker/`` and ``bench/``.

The Python API (docs/python.md) is imported on first use, so ``import altraj`` stays
cheap::

    import altraj
    config = altraj.load_config(None)             # the example ascent
    study = altraj.Study(config, altraj.LocalEvaluator(altraj.evaluate_point))
    summary = study.run()
    tables = altraj.load_study("altraj-run.h5")   # pandas tables (extra "data")
"""

from importlib import import_module
from typing import Any

# public name -> module that defines it (imported lazily by __getattr__)
_API = {
    "load_config": "altraj.orchestrator.config",
    "StudyConfig": "altraj.orchestrator.config",
    "Study": "altraj.orchestrator.study",
    "StudySummary": "altraj.orchestrator.study",
    "LocalEvaluator": "altraj.orchestrator.evaluator",
    "RepresentativeModel": "altraj.worker.models.representative",
    "evaluate_point": "altraj.worker.models.representative",
    "compute_reference": "altraj.orchestrator.reference",
    "load_study": "altraj.orchestrator.api",
    "StudyTables": "altraj.orchestrator.api",
}

__all__ = ["__version__", *_API]


def _installed_version() -> str:
    """The installed distribution's version ("0+unknown" in a checkout not installed).
    Looked up on first use: ``importlib.metadata`` costs ~50-150 ms to import, which
    ``altraj study`` (start-up target 1 s, issue 15) and every worker would pay."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("altraj")
    except PackageNotFoundError:
        return "0+unknown"


def __getattr__(name: str) -> Any:
    if name == "__version__":
        value = _installed_version()
        globals()[name] = value
        return value
    if name in _API:
        value = getattr(import_module(_API[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'altraj' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
