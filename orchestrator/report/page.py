"""The one-page summary of a report: a table of the study and its figures, written
as ``index.md`` and as a self-contained ``index.html`` (no external assets)."""

from __future__ import annotations

import html
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from altraj.orchestrator.commands.output import stop_sentence
from altraj.orchestrator.report.data import ReportData
from altraj.orchestrator.report.jobs import job_rows


@dataclass(frozen=True)
class FigureEntry:
    """A figure file of the report (relative to the report directory) and its caption."""

    filename: str
    caption: str


def _pct(value: float) -> str:
    return "unknown" if math.isnan(value) else f"{value:.3g} %"


def _seconds(values: list[float]) -> str:
    """Total and per-iteration mean of wall times (one value per iteration)."""
    total = float(sum(values))
    return f"{total:.2f} s total, {total / len(values):.3f} s per iteration"


def _reference_rows(data: ReportData, calls: int) -> list[tuple[str, str]]:
    """Where the reference comes from, its cost when known, and the call reduction."""
    if data.reference is None:
        return [("reference", "none: errors unknown")]
    attrs = data.reference.attrs
    cost = [
        f"{attrs[k]} {name}"
        for k, name in (("exact_calls", "exact calls"), ("rhs_evaluations", "RHS evaluations"))
        if k in attrs
    ]
    rows = [("reference", ", ".join([data.reference_source, *cost]))]
    if attrs.get("exact_calls") and calls:
        reduction = attrs["exact_calls"] / calls
        rows.append(("exact-call reduction", f"{reduction:.1f}x fewer than the reference"))
    return rows


def summary_rows(data: ReportData) -> list[tuple[str, str]]:
    """(label, value) rows of the study table."""
    record, its = data.record, data.record.iterations
    config = json.loads(record.config_json)
    calls = len(record.doe)
    failed = sum(not r.ok for r in record.doe)
    last = its[-1].trajectory
    return [
        ("study store", str(data.path)),
        ("strategy", f"{record.strategy} ({config.get('infill', {}).get('mode', 'sync')} mode)"),
        ("seed", str(record.seed)),
        ("exact calls", str(calls)),
        ("failed jobs", str(failed)),
        ("iterations", str(len(its))),
        (
            "stop reason",
            f"{record.stop_reason or '-'}: "
            + stop_sentence(record.stop_reason, record.stop_message),
        ),
        ("final altitude error", _pct(data.errors[-1, 0])),
        ("final Mach error", _pct(data.errors[-1, 1])),
        ("final trajectory", f"t_end = {last.t[-1]:.1f} s, {last.attrs.get('status', '?')}"),
        ("GP fit wall time", _seconds([it.fit_s for it in its])),
        ("surrogate trajectory wall time", _seconds([it.trajectory_s for it in its])),
        ("exact evaluations wall time", f"{sum(r.wall_s for r in record.doe):.2f} s summed"),
        *_reference_rows(data, calls),
        *_floor_rows(data),
        *provenance_rows(record.provenance, record.config_json),
        *job_rows(record),
    ]


def _floor_rows(data: ReportData) -> list[tuple[str, str]]:
    if data.floor is None:
        return [("metric floor", "unknown (the reference holds none)")]
    alt, mach = data.floor
    return [
        (
            "metric floor",
            f"altitude {alt:.2g} %, Mach {mach:.2g} % (the production-tolerance direct run "
            "against the tight reference)",
        )
    ]


def provenance_rows(provenance: dict[str, Any], config_json: str) -> list[tuple[str, str]]:
    """What produced the study (orchestrator/provenance.py), as (label, value) rows."""
    from altraj.orchestrator.provenance import config_hash

    if not provenance:
        return [("provenance", "not recorded (a store written before altraj recorded it)")]
    versions = ", ".join(
        f"{name} {provenance[key]}"
        for name, key in (
            ("Python", "python"),
            ("numpy", "numpy"),
            ("scipy", "scipy"),
            ("h5py", "h5py"),
            ("pydantic", "pydantic"),
            ("eclipse-zenoh", "zenoh"),
        )
        if provenance.get(key)
    )
    rows = [
        ("altraj", f"{provenance.get('altraj')} (git {provenance.get('git_commit') or 'none'})"),
        ("dependencies", versions),
        ("host", f"{provenance.get('host')} ({provenance.get('platform')})"),
        ("config hash", f"{config_hash(config_json)} (recorded {provenance.get('config_hash')})"),
    ]
    if provenance.get("earlier"):
        rows.append(("earlier runs", f"{len(provenance['earlier'])} with other code or config"))
    return rows


def config_toml(config_json: str) -> str:
    """The study's config as TOML (every field, as stored)."""
    from altraj.orchestrator.config_doc import toml_document

    return toml_document(json.loads(config_json))


def write_markdown(
    path: Path,
    title: str,
    rows: list[tuple[str, str]],
    figures: list[FigureEntry],
    config: str = "",
) -> Path:
    """``index.md``: the table, then each figure with its caption, then the config."""
    lines = [f"# {title}", "", "| quantity | value |", "|---|---|"]
    lines += [f"| {label} | {value.replace('|', '/')} |" for label, value in rows]
    for fig in figures:
        lines += ["", f"![{Path(fig.filename).stem}]({fig.filename})", "", f"*{fig.caption}*"]
    if config:
        lines += ["", "## Study config", "", "```toml", config.rstrip(), "```"]
    path.write_text("\n".join(lines) + "\n")
    return path


_STYLE = (
    "body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em;color:#222}"
    "table{border-collapse:collapse;margin-bottom:2em}"
    "td,th{border:1px solid #bbb;padding:.3em .7em;text-align:left}"
    "th{background:#eee}img{max-width:100%;border:1px solid #ddd}"
    "figure{margin:0 0 2em 0}figcaption{color:#555;font-style:italic}"
    "pre{background:#f6f6f6;border:1px solid #ddd;padding:1em;overflow-x:auto}"
)


def write_html(
    path: Path,
    title: str,
    rows: list[tuple[str, str]],
    figures: list[FigureEntry],
    config: str = "",
) -> Path:
    """``index.html``: the same page, plain HTML with inline CSS, figures by relative link."""
    esc = html.escape
    table = "\n".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in rows)
    body = "\n".join(
        f'<figure><a href="{esc(f.filename)}"><img src="{esc(f.filename)}" '
        f'alt="{esc(f.caption)}"></a><figcaption>{esc(f.caption)}</figcaption></figure>'
        for f in figures
    )
    path.write_text(
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        f"<title>{esc(title)}</title><style>{_STYLE}</style></head>\n<body>\n"
        f"<h1>{esc(title)}</h1>\n<table>\n{table}\n</table>\n{body}\n"
        + (f"<h2>Study config</h2>\n<pre>{esc(config)}</pre>\n" if config else "")
        + "</body></html>\n"
    )
    return path
