"""``altraj report``: the paper's figures for one study and a one-page summary.

:func:`build_report` reads the study (:mod:`altraj.orchestrator.report.data`), draws the
figures (:mod:`altraj.orchestrator.report.figures`) and writes ``index.md`` and
``index.html`` (:mod:`altraj.orchestrator.report.page`). docs/report.md lists the files.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

from altraj.orchestrator.plots import save_figure
from altraj.orchestrator.report.data import ReportData, load_report_data
from altraj.orchestrator.report.figures import (
    convergence_figure,
    doe_figure,
    error_calls_figure,
    robustness_figure,
    strategy_label,
    trajectory_figure,
)
from altraj.orchestrator.report.page import (
    FigureEntry,
    config_toml,
    summary_rows,
    write_html,
    write_markdown,
)

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def default_out_dir(study: str | Path) -> Path:
    """``<dir>/<stem>_report`` next to the study store."""
    study = Path(study)
    return study.with_name(f"{study.stem}_report")


CAPTIONS: dict[str, str] = {
    "trajectory.png": "Altitude, Mach and angle of attack against time: the reference (black) "
    "and the surrogate trajectory at the first, ~1/3, ~2/3 and last iterations, with the "
    "trajectory band when the study stores one (paper Figs 8, 11); below, each of them minus "
    "the reference (symmetric-log scale).",
    "error_calls.png": "Mean relative error of altitude and Mach against the reference at "
    "each iteration, against the exact calls spent (log-log); the dashed line is the exact "
    "calls of the direct integration at the study's tolerances, the dotted lines the floor "
    "of the metric (that direct run against the tight reference: an exact surrogate would "
    "still be that far off).",
    "doe_first.png": "Initial DoE in the altitude-Mach and alpha-Mach planes, the first "
    "surrogate trajectory and the points it selected, the prior corridor (shaded) and the "
    "domain bounds (dashed) (paper Fig. 9).",
    "doe_final.png": "DoE at the last iteration in the altitude-Mach and alpha-Mach planes, "
    "infill points coloured by the iteration that added them, the last surrogate trajectory "
    "and the reference, the prior corridor and the domain bounds (paper Figs 10, 12).",
    "convergence.png": "Per iteration: mean relative error of altitude and Mach against the "
    "reference, exact calls, max GP standard deviation of each output along the trajectory, "
    "and the trajectory change watched by the stagnation rule.",
    "robustness.png": "Robustness to the initial DoE: median and 25-75 % band of the mean "
    "relative errors of altitude and Mach against exact calls, per strategy (paper Fig. 13).",
}


def figure_builders(data: ReportData) -> dict[str, Callable[[], Figure]]:
    """The figures that apply to this study, by file name, in page order.

    The first DoE and the convergence plot need more than one iteration; the
    robustness plot needs the benchmark file.
    """
    many = len(data.record.iterations) > 1
    robustness = data.robustness
    candidates: dict[str, Callable[[], Figure] | None] = {
        "trajectory.png": partial(trajectory_figure, data),
        "error_calls.png": partial(error_calls_figure, data) if many else None,
        "doe_first.png": partial(doe_figure, data, 0) if many else None,
        "doe_final.png": partial(doe_figure, data, -1),
        "convergence.png": partial(convergence_figure, data) if many else None,
        "robustness.png": partial(robustness_figure, robustness) if robustness else None,
    }
    return {name: build for name, build in candidates.items() if build is not None}


def build_report(
    study: str | Path,
    reference: str | Path | None = None,
    robustness: str | Path | None = None,
    out: str | Path | None = None,
) -> list[Path]:
    """Write the report of ``study`` into ``out`` (default :func:`default_out_dir`);
    returns the paths written, figures first, then index.md and index.html."""
    data = load_report_data(study, reference, robustness)
    out_dir = Path(out) if out is not None else default_out_dir(study)
    out_dir.mkdir(parents=True, exist_ok=True)
    figures = []
    for filename, build in figure_builders(data).items():
        save_figure(build(), out_dir / filename)
        figures.append(FigureEntry(filename, CAPTIONS[filename]))
    title = f"altraj study report: {data.path.name} ({strategy_label(data.record.strategy)})"
    rows = summary_rows(data)
    config = config_toml(data.record.config_json)
    return [
        *(out_dir / f.filename for f in figures),
        write_markdown(out_dir / "index.md", title, rows, figures, config),
        write_html(out_dir / "index.html", title, rows, figures, config),
    ]
