"""Command-line values shared by the benchmarks."""

from __future__ import annotations

from altraj.common.errors import UserError


def comma_list(text: str, what: str) -> list[str]:
    """The non-empty, stripped parts of a comma-separated option value ``what`` (e.g.
    ``--workers``); a one-line UserError when there are none."""
    items = [part.strip() for part in text.split(",") if part.strip()]
    if not items:
        raise UserError(f"{what} must not be empty")
    return items
