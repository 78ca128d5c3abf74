"""Rows of the report table about the jobs: which adapter computed them, how the
failed ones failed (the plausibility gate's rejections included), and the range of
each diagnostic the codes reported (docs/adapters.md, "Diagnostics")."""

from __future__ import annotations

from collections import Counter

from altraj.orchestrator.store import StudyRecord


def job_rows(record: StudyRecord) -> list[tuple[str, str]]:
    """(label, value) rows: adapters, failures by class, diagnostics ranges."""
    rows = []
    adapters = Counter(r.adapter or "not recorded" for r in record.doe)
    rows.append(("adapters", "; ".join(f"{a}: {n} jobs" for a, n in adapters.most_common())))
    failures = Counter(r.failure_class for r in record.doe if not r.ok)
    if failures:
        rows.append(("failed by class", ", ".join(f"{c} {n}" for c, n in sorted(failures.items()))))
    for key, values in sorted(_diagnostics(record).items()):
        numbers = [v for v in values if isinstance(v, int | float) and not isinstance(v, bool)]
        if len(numbers) == len(values):
            text = f"{min(numbers):.6g} to {max(numbers):.6g} over {len(values)} jobs"
        else:
            text = f"{len(set(map(str, values)))} distinct values over {len(values)} jobs"
        rows.append((f"diagnostic {key}", text))
    return rows


def _diagnostics(record: StudyRecord) -> dict[str, list[object]]:
    found: dict[str, list[object]] = {}
    for row in record.doe:
        for key, value in row.diagnostics.items():
            found.setdefault(key, []).append(value)
    return found
