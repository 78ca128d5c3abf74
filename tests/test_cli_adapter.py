"""``--adapter`` on ``altraj reference`` and ``altraj study`` (issue 16, item 6): the
user's own code, here a Python function of the public API that adds 0.002 to the
built-in model's net CD (drag minus thrust), is what both commands evaluate, and the
store says so."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from altraj.orchestrator.cli import main
from altraj.worker.models.representative import evaluate_point

USER_CODE = """
import altraj

def aero(z):
    y = altraj.evaluate_point(z)
    y[0] += 0.002  # another aero code: more drag (CD is net: drag minus thrust)
    return y
"""


@pytest.fixture
def user_adapter(tmp_path: Path) -> tuple[Path, Path]:
    (tmp_path / "user_aero.py").write_text(textwrap.dedent(USER_CODE), encoding="utf-8")
    adapter = tmp_path / "adapter.toml"
    adapter.write_text(
        f'[adapter]\ntarget = "user_aero:aero"\nsys_path = ["{tmp_path}"]\n', encoding="utf-8"
    )
    short = tmp_path / "short.toml"
    short.write_text("[integrator]\nt_final_s = 30\n", encoding="utf-8")
    return adapter, short


def _json(capsys: pytest.CaptureFixture[str], argv: list[str]) -> dict:
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_reference_integrates_the_users_code(user_adapter, capsys) -> None:
    adapter, short = user_adapter
    builtin = _json(capsys, ["reference", "--config", str(short), "--json"])
    user_adapter_args = ["--adapter", "python", "--adapter-config", str(adapter)]
    user = _json(capsys, ["reference", "--config", str(short), "--json", *user_adapter_args])
    assert user["exact_calls"] > 0 and user["t_final"] == builtin["t_final"] == 30.0
    # more drag: slower at the end of the same 30 s
    assert user["final"]["mach"] < builtin["final"]["mach"] - 1e-3


def test_study_evaluates_the_users_code_and_records_it(user_adapter, tmp_path, capsys) -> None:
    adapter, short = user_adapter
    out = tmp_path / "study.h5"
    argv = ["study", "--config", str(short), "--budget", "24", "--json", "--out", str(out)]
    summary = _json(capsys, [*argv, "--adapter", "python", "--adapter-config", str(adapter)])
    assert summary["exact_calls"] == 24 and summary["failed_calls"] == 0
    with h5py.File(out, "r") as f:
        z, y = f["doe/z"][()], f["doe/y"][()]
        adapters = {a.decode() for a in f["doe/adapter"][()]}
    expected = np.array([evaluate_point(row) for row in z])
    expected[:, 0] += 0.002
    np.testing.assert_allclose(y, expected, rtol=1e-12)
    (identity,) = adapters
    assert identity.startswith("python ")
