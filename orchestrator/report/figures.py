"""The report's figures, each built by a function that returns the matplotlib
Figure (so tests can inspect it) and saved by :func:`altraj.orchestrator.plots.save_figure`.

They follow the paper: trajectories against the reference at chosen iterations
(Figs 8, 11), the DoE in the altitude-Mach and alpha-Mach planes (Figs 9, 10, 12),
the convergence of the study, and the robustness benchmark (Fig. 13).
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_H, IDX_MACH, N_Z, Y_NAMES, Y_UNITS
from altraj.orchestrator.config import StudyConfig, parse_config
from altraj.orchestrator.plots import (
    ALPHA,
    ALTITUDE,
    MACH,
    PALETTE,
    REFERENCE_STYLE,
    Curve,
    ZVar,
    figure_legend,
    pyplot,
    time_history_figure,
)

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from altraj.orchestrator.report.data import Quartiles, ReportData, Robustness
    from altraj.orchestrator.store import IterationRecord, TrajectoryArrays

PLANES: tuple[tuple[ZVar, ZVar], ...] = ((MACH, ALTITUDE), (MACH, ALPHA))
STRATEGY_LABELS = {
    "gp": "GP infill",
    "goal": "Goal-oriented infill",
    "random": "Random infill",
    "none": "No infill",
}
INFILL_CMAP = "viridis"


def strategy_label(strategy: str) -> str:
    """The paper's name of an infill strategy ("GP infill", ...), else the name itself."""
    return STRATEGY_LABELS.get(strategy, strategy)


def chosen_iterations(n: int) -> list[int]:
    """The first, ~1/3, ~2/3 and last of ``n`` iterations (distinct, in order)."""
    return sorted({round(k * (n - 1) / 3) for k in range(4)})


def _calls_label(data: ReportData, index: int) -> str:
    it = data.record.iterations[index]
    return f"iteration {it.index} ({it.n_calls} calls)"


def trajectory_figure(data: ReportData) -> Figure:
    """Altitude, Mach, alpha against time: the reference and the surrogate at the
    chosen iterations, with the trajectory band where the store holds one."""
    indices = chosen_iterations(len(data.record.iterations))
    curves = [
        Curve(
            trajectory=data.record.iterations[i].trajectory,
            label=_calls_label(data, i),
            color=PALETTE[k % len(PALETTE)],
            band=data.bands.get(data.record.iterations[i].index),
        )
        for k, i in enumerate(indices)
    ]
    title = f"Surrogate trajectories against the reference ({strategy_label(data.record.strategy)})"
    return time_history_figure(data.reference, curves, title, residuals=True)


def error_calls_figure(data: ReportData) -> Figure:
    """The paper's key picture for one study: the error of each iteration's trajectory
    against the exact calls spent so far (log-log), the direct reference's exact calls
    marked, and the metric's floor drawn when it is known."""
    plt = pyplot()
    its = data.record.iterations
    calls = np.array([it.n_calls for it in its], dtype=float)
    errors = _positive(data.errors)
    fig, ax = plt.subplots(figsize=(8, 5.2), layout="constrained")
    for j, name in enumerate(("altitude", "Mach")):
        ax.plot(calls, errors[:, j], "o-", ms=4, lw=1.5, color=PALETTE[j], label=name)
        if data.floor is not None and data.floor[j] > 0:
            ax.axhline(
                data.floor[j],
                color=PALETTE[j],
                ls=":",
                lw=1.5,
                label=f"metric floor, {name}: {data.floor[j]:.2g} %",
            )
    attrs = {} if data.reference is None else data.reference.attrs
    # the fair baseline: the direct integration at the study's own tolerances (the tight
    # reference the errors are measured against costs more; orchestrator/reference.py)
    direct = attrs.get("production_exact_calls") or attrs.get("exact_calls")
    if direct:
        ax.axvline(
            float(direct), color="k", ls="--", lw=1.5, label=f"direct integration: {direct} calls"
        )
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(  # 20, 30, 50, 200, ...: enough to read, not crowded
        plt.FuncFormatter(lambda v, _: f"{v:g}" if f"{v:e}"[0] in "235" else "")
    )
    ax.tick_params(axis="x", which="minor", labelsize="small")
    ax.set_xlabel("exact calls (initial DoE included)")
    ax.set_ylabel("mean relative error vs reference [%]")
    ax.grid(alpha=0.3, which="both")
    if np.isnan(errors).all():
        _note(ax, "no reference: errors unknown")
    ax.legend(fontsize="small")
    fig.suptitle(f"Error against exact calls ({strategy_label(data.record.strategy)})")
    return fig


def _path(ax: Axes, traj: TrajectoryArrays, x: ZVar, y: ZVar, **style: Any) -> None:
    """A trajectory drawn in the (x, y) plane of two z variables."""
    ax.plot(traj.z[:, x[0]] * x[2], traj.z[:, y[0]] * y[2], **style)


def _points(ax: Axes, z: NDArray[np.float64], x: ZVar, y: ZVar, **style: Any) -> None:
    """Points (k, 6) scattered in the (x, y) plane of two z variables."""
    ax.scatter(z[:, x[0]] * x[2], z[:, y[0]] * y[2], **style)


def _doe_layers(data: ReportData, it: IterationRecord) -> list[tuple[NDArray, dict[str, Any]]]:
    """The point sets of the DoE figure at iteration ``it`` and their scatter styles:
    initial DoE, infill points (coloured by the iteration that added them), failed
    evaluations, and the points ``it`` selected; empty sets are left out."""
    rows = [r for r in data.record.doe if r.iteration <= it.index]
    z = np.array([r.z for r in rows]).reshape(-1, N_Z)
    added = np.array([r.iteration for r in rows], dtype=int)
    failed = np.array([not r.ok for r in rows], dtype=bool)
    initial, infill = (added == 0) & ~failed, (added > 0) & ~failed
    first = "offline" if data.record.strategy == "none" else "initial"
    selected = f"selected at iteration {it.index} ({len(it.selected_z)})"
    layers = [
        (z[initial], dict(facecolors="none", edgecolors="0.35", s=30,
                          label=f"{first} DoE ({initial.sum()})")),
        (z[infill], dict(c=added[infill], cmap=INFILL_CMAP, vmin=1, vmax=max(it.index, 1),
                         s=22, marker="s", label=f"infill points ({infill.sum()})")),
        (z[failed], dict(color="red", marker="x", s=40,
                         label=f"failed evaluations ({failed.sum()})")),
        (it.selected_z, dict(color="limegreen", edgecolors="k", s=70, zorder=5, label=selected)),
    ]  # fmt: skip
    return [(points, style) for points, style in layers if len(points)]


CORRIDOR_COLOR = "#56B4E9"


def _corridor(ax: Axes, config: StudyConfig, x: ZVar, y: ZVar, samples: int = 400) -> None:
    """The prior corridor the initial DoE is drawn from (core/doe.py), shaded in the
    (x, y) plane: the union over the prior's time span of the boxes prior +- half
    widths; a variable the corridor does not bound (alpha) spans its whole domain."""
    from altraj.orchestrator.core.doe import prior_at

    prior = config.prior
    centre = prior_at(np.linspace(0.0, 1.0, samples), prior)  # (samples, 3): h, M, m_prop
    half = {IDX_H: prior.half_width_altitude_m, IDX_MACH: prior.half_width_mach}
    column = {IDX_H: 0, IDX_MACH: 1}
    bounds = config.domain.to_domain().bounds
    grids, near = [], []
    for var in (x, y):
        col = var[0]
        lo, hi = bounds[col]
        grid = np.linspace(lo, hi, 300)
        grids.append(grid)
        if col in half:
            near.append(np.abs(grid[None, :] - centre[:, column[col], None]) <= half[col])
        else:
            near.append(np.ones((samples, len(grid)), dtype=bool))
    # mask[j, i]: some prior sample's box holds (x_i, y_j)
    mask = ((near[1].T.astype(int) @ near[0].astype(int)) > 0).astype(float)
    gx, gy = (g * var[2] for g, var in zip(grids, (x, y), strict=True))
    ax.contourf(gx, gy, mask, levels=[0.5, 1.5], colors=[CORRIDOR_COLOR], alpha=0.22)
    ax.plot([], [], color=CORRIDOR_COLOR, alpha=0.5, lw=8, label="prior corridor")


def _domain_box(ax: Axes, config: StudyConfig, x: ZVar, y: ZVar) -> None:
    """The exact model's domain bounds in the (x, y) plane, dashed, with some margin."""
    bounds = config.domain.to_domain().bounds
    (x0, x1), (y0, y1) = bounds[x[0]] * x[2], bounds[y[0]] * y[2]
    ax.plot([x0, x1, x1, x0, x0], [y0, y0, y1, y1, y0], color="0.45", ls="--", lw=1.2,
            label="domain bounds")  # fmt: skip
    mx, my = 0.03 * (x1 - x0), 0.03 * (y1 - y0)
    ax.set_xlim(x0 - mx, x1 + mx)
    ax.set_ylim(y0 - my, y1 + my)


def doe_figure(data: ReportData, index: int) -> Figure:
    """The DoE that iteration ``index`` was fitted on, in the altitude-Mach and
    alpha-Mach planes, with that iteration's trajectory, the points it selected,
    and the reference (paper Figs 9, 10, 12)."""
    plt = pyplot()
    it = data.record.iterations[index]
    layers = _doe_layers(data, it)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5), layout="constrained")
    config = parse_config(json.loads(data.record.config_json), "stored config")
    for ax, (x, y) in zip(axes, PLANES, strict=True):
        _corridor(ax, config, x, y)
        _domain_box(ax, config, x, y)
        if data.reference is not None:
            _path(ax, data.reference, x, y, label="reference", **REFERENCE_STYLE)
        _path(ax, it.trajectory, x, y, color="C1", ls="--", lw=1.8, label=_calls_label(data, index))
        for points, style in layers:
            _points(ax, points, x, y, **style)
        ax.set_xlabel(x[1])
        ax.set_ylabel(y[1])
        ax.grid(alpha=0.3)
    if any("c" in style for _, style in layers):
        norm = plt.Normalize(1, max(it.index, 1))
        mappable = plt.cm.ScalarMappable(norm=norm, cmap=INFILL_CMAP)
        fig.colorbar(
            mappable,
            ax=axes,
            label="iteration that added the point",
            shrink=0.9,
            ticks=plt.MaxNLocator(integer=True),
        )
    figure_legend(fig, axes[0])
    fig.suptitle(
        f"DoE and trajectory at iteration {it.index} ({strategy_label(data.record.strategy)})"
    )
    return fig


def _positive(values: NDArray) -> NDArray[np.float64]:
    """``values`` with non-positive and non-finite entries as NaN (not drawn on log axes)."""
    values = np.asarray(values, dtype=float)
    return np.where(np.isfinite(values) & (values > 0), values, np.nan)


def _iteration_panel(
    ax: Axes, x: NDArray[np.float64], series: dict[str, NDArray], ylabel: str, log: bool
) -> None:
    """One line with markers per named series against the iteration."""
    for label, values in series.items():
        ax.plot(x, values, "o-", ms=3.5, lw=1.3, label=label)
    if log:
        ax.set_yscale("log")
    ax.xaxis.get_major_locator().set_params(integer=True)
    ax.set_ylabel(ylabel)
    ax.grid(alpha=0.3)
    if len(series) > 1:
        ax.legend(fontsize="small")


def _note(ax: Axes, text: str) -> None:
    """A grey remark in the middle of an empty panel."""
    ax.text(
        0.5,
        0.6,
        text,
        ha="center",
        va="center",
        transform=ax.transAxes,
        color="0.4",
        bbox={"facecolor": "white", "edgecolor": "0.7"},
    )


def convergence_figure(data: ReportData) -> Figure:
    """Per iteration: error against the reference [%], exact calls, max GP std per
    output, and the trajectory change the stagnation rule watches."""
    plt = pyplot()
    its = data.record.iterations
    x = np.array([it.index for it in its], dtype=float)
    fig, axes = plt.subplots(2, 2, figsize=(12, 8), sharex=True, layout="constrained")
    (err_ax, calls_ax), (std_ax, change_ax) = axes
    errors = _positive(data.errors)
    _iteration_panel(
        err_ax,
        x,
        {"altitude": errors[:, 0], "Mach": errors[:, 1]},
        "mean relative error vs reference [%]",
        log=True,
    )
    if np.isnan(errors).all():
        _note(err_ax, "no reference: errors unknown")
    _iteration_panel(
        calls_ax,
        x,
        {"exact calls": np.array([it.n_calls for it in its])},
        "exact calls (cumulative)",
        log=False,
    )
    max_std = np.array([it.max_std for it in its], dtype=float).reshape(-1, len(Y_NAMES))
    _iteration_panel(
        std_ax,
        x,
        {
            f"{n} [{u}]": max_std[:, j]
            for j, (n, u) in enumerate(zip(Y_NAMES, Y_UNITS, strict=True))
        },
        "max GP std along the trajectory",
        log=True,
    )
    change = _positive([it.change for it in its])
    _iteration_panel(change_ax, x, {"change": change}, "trajectory change [-]", log=True)
    tolerance = json.loads(data.record.config_json).get("stop", {}).get("tolerance")
    if tolerance:
        change_ax.axhline(tolerance, color="k", ls=":", label=f"tolerance {tolerance:g}")
        change_ax.legend(fontsize="small")
    if np.isnan(change).all():
        _note(change_ax, "no change measured yet (first iterations)")
    for ax in axes[-1]:
        ax.set_xlabel("iteration")
    fig.suptitle(f"Convergence of the study ({strategy_label(data.record.strategy)})")
    return fig


def _band(ax: Axes, calls: NDArray, q: Quartiles, label: str, color: str) -> None:
    """A median line and its shaded 25-75 % band against exact calls."""
    ax.plot(calls, _positive(q.median), color=color, lw=1.8, label=label)
    ax.fill_between(calls, _positive(q.q25), _positive(q.q75), color=color, alpha=0.25, lw=0)


def robustness_figure(robustness: Robustness) -> Figure:
    """Median and 25-75 % band of the altitude and Mach errors against exact calls,
    one curve per strategy (paper Fig. 13)."""
    plt = pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    for ax, (name, attr) in zip(axes, (("altitude", "alt"), ("Mach", "mach")), strict=True):
        for k, (strategy, curves) in enumerate(robustness.strategies.items()):
            _band(ax, curves.calls, getattr(curves, attr), strategy_label(strategy), f"C{k}")
        ax.set_yscale("log")
        ax.set_xlabel("exact calls")
        ax.set_ylabel(f"mean relative error of {name} [%]")
        ax.grid(alpha=0.3)
        ax.legend()
    title = "Robustness to the initial DoE: median and 25-75 % band"
    if robustness.reference_rhs_evaluations is not None:
        title += f" (direct reference: {robustness.reference_rhs_evaluations} RHS evaluations)"
    fig.suptitle(title)
    return fig
