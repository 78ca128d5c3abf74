"""The per-job work directory of an external code and the files written into it.

Layout of one job's directory, ``<workdir_root>/<job_id>-a<attempt>/``::

    <copy of case_dir>          the case skeleton, copied verbatim
    <template targets>          input files rendered from templates
    <parameters_file>           Dakota-style parameters file (if asked for)
    stdout.log, stderr.log      the command's output streams

Templates use :class:`string.Template` syntax (``$mach`` or ``${mach}``, ``$$`` for a
literal ``$``) with the fields of :data:`TEMPLATE_FIELDS`. Placeholders are checked
when the adapter is built, so a typo is a configuration error, not a failed job.
"""

from __future__ import annotations

import re
import shutil
import sys
import time
from pathlib import Path
from string import Template

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import N_Y, N_Z, Y_NAMES, Z_NAMES

#: Placeholders a template, a command argument or an environment value may use.
TEMPLATE_FIELDS: tuple[str, ...] = (
    *Z_NAMES,  # h [m], mach, alpha [deg], delta [deg], far, m_prop [kg]
    "job_id",  # the orchestrator's job id
    "attempt",  # 1 for the first try of a job, 2 for its first retry, ...
    "workdir",  # absolute path of this job's work directory
    "base_dir",  # the directory relative option paths are taken from
    "python",  # the interpreter running the worker (to run Python drivers)
    "previous_dir",  # the previous attempt's work directory if it exists here, else ""
    "cores",  # cores per job (altraj worker --cores-per-job, default 1)
)

STDOUT_NAME = "stdout.log"
STDERR_NAME = "stderr.log"

_UNSAFE = re.compile(r"[^A-Za-z0-9._-]")


def check_template(text: str) -> None:
    """Raise ``ValueError`` if ``text`` has a malformed or unknown placeholder."""
    template = Template(text)
    if not template.is_valid():
        raise ValueError("malformed $ placeholder (write $$ for a literal $)")
    unknown = sorted(set(template.get_identifiers()) - set(TEMPLATE_FIELDS))
    if unknown:
        raise ValueError(f"unknown placeholder ${unknown[0]}; known: {', '.join(TEMPLATE_FIELDS)}")


def template_fields(
    z: NDArray[np.float64],
    *,
    job_id: str,
    attempt: int,
    workdir: Path,
    base_dir: Path,
    previous_dir: Path | None = None,
    cores: int = 1,
) -> dict[str, str]:
    """The values of :data:`TEMPLATE_FIELDS` for one job (floats in full precision)."""
    fields = {name: repr(float(v)) for name, v in zip(Z_NAMES, z, strict=True)}
    fields |= {
        "job_id": job_id,
        "attempt": str(attempt),
        "workdir": str(workdir),
        "base_dir": str(base_dir),
        "python": sys.executable,
        "previous_dir": "" if previous_dir is None else str(previous_dir),
        "cores": str(cores),
    }
    return fields


def render(text: str, fields: dict[str, str]) -> str:
    """``text`` with its placeholders replaced (checked beforehand by :func:`check_template`)."""
    return Template(text).substitute(fields)


def dakota_parameters(z: NDArray[np.float64], eval_id: str) -> str:
    """A Dakota parameters file in the standard format (values only, no derivatives)."""
    lines = [f"{N_Z:>24d} variables"]
    lines += [f"{float(v):>24.16e} {name}" for name, v in zip(Z_NAMES, z, strict=True)]
    lines.append(f"{N_Y:>24d} functions")
    lines += [f"{1:>24d} ASV_{i}:{name}" for i, name in enumerate(Y_NAMES, start=1)]
    lines += [
        f"{0:>24d} derivative_variables",
        f"{0:>24d} analysis_components",
        f"{eval_id:>24s} eval_id",
    ]
    return "\n".join(lines) + "\n"


def workdir_name(job_id: str, attempt: int) -> str:
    """``<job_id>-a<attempt>``, with characters unsafe in a file name replaced by ``_``."""
    return f"{_UNSAFE.sub('_', job_id)}-a{attempt}"


def previous_workdir(root: Path, job_id: str, attempt: int) -> Path | None:
    """The latest earlier attempt's work directory of this job still on this node (a
    failed attempt's directory is kept), or None: a retry can restart from its
    checkpoint instead of from scratch."""
    for earlier in range(attempt - 1, 0, -1):
        path = root / workdir_name(job_id, earlier)
        if path.is_dir():
            return path
    return None


def fresh_workdir(root: Path, job_id: str, attempt: int, case_dir: Path | None) -> Path:
    """Create (or re-create, if an interrupted run left one) a job's work directory."""
    workdir = root / workdir_name(job_id, attempt)
    if workdir.exists():
        shutil.rmtree(workdir)
    if case_dir is None:
        workdir.mkdir(parents=True)
    else:
        shutil.copytree(case_dir, workdir, symlinks=True)
    return workdir


def write_file(workdir: Path, relative: str, text: str) -> None:
    """Write ``text`` to ``workdir/relative``, creating parent directories."""
    path = workdir / relative
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def read_dakota_parameters(text: str) -> tuple[NDArray[np.float64], str]:
    """z and the eval id from a file written by :func:`dakota_parameters` (for drivers).

    Raises ``ValueError`` if the file lacks one of the variables.
    """
    pairs = (line.strip().rsplit(None, 1) for line in text.splitlines() if line.strip())
    entries = {pair[-1]: pair[0] for pair in pairs}
    try:
        z = np.array([float(entries[name]) for name in Z_NAMES])
    except KeyError as exc:
        raise ValueError(f"parameters file has no variable {exc}") from None
    return z, entries.get("eval_id", "")


def _tree_bytes(path: Path) -> int:
    total = 0
    for f in path.rglob("*"):
        try:
            if f.is_file() and not f.is_symlink():
                total += f.stat().st_size
        except OSError:
            continue
    return total


def prune_workdirs(
    root: Path, *, keep: Path, max_age_s: float | None, max_bytes: float | None
) -> list[Path]:
    """Delete kept job directories under ``root`` (``<job>-a<k>``, never ``keep``):
    those older than ``max_age_s`` (by modification time), then the oldest until the
    rest fit in ``max_bytes``. Returns what was deleted."""
    now = time.time()
    dirs = []
    for path in root.glob("*-a[0-9]*"):
        if path.is_dir() and path != keep:
            try:
                dirs.append((path.stat().st_mtime, path))
            except OSError:
                continue
    dirs.sort()
    deleted = []
    if max_age_s is not None:
        for mtime, path in list(dirs):
            if now - mtime > max_age_s:
                shutil.rmtree(path, ignore_errors=True)
                deleted.append(path)
                dirs.remove((mtime, path))
    if max_bytes is not None:
        sizes = [(_tree_bytes(path), path) for _, path in dirs]
        total = sum(size for size, _ in sizes) + _tree_bytes(keep)
        for size, path in sizes:
            if total <= max_bytes:
                break
            shutil.rmtree(path, ignore_errors=True)
            deleted.append(path)
            total -= size
    return deleted
