"""Figures (matplotlib, optional extra ``plot``): the shared primitives and the two
small plots of ``altraj reference --plot`` and ``altraj run``.

The report figures (:mod:`altraj.orchestrator.report.figures`) are built from the same
primitives: :func:`pyplot`, :func:`save_figure`, :func:`figure_legend` and
:func:`time_history_figure`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from altraj.common.domain import IDX_ALPHA, IDX_H, IDX_MACH
from altraj.common.errors import UserError

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from altraj.orchestrator.store import TrajectoryArrays

DPI = 110
REFERENCE_STYLE = {"color": "k", "lw": 2.2, "ls": "-"}
#: Okabe & Ito's colour-blind-safe qualitative palette (no black: black is the reference)
PALETTE = ("#0072B2", "#E69F00", "#009E73", "#CC79A7", "#D55E00", "#56B4E9", "#F0E442")

# (column of z, axis label, factor from stored units to plotted units)
ZVar = tuple[int, str, float]
ALTITUDE: ZVar = (IDX_H, "altitude [km]", 1e-3)
MACH: ZVar = (IDX_MACH, "Mach [-]", 1.0)
ALPHA: ZVar = (IDX_ALPHA, "angle of attack [deg]", 1.0)
TIME_PANELS: tuple[ZVar, ...] = (ALTITUDE, MACH, ALPHA)
RESIDUAL_PANELS: tuple[ZVar, ...] = (
    (IDX_H, "altitude [m]", 1.0),
    (IDX_MACH, "Mach [-]", 1.0),
    (IDX_ALPHA, "angle of attack [deg]", 1.0),
)


def pyplot():
    """matplotlib.pyplot on the non-interactive Agg backend, or a one-line error."""
    try:
        import matplotlib
    except ImportError:
        raise UserError("plots need matplotlib: pip install 'altraj[plot]'") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG at :data:`DPI`, release it, and return the path."""
    plt = pyplot()
    fig.savefig(path, dpi=DPI)
    plt.close(fig)
    return Path(path)


def figure_legend(fig: Figure, ax: Axes, max_columns: int = 5) -> None:
    """One legend under the panels of ``fig`` with the entries of ``ax``."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), max_columns))


@dataclass
class Curve:
    """One trajectory to draw against time: its label, colour and optional band.

    ``band`` is (lo, hi), each (N, k): lower and upper bounds of the first k columns
    of ``z`` at the trajectory's steps; a panel whose column is >= k gets no band.
    """

    trajectory: TrajectoryArrays
    label: str
    color: str | tuple[float, ...]
    band: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None


LINE_POINTS = 600  # samples of a curve drawn from its dense output


def series(traj: TrajectoryArrays, col: int, t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Column ``col`` of z (h [m], Mach, alpha [deg], ...) of a stored trajectory at
    times ``t`` within its span. Altitude and Mach come from the RK45 dense output (the
    continuous states the accuracy metric uses: h = r - R_E, M = v / a(h)); the other
    columns (alpha follows the piecewise-linear pitch table, the trim the rest) are
    straight lines between the accepted steps."""
    if col in (IDX_H, IDX_MACH):
        from altraj.orchestrator.core.metrics import flight_values
        from altraj.orchestrator.reference import dense_of

        return flight_values(dense_of(traj)(t))[:, 0 if col == IDX_H else 1]
    return np.interp(t, traj.t, traj.z[:, col])


def _line_times(traj: TrajectoryArrays) -> NDArray[np.float64]:
    return np.linspace(float(traj.t[0]), float(traj.t[-1]), LINE_POINTS)


def _draw_curve(ax: Axes, curve: Curve, var: ZVar) -> None:
    col, _, scale = var
    traj = curve.trajectory
    t = _line_times(traj)
    ax.plot(t, series(traj, col, t) * scale, color=curve.color, ls="--", lw=1.5, label=curve.label)
    if curve.band is not None and col < curve.band[0].shape[1]:
        lo, hi = curve.band
        ax.fill_between(
            traj.t, lo[:, col] * scale, hi[:, col] * scale, color=curve.color, alpha=0.2
        )


def residual(
    traj: TrajectoryArrays, reference: TrajectoryArrays, col: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(t, surrogate - reference) of column ``col`` of z on a fine grid over the span
    both trajectories cover, each evaluated by :func:`series`. For alpha =
    theta_cmd(t) - gamma (core/dynamics.py) both share the pitch command, so the
    residual is minus that of gamma, from the dense outputs."""
    from altraj.orchestrator.core.dynamics import IDX_GAMMA
    from altraj.orchestrator.reference import dense_of

    t0 = max(float(traj.t[0]), float(reference.t[0]))
    t1 = min(float(traj.t[-1]), float(reference.t[-1]))
    if not t1 > t0:
        return np.empty(0), np.empty(0)
    t = np.linspace(t0, t1, LINE_POINTS)
    if col == IDX_ALPHA:
        gamma = dense_of(traj)(t)[:, IDX_GAMMA] - dense_of(reference)(t)[:, IDX_GAMMA]
        return t, -np.degrees(gamma)
    return t, series(traj, col, t) - series(reference, col, t)


def time_history_figure(
    reference: TrajectoryArrays | None,
    curves: list[Curve],
    title: str,
    residuals: bool = False,
) -> Figure:
    """Altitude, Mach and angle of attack against time, one panel each: the
    reference in black, each curve dashed (with its band when it has one); one
    legend under the panels. With ``residuals`` (and a reference) a second row shows
    each curve minus the reference (symmetric-log scale: early iterations are far off,
    late ones close; the linear range is the last curve's largest residual)."""
    plt = pyplot()
    rows = 2 if residuals and reference is not None else 1
    fig, axes = plt.subplots(
        rows, 3, figsize=(13, 4.4 * rows), layout="constrained", sharex=True, squeeze=False
    )
    for ax, var in zip(axes[0], TIME_PANELS, strict=True):
        if reference is not None:
            col, _, scale = var
            t = _line_times(reference)
            ax.plot(t, series(reference, col, t) * scale, label="reference", **REFERENCE_STYLE)
        for curve in curves:
            _draw_curve(ax, curve, var)
        ax.set_ylabel(var[1])
        ax.grid(alpha=0.3)
    if rows == 2 and reference is not None:
        for ax, (col, label, scale) in zip(axes[1], RESIDUAL_PANELS, strict=True):
            last = 0.0
            for curve in curves:
                t, r = residual(curve.trajectory, reference, col)
                ax.plot(t, r * scale, color=curve.color, lw=1.4)
                last = float(np.max(np.abs(r * scale))) if len(r) else last
            ax.axhline(0.0, **REFERENCE_STYLE)
            # the linear range: the last curve's largest residual, up to a power of ten
            linthresh = 10.0 ** np.ceil(np.log10(max(last, 1e-12)))
            ax.set_yscale("symlog", linthresh=linthresh, linscale=1.5)
            ax.yaxis.set_major_formatter(plt.FuncFormatter(lambda v, _: f"{v:.3g}"))
            ax.set_ylabel(f"surrogate - reference\n{label}")
            ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    figure_legend(fig, axes[0][0])
    fig.suptitle(title)
    return fig


def plot_reference(traj: TrajectoryArrays, path: str | Path) -> None:
    """Altitude, Mach, alpha, delta, far and mass against time, one panel each."""
    plt = pyplot()
    panels = [
        ("altitude [km]", traj.z[:, 0] / 1e3),
        ("Mach [-]", traj.z[:, 1]),
        ("angle of attack [deg]", traj.z[:, 2]),
        ("elevator (trim) [deg]", traj.z[:, 3]),
        ("fuel-to-air ratio [-]", traj.z[:, 4]),
        ("mass [kg]", traj.states[:, 3]),
    ]
    fig, axes = plt.subplots(3, 2, figsize=(10, 8), sharex=True, layout="constrained")
    for ax, (label, values) in zip(axes.flat, panels, strict=True):
        ax.plot(traj.t, values, lw=1.5)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    fig.suptitle(f"Direct RK45 reference ({len(traj.t) - 1} steps)")
    save_figure(fig, path)


def plot_study(
    reference: TrajectoryArrays | None, surrogate: TrajectoryArrays, path: str | Path, title: str
) -> None:
    """Surrogate trajectory against the reference: altitude, Mach, alpha over time, and
    (with a reference) the surrogate minus the reference below."""
    curves = [Curve(surrogate, "surrogate", PALETTE[1])]
    save_figure(time_history_figure(reference, curves, title, residuals=True), path)
