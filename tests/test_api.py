"""The Python API: lazy ``import altraj``, ``load_study`` tables, provenance in the store."""

from __future__ import annotations

import json
import subprocess
import sys

import h5py
import numpy as np
import pytest

import altraj
from altraj.orchestrator import provenance
from altraj.orchestrator.config import StudyConfig
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.store import StudyStore, load_study
from altraj.orchestrator.study import Study, new_record
from altraj.worker.models.representative import evaluate_point


@pytest.fixture(scope="module")
def store_path(tmp_path_factory):
    config = StudyConfig.model_validate({"stop": {"budget": 26}})
    path = tmp_path_factory.mktemp("api") / "s.h5"
    store = StudyStore.create(path, new_record(config))
    Study(config, LocalEvaluator(evaluate_point), store=store).run()
    store.close()
    return path


def test_import_altraj_is_lazy():
    code = (
        "import sys, altraj; heavy = [m for m in ('altraj.orchestrator.study', 'h5py', 'scipy')"
        " if m in sys.modules]; print(heavy); altraj.Study; print('altraj.orchestrator.study'"
        " in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split("\n")[:2] == ["[]", "True"]


def test_api_names():
    for name in ("load_config", "Study", "LocalEvaluator", "RepresentativeModel", "load_study"):
        assert getattr(altraj, name) is not None
    with pytest.raises(AttributeError):
        altraj.no_such_name  # noqa: B018


def test_load_study_tables_match_the_store(store_path):
    pytest.importorskip("pandas")
    record = load_study(store_path)
    tables = altraj.load_study(store_path)
    assert len(tables.doe) == len(record.doe) == 26
    np.testing.assert_array_equal(tables.doe["h_m"], [r.z[0] for r in record.doe])
    np.testing.assert_array_equal(tables.doe["mdot_air_kg_s"], [r.y[3] for r in record.doe])
    assert tables.doe.attrs["units"]["alpha_deg"] == "deg"
    assert list(tables.iterations["exact_calls"]) == [it.n_calls for it in record.iterations]
    last = record.iterations[-1]
    traj = tables.trajectories[tables.trajectories["iteration"] == last.index]
    np.testing.assert_array_equal(traj["t_s"], last.trajectory.t)
    np.testing.assert_array_equal(traj["std_Cm"], last.trajectory.std[:, 2])
    text = repr(tables)
    assert "job_id" in text and "h_m" in text and "26 exact calls" in text


def test_acceptance_one_liner_prints_the_doe(store_path):
    pytest.importorskip("pandas")
    code = "import altraj, sys; t = altraj.load_study(sys.argv[1]); print(t)"
    out = subprocess.run(
        [sys.executable, "-c", code, str(store_path)], capture_output=True, text=True, check=True
    ).stdout
    assert "job_id" in out and "mach" in out and "doe-00" in out


def test_provenance_is_stored(store_path):
    with h5py.File(store_path) as f:
        stored = json.loads(f.attrs["provenance"])
        config_json = f.attrs["config"]
    assert stored["altraj"] == altraj.__version__
    assert stored["numpy"] == np.__version__ and stored["python"].startswith("3.")
    assert stored["zenoh"] and stored["scipy"]
    assert stored["config_hash"] == provenance.config_hash(config_json)
    assert load_study(store_path).provenance == stored


def test_resume_with_other_code_keeps_the_earlier_provenance():
    first = provenance.collect("{}")
    again = provenance.updated(first, "{}")
    assert "earlier" not in again
    changed = provenance.updated({**first, "altraj": "0.0.1"}, "{}")
    assert changed["earlier"][0]["altraj"] == "0.0.1"
