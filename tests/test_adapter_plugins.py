"""Third-party adapters: found through the entry-point group ``altraj.adapters``.

The test package tests/plugin_pkg is "installed" into a temporary site directory the
way an installer would: its metadata (``METADATA`` and ``entry_points.txt``, taken
from its pyproject.toml) in a ``.dist-info`` directory on sys.path. Nothing is
written to the venv, no build backend runs, and it takes milliseconds.
"""

from __future__ import annotations

import argparse
import tomllib
from pathlib import Path

import numpy as np
import pytest

from altraj.worker.adapters import listing
from altraj.worker.adapters.registry import (
    BUILTIN_ADAPTERS,
    ENTRY_POINT_GROUP,
    UnknownAdapterError,
    available_adapters,
    load_adapter,
)

PLUGIN_PKG = Path(__file__).parent / "plugin_pkg"


@pytest.fixture
def installed_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> str:
    """Install tests/plugin_pkg's metadata into a temporary site dir; its dist name."""
    project = tomllib.loads((PLUGIN_PKG / "pyproject.toml").read_text())["project"]
    name, version = project["name"], project["version"]
    dist_info = tmp_path / f"{name.replace('-', '_')}-{version}.dist-info"
    dist_info.mkdir()
    (dist_info / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n"
    )
    entry_points = project["entry-points"][ENTRY_POINT_GROUP]
    lines = [f"[{ENTRY_POINT_GROUP}]"] + [f"{k} = {v}" for k, v in entry_points.items()]
    (dist_info / "entry_points.txt").write_text("\n".join(lines) + "\n")
    monkeypatch.syspath_prepend(str(PLUGIN_PKG))  # the package's code
    monkeypatch.syspath_prepend(str(tmp_path))  # its metadata
    return name


def test_plugin_is_loaded_through_its_entry_point(installed_plugin: str) -> None:
    adapter = load_adapter("constant", {"scale": 2.0})
    y = adapter.evaluate(np.zeros(6), job_id="j", attempt=1)
    np.testing.assert_allclose(y, [0.2, 0.4, 0.6, 8.0])
    assert available_adapters()["constant"] == installed_plugin


def test_listing_shows_builtins_and_plugins(
    installed_plugin: str, capsys: pytest.CaptureFixture[str]
) -> None:
    parser = argparse.ArgumentParser()
    listing.add_arguments(parser)
    assert listing.run(parser.parse_args([])) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {line.split()[0]: line.split(maxsplit=1)[1] for line in lines}
    assert {"command", "python"} <= set(BUILTIN_ADAPTERS)
    for name in BUILTIN_ADAPTERS:
        assert rows[name] == "builtin"
    assert rows["constant"] == f"plugin ({installed_plugin})"
    assert lines[-1].startswith("constant")  # built-ins first


def test_unknown_adapter_names_the_available_ones() -> None:
    with pytest.raises(UnknownAdapterError, match=r"unknown adapter 'nope'; available: .*command"):
        load_adapter("nope")
