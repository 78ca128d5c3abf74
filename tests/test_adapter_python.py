"""The Python import-path adapter: functions, classes, failure classes, config errors."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from altraj.worker.adapters.base import Adapter, AdapterFailure, FailureClass
from altraj.worker.adapters.options import AdapterConfigError
from altraj.worker.adapters.registry import load_adapter

MODELS = """
import numpy as np
from altraj.worker.adapters.base import AdapterFailure

CALLS = []

def linear(z, gain=1.0):
    return gain * np.array([z[1], z[2], z[3], z[4]])

def nan(z):
    return [0.0, float("nan"), 0.0, 1.0]

def three(z):
    return [1.0, 2.0, 3.0]

def crash(z):
    raise ZeroDivisionError("mesh cell of zero volume")

def io_error(z):
    raise ConnectionError("licence server unreachable")

def classified(z):
    raise AdapterFailure("transient", "node out of scratch space")

class Solver:
    def __init__(self, mesh="coarse"):
        self.mesh = mesh
        self.closed = False

    def evaluate(self, z, *, job_id, attempt):
        CALLS.append((self.mesh, job_id, attempt))
        z[:] = 0.0  # must not reach the caller's array
        return (1.0, 2.0, 3.0, 4.0)

    def close(self):
        CALLS.append("closed")

class Callable:
    def __call__(self, z):
        return np.ones(4)

class Useless:
    pass
"""

Z = np.array([25_000.0, 6.5, 3.0, -2.0, 0.02, 80.0])


@pytest.fixture
def models(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, Any]]:
    """Options base pointing sys_path at a freshly written module ``user_models``."""
    monkeypatch.setattr(sys, "path", list(sys.path))  # undo the adapter's sys_path entry
    (tmp_path / "src").mkdir()
    (tmp_path / "src" / "user_models.py").write_text(MODELS)
    yield {"sys_path": ["src"], "base_dir": str(tmp_path)}
    sys.modules.pop("user_models", None)


def make(models: dict[str, Any], target: str, **extra: Any) -> Adapter:
    return load_adapter("python", models | {"target": f"user_models:{target}"} | extra)


def failure(adapter: Adapter) -> AdapterFailure:
    with pytest.raises(AdapterFailure) as info:
        adapter.evaluate(Z, job_id="j", attempt=1)
    return info.value


def test_function_with_options(models: dict[str, Any]) -> None:
    adapter = make(models, "linear", options={"gain": 2.0})
    assert isinstance(adapter, Adapter)
    np.testing.assert_allclose(adapter.evaluate(Z, job_id="j", attempt=1), 2 * Z[1:5])


def test_class_is_instantiated_with_options_and_closed(models: dict[str, Any]) -> None:
    adapter = make(models, "Solver", options={"mesh": "fine"})
    z = Z.copy()
    np.testing.assert_allclose(adapter.evaluate(z, job_id="j7", attempt=3), [1, 2, 3, 4])
    np.testing.assert_array_equal(z, Z)
    adapter.close()
    import user_models  # type: ignore[import-not-found]

    assert user_models.CALLS[-2:] == [("fine", "j7", 3), "closed"]


def test_callable_instance(models: dict[str, Any]) -> None:
    adapter = make(models, "Callable")
    np.testing.assert_allclose(adapter.evaluate(Z, job_id="j", attempt=1), np.ones(4))


@pytest.mark.parametrize(
    ("target", "cls", "needle"),
    [
        ("nan", FailureClass.INVALID_OUTPUT, "non-finite output: CL"),
        ("three", FailureClass.INVALID_OUTPUT, "must have 4 values"),
        ("crash", FailureClass.PERMANENT, "ZeroDivisionError: mesh cell of zero volume"),
        ("io_error", FailureClass.TRANSIENT, "ConnectionError: licence server unreachable"),
        ("classified", FailureClass.TRANSIENT, "node out of scratch space"),
    ],
)
def test_failures_are_classified(
    models: dict[str, Any], target: str, cls: FailureClass, needle: str
) -> None:
    exc = failure(make(models, target))
    assert exc.failure_class is cls
    assert needle in exc.message


def test_exception_keeps_its_traceback_as_log_tail(models: dict[str, Any]) -> None:
    exc = failure(make(models, "crash"))
    assert "Traceback" in exc.log_tail and "user_models.py" in exc.log_tail


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        ({"target": "no_colon"}, "target: String should match pattern"),
        ({"target": "no_such_module_xyz:f"}, "target: cannot import 'no_such_module_xyz'"),
        ({"target": "user_models:missing"}, "target: 'user_models' has no 'missing'"),
        ({"target": "user_models:CALLS"}, "target: 'user_models:CALLS' is not callable"),
        ({"target": "user_models:Useless"}, "target: user_models:Useless instances have no"),
        ({"target": "user_models:Solver", "options": {"grid": 1}}, "options: user_models:Solver"),
        ({"target": "user_models:linear", "mode": "x"}, "mode: Extra inputs are not permitted"),
    ],
)
def test_bad_configuration_is_one_line_naming_the_field(
    models: dict[str, Any], options: dict[str, Any], needle: str
) -> None:
    with pytest.raises(AdapterConfigError) as info:
        load_adapter("python", models | options)
    message = str(info.value)
    assert message.startswith("adapter 'python': ")
    assert needle in message
    assert "\n" not in message
