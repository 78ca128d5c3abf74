"""Provenance of a study: what produced it, stored with it and shown in its report.

:func:`collect` returns a plain JSON-able dict: the altraj version, the git commit
when altraj runs from a checkout (``None`` from an installed wheel), the Python,
numpy, scipy, h5py, pydantic and eclipse-zenoh versions, the host, and a hash of the
study config. Which adapter computed a result is recorded per result, in the DoE's
``adapter`` column (docs/store.md), not here.
"""

from __future__ import annotations

import hashlib
import platform
import subprocess
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

#: the distributions whose versions are recorded (distribution name -> key)
DEPENDENCIES = {
    "numpy": "numpy",
    "scipy": "scipy",
    "h5py": "h5py",
    "pydantic": "pydantic",
    "eclipse-zenoh": "zenoh",
}


def config_hash(config_json: str) -> str:
    """SHA-256 (first 16 hex digits) of the config JSON as stored: two studies with
    the same hash ran the same configuration."""
    return hashlib.sha256(config_json.encode()).hexdigest()[:16]


def _version(distribution: str) -> str | None:
    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


@cache
def git_commit() -> str | None:
    """The commit of the checkout altraj runs from (``+dirty`` with local changes),
    or None when it is not a git checkout (an installed wheel) or git is missing."""
    root = Path(__file__).resolve().parent.parent
    if not (root / ".git").exists():
        return None
    try:
        head = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{head}+dirty" if dirty else head


def collect(config_json: str) -> dict[str, Any]:
    """The provenance of a study with this config (module docstring)."""
    from altraj import __version__

    return {
        "altraj": __version__,
        "git_commit": git_commit(),
        "python": platform.python_version(),
        **{key: _version(dist) for dist, key in DEPENDENCIES.items()},
        "platform": platform.platform(),
        "host": platform.node(),
        "config_hash": config_hash(config_json),
    }


def updated(previous: dict[str, Any], config_json: str) -> dict[str, Any]:
    """The provenance of a run that continues a study recorded with ``previous``
    (empty for a new study): the current one, with the earlier runs' under
    ``earlier`` when a resume ran other code or another config."""
    current = collect(config_json)
    if not previous:
        return current
    earlier = list(previous.get("earlier", []))
    last = {k: v for k, v in previous.items() if k != "earlier"}
    keys = ("altraj", "git_commit", "config_hash")
    if any(last.get(k) != current[k] for k in keys):
        earlier.append(last)
    return {**current, "earlier": earlier} if earlier else current
