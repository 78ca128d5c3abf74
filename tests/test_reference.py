"""The direct reference: the CLI contract and integrator convergence on the example ascent."""

from __future__ import annotations

import json

import numpy as np
import pytest

from altraj.orchestrator.cli import main
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.reference import compute_reference, load_reference


def test_reference_json_shows_an_accelerating_climb(capsys):
    assert main(["reference", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for key in ("exact_calls", "rhs_evaluations", "steps", "wall_s", "t_final", "status"):
        assert key in out
    i, f = out["initial"], out["final"]
    assert f["mach"] > i["mach"] and f["h_m"] > i["h_m"]
    assert out["exact_calls"] >= out["rhs_evaluations"] > out["steps"] > 0
    assert out["status"] == "final_time"
    assert {"h_m", "mach", "gamma_deg", "mass_kg"} <= set(i)


def test_example_ascent_is_physical_and_trimmed():
    """Inside the domain and the corridor MODEL.md asks for, trimmed at every step."""
    run = compute_reference(StudyConfig())
    z = run.trajectory.z
    assert run.status == "final_time"
    assert np.isfinite(z).all()
    assert z[:, 2].min() > 0.0 and z[:, 2].max() < 10.0  # alpha [deg], inside -4..10
    assert np.abs(z[:, 3]).max() < 10.0  # trimmed elevator well inside +-20 deg
    assert z[-1, 1] > 8.0 and 28_000 < z[-1, 0] < 34_000


def test_halving_the_tolerances_changes_the_final_state_by_under_0_01_percent():
    config = StudyConfig()
    ic = config.integrator
    half = parse_config({"integrator": {"rtol": ic.rtol / 2, "atol": [a / 2 for a in ic.atol]}})
    a = compute_reference(config).trajectory.z[-1]
    b = compute_reference(half).trajectory.z[-1]
    for col in (0, 1):  # altitude, Mach
        assert abs(a[col] - b[col]) / abs(b[col]) < 1e-4


def test_reference_out_and_plot(tmp_path, capsys):
    out, png = tmp_path / "ref.h5", tmp_path / "ref.png"
    assert main(["reference", "--out", str(out), "--plot", str(png)]) == 0
    assert "exact calls" in capsys.readouterr().out
    traj = load_reference(out)
    assert traj.z.shape[1] == 6 and traj.states.shape[1] == 5
    assert traj.attrs["exact_calls"] >= traj.attrs["rhs_evaluations"]
    assert png.stat().st_size > 10_000


@pytest.mark.parametrize(
    ("toml", "expected"),
    [
        ("[integrator]\nrtol = 2\n", "integrator.rtol"),
        ("[control]\nfar = [0.5]\nfar_times_s = [0.0]\n", "control.far"),
        ("not toml at all [", "not valid TOML"),
        # scenario values that cannot fly (tests/test_vehicle.py)
        ("[initial]\naltitude_m = 100000.0\n", "initial.altitude_m"),
        ("[initial]\nmach = 50.0\n", "initial.mach"),
        ("[domain]\naltitude_m = [15000.0, 120000.0]\n", "atmosphere"),
        ("[vehicle]\ndry_cg_x_fraction = 5.0\n", "cannot be trimmed"),
    ],
)
def test_bad_config_is_one_line_exit_2(tmp_path, capsys, toml, expected):
    path = tmp_path / "c.toml"
    path.write_text(toml)
    assert main(["reference", "--config", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert expected in err and "\n" not in err and "Traceback" not in err
