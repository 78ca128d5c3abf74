"""Provenance of a study: what produced it, stored with it and shown in its report.

:func:`collect` returns a plain JSON-able dict: the altraj version, the git commit
when altraj runs from a checkout (``None`` from an installed wheel), the Python,
numpy, scipy, h5py, pydantic and eclipse-zenoh versions, the host, and a hash of the
study config. Which adapter computed a result is recorded per result, in the DoE's
``adapter`` column (docs/store.md), not here.
"""

from __future__ import annotations

import hashlib
import os
import platform
import re
import subprocess
import sys
import threading
from functools import cache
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


def _normalised(distribution: str) -> str:
    """A distribution name as in its ``.dist-info`` directory (PEP 503/427)."""
    return re.sub(r"[-_.]+", "_", distribution).lower()


@cache
def _dist_info_versions() -> dict[str, str]:
    """Normalised name -> version of the ``<name>-<version>.dist-info`` directories on
    ``sys.path``, the first of each name winning as in ``importlib.metadata``: what
    pip installs (wheels and editable installs). Read from the directory names, a
    millisecond, instead of importing ``importlib.metadata`` (~50-150 ms, issue 15)."""
    found: dict[str, str] = {}
    for entry in sys.path:
        try:
            names = os.listdir(entry or ".")
        except OSError:
            continue
        for name in names:
            if name.endswith(".dist-info") and "-" in name:
                dist, _, release = name.removesuffix(".dist-info").partition("-")
                found.setdefault(_normalised(dist), release)
    return found


def _version(distribution: str) -> str | None:
    """The installed version of ``distribution`` (None when it is not installed)."""
    release = _dist_info_versions().get(_normalised(distribution))
    if release is not None:
        return release
    from importlib.metadata import PackageNotFoundError, version  # eggs, zips, ...

    try:
        return version(distribution)
    except PackageNotFoundError:
        return None


_git_lock = threading.Lock()  # one git lookup, whether prefetched or asked for first


def prefetch() -> None:
    """Start looking up the git commit in the background: the two ``git`` processes
    (~20-50 ms) then overlap with the imports of the study loop (issue 15, start-up)."""
    threading.Thread(target=git_commit, name="altraj-provenance", daemon=True).start()


def git_commit() -> str | None:
    """The commit of the checkout altraj runs from (``+dirty`` with local changes),
    or None when it is not a git checkout (an installed wheel) or git is missing."""
    with _git_lock:
        return _git_commit()


@cache
def _git_commit() -> str | None:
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
    return {
        "altraj": _version("altraj") or "0+unknown",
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
