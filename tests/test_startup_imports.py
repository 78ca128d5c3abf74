"""Start-up (issue 15): what ``altraj study`` and the CLI entry import, in fresh
interpreters; the provenance's versions read without ``importlib.metadata``."""

from __future__ import annotations

import importlib.metadata
import subprocess
import sys
from pathlib import Path

from altraj.orchestrator import provenance

NOT_FOR_A_LOCAL_STUDY = (
    "zenoh",
    "matplotlib",
    "sklearn",
    "pandas",
    "altraj.bench",
    # the rest of scipy.optimize and scipy.spatial (orchestrator/core/scipy_lean.py)
    "scipy.optimize._linprog",
    "scipy.optimize._shgo",
    "scipy.spatial.distance",
    "scipy.spatial.transform",
    "scipy.special",
    # numpy's tools that scipy's array-API layer imported (core/scipy_lean.py)
    "numpy.f2py.crackfortran",
    "unittest",
)


def _python(code: str, cwd: Path | None = None) -> str:
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=cwd
    )
    return done.stdout.strip().splitlines()[-1]


def test_a_local_study_imports_no_transport_plotting_or_benchmarks(tmp_path):
    code = (
        "import sys\n"
        "from altraj.orchestrator.cli import main\n"
        "main(['study', '--out', 's.h5', '--budget', '21', '--quiet'])\n"
        f"print([m for m in {NOT_FOR_A_LOCAL_STUDY!r} if m in sys.modules])\n"
    )
    assert _python(code, cwd=tmp_path) == "[]"


def test_the_cli_entry_does_not_look_up_its_version_until_asked():
    """``importlib.metadata`` (~50-150 ms) is not imported by ``import altraj`` and the
    entry's parser (pydantic still imports it for its plugins when a command defines
    its models); ``--version`` still answers."""
    code = (
        "import sys, altraj\n"
        "from altraj.orchestrator.cli import build_parser\n"
        "build_parser([])\n"
        "print('importlib.metadata' in sys.modules)\n"
    )
    assert _python(code) == "False"
    out = _python("from altraj.orchestrator.cli import main; main(['--version'])")
    assert out == f"altraj {importlib.metadata.version('altraj')}"


def test_versions_from_dist_info_names_match_importlib_metadata():
    for distribution in ("altraj", *provenance.DEPENDENCIES):
        assert provenance._version(distribution) == importlib.metadata.version(distribution)
    assert provenance._version("no-such-distribution-here") is None


def test_a_prefetched_git_lookup_is_the_one_asked_for():
    provenance.prefetch()
    assert provenance.git_commit() == provenance._git_commit()


def test_study_help_imports_neither_the_loop_nor_the_config_models():
    """``altraj study --help`` (and a bad argument) needs the parser only: not scipy and
    h5py (the loop) nor the config's pydantic models (~0.1 s to build)."""
    code = (
        "import sys\n"
        "from altraj.orchestrator.cli import main\n"
        "try:\n"
        "    main(['study', '--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = ('altraj.orchestrator.config', 'altraj.orchestrator.study', 'scipy', 'h5py')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    assert _python(code) == "[]"
