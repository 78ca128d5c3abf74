"""altraj: active-learning trajectory simulation of an air-breathing hypersonic vehicle.

The installed distribution has one namespace: ``altraj.common`` (what both sides
speak), ``altraj.orchestrator`` (science core and service), ``altraj.worker``
(worker and adapters) and ``altraj.bench`` (benchmarks). In a checkout these are the
top-level folders ``common/``, ``orchestrator/``, ``worker/`` and ``bench/``.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("altraj")
except PackageNotFoundError:  # a checkout that is not installed
    __version__ = "0+unknown"

__all__ = ["__version__"]
