"""A forecast of when a stop rule will stop a study (for progress and ETA).

A rule's measure c_n (the stagnation change, :mod:`altraj.orchestrator.core.stopping`;
the band's relative width; the estimated error) of an active study decays roughly
geometrically with the exact calls spent; each rule applies this forecast to its own
measure (:meth:`altraj.orchestrator.core.stop_rules.StopRule.forecast`). A least-squares line
through log10(c) against the calls of the last ``FIT_POINTS`` iterations with a
finite change gives the calls at which c reaches the tolerance; the rule then needs
``patience`` more iterations below it, at the recent calls per iteration. This is a
trend, not a promise: it is None when the change is not decreasing or fewer than
``MIN_POINTS`` changes are known, and it is capped at the budget (the budget stops
the study first).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

MIN_POINTS = 3
FIT_POINTS = 6


def predicted_stop_calls(
    calls: Sequence[int],
    changes: Sequence[float | None],
    tolerance: float,
    below: int,
    patience: int,
    budget: int,
) -> int | None:
    """Exact calls at which the measure is expected to stay below ``tolerance``.

    ``calls[k]`` and ``changes[k]`` are the calls spent and the measure (None or inf
    while undefined) at iteration k; ``below`` is how many of the latest values in a
    row were below ``tolerance`` and ``patience`` how many the rule needs (0 for a rule
    that holds at the first value below). Returns None when no decreasing trend is
    seen."""
    pairs = [
        (float(n), float(c))
        for n, c in zip(calls, changes, strict=True)
        if c is not None and math.isfinite(c) and c > 0
    ][-FIT_POINTS:]
    if not calls:
        return None
    per_iteration = _calls_per_iteration(calls)
    now = float(calls[-1])
    if below > 0:  # already under tolerance: only the rest of the patience is left
        return min(budget, round(now + max(patience - below, 0) * per_iteration))
    if len(pairs) < MIN_POINTS:
        return None
    n, c = np.array(pairs).T
    slope, intercept = np.polyfit(n, np.log10(c), 1)
    if not slope < 0:
        return None
    reach = (math.log10(tolerance) - intercept) / slope
    return min(budget, round(max(reach, now) + patience * per_iteration))


def _calls_per_iteration(calls: Sequence[int]) -> float:
    """Mean calls per iteration over the last few iterations (at least 1)."""
    recent = list(calls[-FIT_POINTS:])
    if len(recent) < 2:
        return 1.0
    return max(1.0, (recent[-1] - recent[0]) / (len(recent) - 1))
