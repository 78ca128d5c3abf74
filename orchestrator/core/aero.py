"""The aero-propulsive provider the dynamics call: the exact model or a surrogate.

The dynamics never know which one they run on. A provider maps rows of
z = (h, M, alpha, delta, far, m_prop) to rows of y = (CD, CL, Cm, mdot_air);
see :mod:`altraj.common.domain` for units. ``pitching_moment`` exists so that the trim
root solve, which needs only Cm, can take a cheaper path (one GP instead of four).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_CM


@runtime_checkable
class AeroProvider(Protocol):
    """Anything that evaluates the aero-propulsive model on rows of z."""

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) inputs -> (n, 4) outputs (CD, CL, Cm, mdot_air [kg/s])."""
        ...

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) inputs -> (n,) Cm about the centre of gravity."""
        ...


class CountingProvider:
    """Wraps a provider and counts the rows it is asked for (one row = one call).

    For the exact model this is the number of exact calls, trim iterations
    included, that the issue's acceptance criteria ask to report.
    """

    def __init__(self, inner: AeroProvider) -> None:
        self.inner = inner
        self.calls = 0

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        z = np.atleast_2d(z)
        self.calls += z.shape[0]
        return self.inner.evaluate(z)

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        z = np.atleast_2d(z)
        self.calls += z.shape[0]
        return self.inner.pitching_moment(z)


class FunctionProvider:
    """Adapts a plain function ``f(z (n, 6)) -> y (n, 4)`` to :class:`AeroProvider`."""

    def __init__(self, function) -> None:
        self.function = function

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(self.function(np.atleast_2d(z)), dtype=float)

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.evaluate(z)[:, IDX_CM]
