"""The aero-propulsive provider the dynamics call: the exact model or a surrogate.

The dynamics never know which one they run on. A provider maps rows of
z = (h, M, alpha, delta, far, m_prop) to rows of y = (CD, CL, Cm, mdot_air);
see :mod:`altraj.common.domain` for units. ``pitching_moment`` exists so that the trim
root solve, which needs only Cm, can take a cheaper path (one GP instead of four).

The trim varies only the elevator at one flight condition, so it asks for the provider
along that line (:func:`delta_line`): a provider with an ``along_delta(z)`` method
(:class:`~altraj.orchestrator.core.gp.GPBank`: the squared distances to the training
inputs computed once per trim, not once per call) gives its own :class:`DeltaLine`;
any other one is called row by row (:class:`ProviderLine`), giving the same values.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_CM, IDX_DELTA


@runtime_checkable
class AeroProvider(Protocol):
    """Anything that evaluates the aero-propulsive model on rows of z."""

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) inputs -> (n, 4) outputs (CD, CL, Cm, mdot_air [kg/s])."""
        ...

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        """(n, 6) inputs -> (n,) Cm about the centre of gravity."""
        ...


class DeltaLine(Protocol):
    """A provider at one flight condition z with only the elevator delta [deg] free."""

    def pitching_moment(self, delta: float) -> float:
        """Cm at delta, as ``provider.pitching_moment`` gives it for the row."""
        ...

    def evaluate(self, delta: float) -> NDArray[np.float64]:
        """(4,) outputs at delta, as ``provider.evaluate`` gives them for the row."""
        ...


class ProviderLine:
    """:class:`DeltaLine` of any provider: sets the delta column of the row z (1, 6)
    (in place) and calls the provider on it."""

    def __init__(self, provider: AeroProvider, z: NDArray[np.float64]) -> None:
        self.provider, self.z = provider, z

    def pitching_moment(self, delta: float) -> float:
        self.z[0, IDX_DELTA] = delta
        return float(self.provider.pitching_moment(self.z)[0])

    def evaluate(self, delta: float) -> NDArray[np.float64]:
        self.z[0, IDX_DELTA] = delta
        return np.asarray(self.provider.evaluate(self.z)[0], dtype=float)


def delta_line(provider: AeroProvider, z: NDArray[np.float64]) -> DeltaLine:
    """The provider along the elevator axis through the row z (1, 6): its own
    ``along_delta(z)`` if it has one, else a :class:`ProviderLine`."""
    along = getattr(provider, "along_delta", None)
    return ProviderLine(provider, z) if along is None else along(z)


class _CountedLine:
    """A :class:`DeltaLine` adding one call per evaluation to a :class:`CountingProvider`."""

    def __init__(self, counter: CountingProvider, line: DeltaLine) -> None:
        self.counter, self.line = counter, line

    def pitching_moment(self, delta: float) -> float:
        self.counter.calls += 1
        return self.line.pitching_moment(delta)

    def evaluate(self, delta: float) -> NDArray[np.float64]:
        self.counter.calls += 1
        return self.line.evaluate(delta)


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

    def along_delta(self, z: NDArray[np.float64]) -> DeltaLine:
        """The inner provider's :func:`delta_line` through z (1, 6), one call a point."""
        return _CountedLine(self, delta_line(self.inner, z))


class FunctionProvider:
    """Adapts a plain function ``f(z (n, 6)) -> y (n, 4)`` to :class:`AeroProvider`."""

    def __init__(self, function) -> None:
        self.function = function

    def evaluate(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(self.function(np.atleast_2d(z)), dtype=float)

    def pitching_moment(self, z: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.evaluate(z)[:, IDX_CM]
