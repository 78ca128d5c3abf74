"""The OpenFOAM example (examples/openfoam) run through the command adapter.

The CFD quantity, the ramp pressure ratio p2/p1, is checked against the closed-form
oblique shock; the cost of one call is printed (``pytest -s``) and bounded; y is the
representative model with that CFD ramp pressure ratio. Marked ``cfd``: skipped, with
the reason, only when OpenFOAM (blockMesh, rhoCentralFoam) is not on PATH.
"""

from __future__ import annotations

import json
import math
import re
import shutil
import time
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from altraj.common.vehicle import VEHICLE
from altraj.worker.adapters.base import AdapterFailure
from altraj.worker.adapters.registry import load_adapter
from altraj.worker.models import gasdynamics as gd
from altraj.worker.models.representative import RepresentativeModel

EXAMPLE = Path(__file__).parents[1] / "examples" / "openfoam"
# (h, M, alpha, delta, far, m_prop): the tutorial's Mach 5 / 15 deg wedge, mid-corridor,
# and a weak shock at Mach 10.
POINTS = [
    (25_000.0, 5.0, 15.0 - VEHICLE.ramp_angle_deg, 0.0, 0.02, 80.0),
    (28_000.0, 7.0, 3.0, 2.0, 0.025, 60.0),
    (32_000.0, 10.0, -4.0, -2.0, 0.01, 20.0),
]
TOLERANCE = 0.015  # relative, p2/p1 of the coarse mesh against theory (measured: < 0.7 %)
MAX_COST_S = 15.0

needs_openfoam = pytest.mark.skipif(
    shutil.which("blockMesh") is None or shutil.which("rhoCentralFoam") is None,
    reason="OpenFOAM is not installed (apt-get install openfoam)",
)


def test_template_ramp_angle_is_the_vehicles() -> None:
    """The case's ramp angle is the representative vehicle's lower-forebody ramp."""
    text = (EXAMPLE / "caseParameters.template").read_text()
    ramp_angle = float(re.search(r"^rampAngle\s+([-\d.eE+]+);", text, re.MULTILINE)[1])
    assert ramp_angle == VEHICLE.ramp_angle_deg


def example_options(workdir_root: Path) -> dict[str, Any]:
    options = tomllib.loads((EXAMPLE / "adapter.toml").read_text())["adapter"]
    return options | {
        "base_dir": str(EXAMPLE),
        "workdir_root": str(workdir_root),
        "keep_successful": True,
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> list[dict[str, Any]]:
    """Each point run once through the example's adapter: z, y or failure, ramp.json, cost."""
    root = tmp_path_factory.mktemp("openfoam")
    adapter = load_adapter("command", example_options(root))
    out = []
    for i, z in enumerate(POINTS):
        start = time.monotonic()
        try:
            y, failure = adapter.evaluate(np.array(z), job_id=f"p{i}", attempt=1), None
        except AdapterFailure as exc:
            y, failure = None, exc
        cost = time.monotonic() - start
        ramp_file = root / f"p{i}-a1" / "ramp.json"
        ramp = json.loads(ramp_file.read_text()) if ramp_file.exists() else None
        out.append({"z": z, "y": y, "failure": failure, "ramp": ramp, "cost": cost})
    return out


@pytest.mark.cfd
@needs_openfoam
@pytest.mark.parametrize("i", range(len(POINTS)))
def test_ramp_pressure_matches_oblique_shock(runs: list[dict[str, Any]], i: int) -> None:
    run = runs[i]
    assert run["ramp"] is not None, run["failure"] and run["failure"].log_tail
    _, mach, alpha, *_ = run["z"]
    theory = gd.oblique_shock(mach, math.radians(VEHICLE.ramp_angle_deg + alpha)).pressure_ratio
    cfd = run["ramp"]["pressure_ratio"]
    print(
        f"\nM {mach:g}, deflection {VEHICLE.ramp_angle_deg + alpha:g} deg: p2/p1 CFD {cfd:.4f}, "
        f"theory {theory:.4f}, error {cfd / theory - 1:+.2%}, "
        f"unsteadiness {run['ramp']['unsteadiness']:.2%}, cost {run['cost']:.2f} s/call"
    )
    assert cfd == pytest.approx(theory, rel=TOLERANCE)
    assert run["ramp"]["theory"] == pytest.approx(theory, rel=1e-12)
    assert run["cost"] < MAX_COST_S


@pytest.mark.cfd
@needs_openfoam
def test_exact_model_with_cfd_ramp_pressure(runs: list[dict[str, Any]]) -> None:
    """y: the representative model with the CFD ramp p2/p1 (through the JSON file, to
    rounding), close to the all-theory model's since p2/p1 is within 1.5 % of theory."""
    model = RepresentativeModel()
    for run in runs:
        assert run["failure"] is None, run["failure"] and run["failure"].message
        ratio = run["ramp"]["pressure_ratio"]
        expected = model.evaluate_point(run["z"], ramp_pressure_ratio=ratio)
        np.testing.assert_allclose(run["y"], expected, rtol=1e-12, atol=0)
        np.testing.assert_allclose(run["y"], model.evaluate_point(run["z"]), rtol=0.05, atol=1e-3)
        assert not np.array_equal(run["y"], model.evaluate_point(run["z"]))  # CFD, not theory
