"""When to stop enriching the DoE (paper Sec. 3.4): stagnation of the surrogate
trajectory between iterations, or the evaluation budget.

Stagnation. The surrogate trajectory of every iteration is resampled by the caller
onto one common time grid (e.g. the reference-free grid ``linspace(0, t_final)``
with :func:`altraj.orchestrator.core.metrics.resample_held`), as an (N_grid, n_vars) array
of states. The change at iteration n is

    c_n = (1 / W) * sum_{q=1..W} d(x_n, x_{n-q}),

with W = ``window`` and d the mean normalised difference
:func:`altraj.orchestrator.core.metrics.trajectory_change` (each state divided by the mean
absolute value of its own column in x_n). c_n is infinite until W earlier
trajectories exist. The study has stagnated when c_n < ``tolerance`` at ``patience``
successive iterations; the paper uses W = 5 and patience 5.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from altraj.orchestrator.config import StopConfig
from altraj.orchestrator.core.metrics import trajectory_change

#: The name of the stop rule that held (:mod:`altraj.orchestrator.core.stop_rules`), or
#: the loop's own "budget", "exhausted" (no infill point left that is not a known one)
#: and "stopped" (on request).
StopReason = str


@dataclass(frozen=True)
class StopDecision:
    """Whether to stop: ``reason`` is None to carry on; ``message`` is for a human."""

    reason: StopReason | None
    message: str

    @property
    def stop(self) -> bool:
        return self.reason is not None


class StagnationMonitor:
    """Follows the surrogate trajectories of successive iterations (module docstring)."""

    def __init__(self, tolerance: float, window: int, patience: int) -> None:
        if tolerance <= 0 or window < 1 or patience < 1:
            raise ValueError("need tolerance > 0, window >= 1 and patience >= 1")
        self.tolerance = float(tolerance)
        self.window = int(window)
        self.patience = int(patience)
        self._history: deque[NDArray[np.float64]] = deque(maxlen=self.window)
        self.below = 0
        self.last_change = math.inf

    @classmethod
    def from_config(cls, config: StopConfig) -> StagnationMonitor:
        return cls(config.tolerance, config.window, config.patience)

    def update(self, values: NDArray[np.float64]) -> float:
        """Record the trajectory of a new iteration, (N_grid, n_vars) on the common
        grid; return its change c_n (inf while fewer than ``window`` earlier ones)."""
        values = np.array(values, dtype=float)
        if self._history and values.shape != self._history[-1].shape:
            raise ValueError(
                f"trajectory of shape {values.shape} is not on the common grid "
                f"{self._history[-1].shape}"
            )
        if len(self._history) < self.window:
            change = math.inf
        else:
            change = float(np.mean([trajectory_change(values, old) for old in self._history]))
        self._history.append(values)
        self.below = self.below + 1 if change < self.tolerance else 0
        self.last_change = change
        return change

    @property
    def stopped(self) -> bool:
        """True once the change stayed below tolerance ``patience`` times in a row."""
        return self.below >= self.patience

    def state_dict(self) -> dict[str, Any]:
        """A plain dict of lists and numbers (strict JSON: an infinite change is None)
        from which :meth:`from_state` resumes."""
        return {
            "tolerance": self.tolerance,
            "window": self.window,
            "patience": self.patience,
            "history": [h.tolist() for h in self._history],
            "below": self.below,
            "last_change": None if math.isinf(self.last_change) else self.last_change,
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> StagnationMonitor:
        """Rebuild a monitor from :meth:`state_dict`: a resumed study continues the count."""
        monitor = cls(state["tolerance"], state["window"], state["patience"])
        monitor._history.extend(np.asarray(h, dtype=float) for h in state["history"])
        monitor.below = int(state["below"])
        last = state["last_change"]
        monitor.last_change = math.inf if last is None else float(last)
        return monitor
