"""Test-only adapters, loaded by workers as ``--adapter zenoh_fake_adapter:make``.

``make({"cost_s": c})`` sleeps ``c`` seconds per job and returns y = (sum z, z0, z1, z2),
so a test can check every value. A job whose z[0] is negative raises a plain
exception (the worker must classify it permanent and carry on); z[0] == -2 raises
a transient AdapterFailure.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.worker.adapters.base import AdapterFailure, FailureClass


def expected_y(z: NDArray[np.float64]) -> NDArray[np.float64]:
    """The output :class:`SleepAdapter` gives for z."""
    z = np.asarray(z, dtype=float)
    return np.array([z.sum(), z[0], z[1], z[2]])


class SleepAdapter:
    """Sleeps ``cost_s`` then returns :func:`expected_y`."""

    name = "fake-sleep"

    def __init__(self, cost_s: float) -> None:
        self.cost_s = cost_s

    def evaluate(self, z: NDArray[np.float64], *, job_id: str, attempt: int) -> NDArray[np.float64]:
        time.sleep(self.cost_s)
        if z[0] == -2.0:
            raise AdapterFailure(FailureClass.TRANSIENT, "licence server down", "tail\n")
        if z[0] < 0:
            raise ZeroDivisionError("the exact code blew up")
        return expected_y(z)

    def close(self) -> None:
        """Nothing to release."""


def make(options: dict[str, Any]) -> SleepAdapter:
    """Factory: ``cost_s`` seconds per job (default 0)."""
    return SleepAdapter(float(options.get("cost_s", 0.0)))
