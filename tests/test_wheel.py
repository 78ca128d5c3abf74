"""The wheel built from a clean clone installs one top-level package, ``altraj``
(the repository's folders common/, orchestrator/, worker/, bench/ inside it), with
its package data; .ci/run also installs it in a fresh venv and runs a study."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

pytestmark = pytest.mark.slow


def test_wheel_from_a_clean_clone_has_only_the_altraj_namespace(tmp_path):
    if not (ROOT / ".git").exists() or shutil.which("git") is None:
        pytest.skip("not a git checkout")
    pytest.importorskip("setuptools", minversion="77")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", "--depth", "1", f"file://{ROOT}", str(clone)], check=True)
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path / "dist"), str(clone)],
        check=True, capture_output=True,
    )  # fmt: skip
    (wheel,) = (tmp_path / "dist").glob("altraj-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    assert top == {"altraj", wheel.name.split("-py")[0] + ".dist-info"}
    for package in ("common", "orchestrator", "worker", "bench"):
        assert f"altraj/{package}/__init__.py" in names
    assert "altraj/py.typed" in names
    assert "altraj/orchestrator/core/forecast.py" in names  # every subpackage is listed
    # every package folder of the repository is in the wheel
    for init in ROOT.glob("*/**/__init__.py"):
        rel = init.relative_to(ROOT)
        if rel.parts[0] in ("common", "orchestrator", "worker", "bench"):
            assert f"altraj/{rel.as_posix()}" in names, f"{rel} missing from the wheel"
