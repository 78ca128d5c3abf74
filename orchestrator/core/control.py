"""The open-loop control law u(t): pitch attitude theta_cmd(t) [deg] and fuel-to-air
ratio far(t) [-], piecewise linear in time and held constant beyond the tables' ends.

The law is evaluated at every right-hand-side evaluation, so the scalar path is a
``bisect`` on Python lists (about a microsecond); ``np.interp`` is used only for
arrays of times, where it gives the same values.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Sequence
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from numpy.typing import ArrayLike, NDArray

from altraj.orchestrator.config import ControlLaw


class PiecewiseLinear:
    """y(t) through the points (times[i], values[i]), constant beyond both ends.

    ``times`` [s] must be strictly increasing; one point gives a constant.
    """

    def __init__(self, times: Sequence[float], values: Sequence[float]) -> None:
        self.times = [float(t) for t in times]
        self.values = [float(v) for v in values]
        if len(self.times) != len(self.values) or not self.times:
            raise ValueError("a table needs as many values as times, and at least one")
        if any(b <= a for a, b in pairwise(self.times)):
            raise ValueError("table times must be strictly increasing")
        self._slopes = [
            (v1 - v0) / (t1 - t0)
            for (t0, t1), (v0, v1) in zip(pairwise(self.times), pairwise(self.values), strict=True)
        ]

    def __call__(self, t: float) -> float:
        """The value at one time t [s]."""
        times = self.times
        if t <= times[0]:
            return self.values[0]
        if t >= times[-1]:
            return self.values[-1]
        i = bisect_right(times, t) - 1  # times[i] <= t < times[i + 1]
        return self.values[i] + self._slopes[i] * (t - times[i])

    def evaluate(self, t: ArrayLike) -> NDArray[np.float64]:
        """The values at an array of times [s] (same shape)."""
        return np.interp(np.asarray(t, dtype=float), self.times, self.values)

    @property
    def extremes(self) -> tuple[float, float]:
        """(min, max) over all times: a piecewise-linear law attains them at its nodes."""
        return min(self.values), max(self.values)


@dataclass(frozen=True)
class Guidance:
    """The control law of one simulation: theta_cmd(t) [deg] and far(t) [-]."""

    pitch_deg: PiecewiseLinear
    far: PiecewiseLinear

    @classmethod
    def from_config(cls, law: ControlLaw) -> Guidance:
        return cls(
            PiecewiseLinear(law.pitch_times_s, law.pitch_deg),
            PiecewiseLinear(law.far_times_s, law.far),
        )
