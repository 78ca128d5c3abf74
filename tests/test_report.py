"""``altraj report``: the figures' content, the summary page, and bad input."""

from __future__ import annotations

import copy
import json
import shutil
from pathlib import Path

import h5py
import numpy as np
import pytest

from altraj.orchestrator.cli import main
from altraj.orchestrator.config import load_config, parse_config
from altraj.orchestrator.core.dynamics import R_EARTH_M
from altraj.orchestrator.evaluator import LocalEvaluator
from altraj.orchestrator.iteration_files import iterations_dir
from altraj.orchestrator.plots import plot_reference, plot_study, pyplot
from altraj.orchestrator.reference import cached_reference
from altraj.orchestrator.report import default_out_dir, figure_builders
from altraj.orchestrator.report.data import ReportData, load_report_data
from altraj.orchestrator.report.figures import (
    chosen_iterations,
    convergence_figure,
    doe_figure,
    robustness_figure,
    trajectory_figure,
)
from altraj.orchestrator.store import StudyRecord, StudyStore, write_snapshot
from altraj.orchestrator.study import Study, new_record
from altraj.worker.models.representative import evaluate_point

BUDGET = 30
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def study_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A small gp study on the representative model, with its reference in the store."""
    directory = tmp_path_factory.mktemp("study")
    data = load_config(None).model_dump(mode="json")
    data["stop"]["budget"] = BUDGET
    config = parse_config(data, "test")
    reference = cached_reference(config, directory)
    store = StudyStore.create(directory / "study.h5", new_record(config))
    Study(config, LocalEvaluator(evaluate_point), store=store, reference=reference).run()
    store.record.reference = reference
    store.close()
    return store.path


@pytest.fixture(scope="module")
def data(study_path: Path) -> ReportData:
    return load_report_data(study_path)


@pytest.fixture()
def robustness_file(tmp_path: Path) -> Path:
    """A synthetic ``altraj bench robustness`` output: three strategies, 4 budgets."""
    calls = [20, 40, 60, 80]

    def curves(scale: float) -> dict[str, list[float]]:
        median = [scale * 10.0 ** (-k) for k in range(4)]
        return {
            f"{var}_{key}": [m * factor for m in median]
            for var in ("alt", "mach")
            for key, factor in (("median", 1.0), ("q25", 0.5), ("q75", 2.0))
        }

    doc = {
        "strategies": {
            name: {"calls": calls, **curves(s)}
            for name, s in (("gp", 1.0), ("random", 3.0), ("none", 10.0))
        },
        "reference_rhs_evaluations": 177,
    }
    path = tmp_path / "robustness.json"
    path.write_text(json.dumps(doc))
    return path


def _legend_texts(fig) -> list[str]:
    legend = fig.legends[0] if fig.legends else fig.axes[0].get_legend()
    return [t.get_text() for t in legend.get_texts()]


def _close(fig) -> None:
    pyplot().close(fig)


def test_chosen_iterations_are_first_thirds_and_last() -> None:
    assert chosen_iterations(1) == [0]
    assert chosen_iterations(3) == [0, 1, 2]
    assert chosen_iterations(10) == [0, 3, 6, 9]


def test_report_command_writes_figures_and_summary(
    study_path: Path, robustness_file: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["report", str(study_path), "--robustness", str(robustness_file)]) == 0
    out_dir = default_out_dir(study_path)
    assert out_dir == study_path.parent / "study_report"
    names = ["trajectory", "error_calls", "doe_first", "doe_final", "convergence", "robustness"]
    expected = [out_dir / f"{n}.png" for n in names] + [
        out_dir / "index.md",
        out_dir / "index.html",
    ]
    assert capsys.readouterr().out.split() == [str(p) for p in expected]
    for png in expected[:-2]:
        assert png.read_bytes()[:8] == PNG_SIGNATURE
        height, width, _ = pyplot().imread(png).shape
        assert 800 < width < 1700 and 400 < height < 1000
    record = load_report_data(study_path).record
    page = (out_dir / "index.html").read_text()
    for value in (
        "gp (sync mode)",
        f"<td>{len(record.doe)}</td>",
        record.stop_reason,
        f"<td>{len(record.iterations)}</td>",
        "final altitude error",
    ):
        assert value in page
    assert "http://" not in page and "https://" not in page
    assert all(f'<img src="{n}.png"' in page for n in names)
    markdown = (out_dir / "index.md").read_text()
    assert f"| exact calls | {len(record.doe)} |" in markdown
    assert "](robustness.png)" in markdown


def test_summary_errors_match_the_last_iteration(data: ReportData) -> None:
    from altraj.orchestrator.report.page import summary_rows

    rows = dict(summary_rows(data))
    last = data.record.iterations[-1].trajectory.attrs
    assert rows["final altitude error"] == f"{last['alt_mean_pct']:.3g} %"
    assert rows["final Mach error"] == f"{last['mach_mean_pct']:.3g} %"
    assert rows["failed jobs"] == "0"
    assert rows["exact-call reduction"].endswith("x fewer than the reference")


def test_trajectory_figure_draws_reference_and_chosen_iterations(data: ReportData) -> None:
    fig = trajectory_figure(data)
    its = data.record.iterations
    chosen = chosen_iterations(len(its))
    assert len(fig.axes) == 6  # values, then residuals against the reference
    top, residuals = fig.axes[:3], fig.axes[3:]
    assert [ax.get_ylabel() for ax in top] == [
        "altitude [km]",
        "Mach [-]",
        "angle of attack [deg]",
    ]
    assert [ax.get_ylabel().split("\n")[0] for ax in residuals] == ["surrogate - reference"] * 3
    assert all(ax.get_xlabel() == "time [s]" for ax in residuals)
    assert all(len(ax.lines) == 1 + len(chosen) for ax in fig.axes)
    assert not any(ax.collections for ax in fig.axes)  # no band stored
    # the residual is the surrogate minus the reference, in metres, both from their
    # dense outputs on a fine grid over the common span
    from altraj.orchestrator.core.metrics import flight_values
    from altraj.orchestrator.reference import dense_of

    last = its[chosen[-1]].trajectory
    line = residuals[0].lines[-2]  # the last chosen iteration (the zero line is last)
    t = line.get_xdata()
    assert len(t) > 10 * len(last.t)  # drawn from the dense output, not step to step
    expected = (
        flight_values(dense_of(last)(t))[:, 0] - flight_values(dense_of(data.reference)(t))[:, 0]
    )
    np.testing.assert_allclose(line.get_ydata(), expected, atol=1e-9)
    assert len({line.get_color() for line in top[0].lines}) == 1 + len(chosen)  # distinct colours
    assert _legend_texts(fig) == ["reference"] + [
        f"iteration {its[i].index} ({its[i].n_calls} calls)" for i in chosen
    ]
    # the reference's altitude line passes through its steps (dense output at the nodes)
    ref_line = fig.axes[0].lines[0]
    np.testing.assert_allclose(
        np.interp(data.reference.t, ref_line.get_xdata(), ref_line.get_ydata()),
        data.reference.z[:, 0] / 1e3,
        rtol=1e-4,
    )
    _close(fig)


def test_trajectory_figure_draws_stored_bands(study_path: Path, tmp_path: Path) -> None:
    banded = tmp_path / "banded.h5"
    shutil.copy(study_path, banded)  # a store (renamed) is its file and its iteration files
    shutil.copytree(iterations_dir(study_path), iterations_dir(banded))
    files = sorted(iterations_dir(banded).glob("*.h5"))
    assert files
    for file in files:  # each iteration file's root is the iteration's group
        with h5py.File(file, "a") as group:
            hm = group["z"][:, :2]  # a band on altitude and Mach only: k = 2
            group.create_dataset("band_lo", data=hm * 0.99)
            group.create_dataset("band_hi", data=hm * 1.01)
    data = load_report_data(banded)
    fig = trajectory_figure(data)
    n_curves = len(chosen_iterations(len(data.record.iterations)))
    assert [len(ax.collections) for ax in fig.axes] == [n_curves, n_curves, 0, 0, 0, 0]
    _close(fig)


def test_doe_figure_at_the_first_iteration(data: ReportData) -> None:
    first = data.record.iterations[0]
    fig = doe_figure(data, 0)
    assert len(fig.axes) == 2  # no infill point yet: no colour bar
    assert [(ax.get_xlabel(), ax.get_ylabel()) for ax in fig.axes] == [
        ("Mach [-]", "altitude [km]"),
        ("Mach [-]", "angle of attack [deg]"),
    ]
    n_initial = sum(r.iteration == 0 for r in data.record.doe)
    assert _legend_texts(fig) == [
        "prior corridor",
        "domain bounds",
        "reference",
        f"iteration 0 ({first.n_calls} calls)",
        f"initial DoE ({n_initial})",
        f"selected at iteration 0 ({len(first.selected_z)})",
    ]
    for ax in fig.axes:
        # the corridor's legend entry, the domain box, the reference, the trajectory;
        # the corridor (filled contour), the initial DoE, the selected points
        assert len(ax.lines) == 4 and len(ax.collections) == 3
        assert len(ax.collections[2].get_offsets()) == len(first.selected_z)
    domain = fig.axes[0].lines[1]
    assert (min(domain.get_xdata()), max(domain.get_xdata())) == (4.0, 10.0)
    assert (min(domain.get_ydata()), max(domain.get_ydata())) == (15.0, 40.0)
    _close(fig)


def test_doe_figure_at_the_last_iteration_colours_the_infill(data: ReportData) -> None:
    last = data.record.iterations[-1]
    fig = doe_figure(data, -1)
    assert len(fig.axes) == 3  # two planes and the colour bar
    assert fig.axes[2].get_ylabel() == "iteration that added the point"
    infill = [r for r in data.record.doe if 0 < r.iteration <= last.index and r.ok]
    assert f"infill points ({len(infill)})" in _legend_texts(fig)
    colours = fig.axes[0].collections[2].get_array()
    np.testing.assert_array_equal(colours, [r.iteration for r in infill])
    _close(fig)


def test_doe_figure_marks_failed_evaluations(data: ReportData) -> None:
    broken = copy.deepcopy(data)
    broken.record.doe[-1].y = None  # the last infill point failed
    fig = doe_figure(broken, -1)
    n_infill = sum(r.iteration > 0 and r.ok for r in broken.record.doe)
    legend = _legend_texts(fig)
    assert f"infill points ({n_infill})" in legend and "failed evaluations (1)" in legend
    failed = [c for c in fig.axes[0].collections if c.get_label().startswith("failed")]
    mach, altitude = broken.record.doe[-1].z[[1, 0]]
    np.testing.assert_allclose(failed[0].get_offsets()[0], [mach, altitude / 1e3])
    _close(fig)


def test_convergence_figure_shows_errors_calls_std_and_change(data: ReportData) -> None:
    its = data.record.iterations
    fig = convergence_figure(data)
    err_ax, calls_ax, std_ax, change_ax = fig.axes
    assert err_ax.get_yscale() == "log" and std_ax.get_yscale() == "log"
    assert err_ax.get_ylabel() == "mean relative error vs reference [%]"
    alt, mach = (line.get_ydata() for line in err_ax.lines)
    np.testing.assert_allclose(alt, [it.trajectory.attrs["alt_mean_pct"] for it in its])
    np.testing.assert_allclose(mach, [it.trajectory.attrs["mach_mean_pct"] for it in its])
    np.testing.assert_array_equal(calls_ax.lines[0].get_ydata(), [it.n_calls for it in its])
    assert [t.get_text() for t in std_ax.get_legend().get_texts()] == [
        "CD [-]",
        "CL [-]",
        "Cm [-]",
        "mdot_air [kg/s]",
    ]
    assert change_ax.lines[-1].get_label().startswith("tolerance")
    assert [ax.get_xlabel() for ax in fig.axes] == ["", "", "iteration", "iteration"]
    _close(fig)


def test_errors_are_recomputed_against_a_given_reference(
    study_path: Path, data: ReportData, tmp_path: Path
) -> None:
    again = load_report_data(study_path, reference=study_path)  # the store's own /reference
    np.testing.assert_allclose(again.errors, data.errors, rtol=1e-9)
    shifted = tmp_path / "shifted.h5"
    with h5py.File(shifted, "w") as f:
        g = f.create_group("reference")
        g["t"], g["z"] = data.reference.t, data.reference.z
        states = data.reference.states.copy()  # the altitude 1 % higher
        states[:, 0] = R_EARTH_M + 1.01 * (states[:, 0] - R_EARTH_M)
        g["states"] = states
    moved = load_report_data(study_path, reference=shifted)
    assert moved.reference_source == str(shifted)
    assert 0.9 < moved.errors[-1, 0] < 1.1  # altitude 1 % off: about 1 % error


def test_without_reference_errors_are_unknown(data: ReportData) -> None:
    from altraj.orchestrator.report.data import iteration_errors

    bare = copy.deepcopy(data.record)
    for it in bare.iterations:
        it.trajectory.attrs.pop("alt_mean_pct")
    assert np.isnan(iteration_errors(bare, None, recompute=False)).all()
    blind = copy.deepcopy(data)
    blind.reference, blind.errors = None, np.full_like(data.errors, np.nan)
    fig = convergence_figure(blind)
    assert "no reference: errors unknown" in [t.get_text() for t in fig.axes[0].texts]
    _close(fig)
    fig = trajectory_figure(blind)
    assert "reference" not in _legend_texts(fig)
    _close(fig)


def test_a_single_iteration_study_has_no_first_doe_or_convergence(data: ReportData) -> None:
    single = copy.deepcopy(data)
    single.record.iterations = single.record.iterations[:1]
    assert list(figure_builders(single)) == ["trajectory.png", "doe_final.png"]


def test_robustness_figure_has_median_and_band_per_strategy(robustness_file: Path) -> None:
    from altraj.orchestrator.report.data import load_robustness

    fig = robustness_figure(load_robustness(robustness_file))
    assert len(fig.axes) == 2
    for ax, name in zip(fig.axes, ("altitude", "Mach"), strict=True):
        assert ax.get_yscale() == "log"
        assert ax.get_xlabel() == "exact calls"
        assert ax.get_ylabel() == f"mean relative error of {name} [%]"
        assert len(ax.lines) == 3 and len(ax.collections) == 3
        assert [t.get_text() for t in ax.get_legend().get_texts()] == [
            "GP infill",
            "Random infill",
            "No infill",
        ]
    np.testing.assert_allclose(fig.axes[0].lines[1].get_ydata(), [3.0, 0.3, 0.03, 0.003])
    assert "177 RHS evaluations" in fig.get_suptitle()
    _close(fig)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("missing", "no such study store"),
        ("not_a_store", "cannot open as an altraj study store"),
        ("no_iterations", "the study has no iterations yet"),
        ("bad_robustness", "'alt_median' has 1 values, 'calls' has 2"),
        ("robustness_not_json", "not a JSON file"),
        ("bad_reference", "cannot read the reference"),
    ],
)
def test_bad_input_is_one_line(
    case: str, message: str, study_path: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = tmp_path / "notes.txt"
    text.write_text("not HDF5")
    empty = tmp_path / "empty.h5"
    write_snapshot(empty, StudyRecord(study="s", strategy="gp", seed=0, config_json="{}"))
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"strategies": {"gp": {"calls": [1, 2], "alt_median": [1]}}}))
    argv = {
        "missing": [str(tmp_path / "absent.h5")],
        "not_a_store": [str(text)],
        "no_iterations": [str(empty)],
        "bad_robustness": [str(study_path), "--robustness", str(bad)],
        "robustness_not_json": [str(study_path), "--robustness", str(empty)],
        "bad_reference": [str(study_path), "--reference", str(text)],
    }[case]
    assert main(["report", *argv, "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("altraj report: error: ")
    assert message in err
    assert not (tmp_path / "out").exists()


def test_plot_reference_and_plot_study_still_write_pngs(data: ReportData, tmp_path: Path) -> None:
    plot_reference(data.reference, tmp_path / "reference.png")
    plot_study(data.reference, data.record.iterations[-1].trajectory, tmp_path / "s.png", "t")
    for name in ("reference.png", "s.png"):
        assert (tmp_path / name).read_bytes()[:8] == PNG_SIGNATURE


def test_error_calls_figure_marks_the_reference_and_the_floor(data: ReportData) -> None:
    from altraj.orchestrator.report.figures import error_calls_figure

    assert data.floor is not None and all(f > 0 for f in data.floor)
    fig = error_calls_figure(data)
    (ax,) = fig.axes
    assert ax.get_xscale() == ax.get_yscale() == "log"
    calls = [it.n_calls for it in data.record.iterations]
    np.testing.assert_array_equal(ax.lines[0].get_xdata(), calls)
    np.testing.assert_allclose(ax.lines[0].get_ydata(), data.errors[:, 0])
    labels = [line.get_label() for line in ax.lines]
    attrs = data.reference.attrs
    direct = attrs.get("production_exact_calls") or attrs["exact_calls"]
    assert f"direct integration: {direct} calls" in labels
    assert any(label.startswith("metric floor, altitude") for label in labels)
    _close(fig)


def test_page_shows_provenance_and_config(study_path: Path, tmp_path: Path) -> None:
    import tomllib

    from altraj.orchestrator.config import parse_config
    from altraj.orchestrator.report import build_report

    build_report(study_path, out=tmp_path / "r")
    page = (tmp_path / "r" / "index.html").read_text()
    record = load_report_data(study_path).record
    assert record.provenance["numpy"] in page and "eclipse-zenoh" in page
    assert record.provenance["config_hash"] in page
    markdown = (tmp_path / "r" / "index.md").read_text()
    toml = markdown.split("```toml\n")[1].split("```")[0]
    assert parse_config(tomllib.loads(toml)) == parse_config(json.loads(record.config_json))
