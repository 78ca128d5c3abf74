"""The short study the loop tests share: 40 s of the example ascent, any section
overridden (``short_config(infill={"seed": 7})``)."""

from __future__ import annotations

from typing import Any

from altraj.orchestrator.config import StudyConfig, parse_config

SHORT = {"integrator": {"t_final_s": 40.0}}


def short_config(**sections: dict[str, Any]) -> StudyConfig:
    """The short scenario with each given section's values updated."""
    data = {k: dict(v) for k, v in SHORT.items()}
    for name, values in sections.items():
        data.setdefault(name, {}).update(values)
    return parse_config(data)
