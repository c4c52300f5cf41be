"""Figures: each vehicle keeps its colour in every panel."""

from __future__ import annotations

import matplotlib.colors as mcolors
import matplotlib.pyplot as plt

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.plotting import plot_overview, plot_signal, vehicle_color


def test_overview_draws_each_gap_in_its_own_vehicles_colour():
    # 3 cars: speed and acceleration have a line for cars 0, 1, 2; the gap only for cars 1
    # and 2 (the leader has nothing ahead). Car 1's gap must be car 1's colour, not the
    # leader's, and car 2's colour must be there.
    result = cacc_mpc.simulate(scenarios.paper_braking(0.8, "ctg", duration_s=5.0))
    fig = plot_overview(result)
    speed_ax, _, gap_ax = fig.axes
    speed_colours = [mcolors.to_hex(line.get_color()) for line in speed_ax.get_lines()]
    gap_colours = [mcolors.to_hex(line.get_color()) for line in gap_ax.get_lines()]
    assert speed_colours == [mcolors.to_hex(vehicle_color(i)) for i in (0, 1, 2)]
    assert gap_colours == speed_colours[1:]
    plt.close(fig)


def test_plot_signal_reads_controller_diagnostics():
    result = cacc_mpc.simulate(scenarios.paper_braking(0.8, "cacc", duration_s=5.0))
    ax = plot_signal(result, "ttc_inv_lead_1ps")
    # only the Ego (car 2) has a vehicle two ahead
    assert [line.get_label() for line in ax.get_lines()] == ["2: cacc"]
    assert mcolors.to_hex(ax.get_lines()[0].get_color()) == mcolors.to_hex(vehicle_color(2))
    plt.close(ax.figure)


# --------------------------------------------------------------------------- labelled results

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from cacc_mpc import plotting  # noqa: E402
from cacc_mpc.studies import plots as study_plots  # noqa: E402


@pytest.fixture(scope="module")
def short_runs():
    # the ACC at two time gaps in 5 s of steady following: their gaps differ (d0 + h·v)
    acc = cacc_mpc.simulate(scenarios.stop_and_go("acc", 1.1, duration_s=5.0))
    acc06 = cacc_mpc.simulate(scenarios.stop_and_go("acc", 0.6, duration_s=5.0))
    return acc, acc06


@pytest.fixture(autouse=True)
def no_show(monkeypatch):
    def fail(*args, **kwargs):
        raise AssertionError("plt.show() called")

    monkeypatch.setattr(plt, "show", fail)
    yield
    plt.close("all")


def _line_labels(ax):
    return [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")]


def test_plot_compare_returns_the_axes_it_was_given_with_units(short_runs):
    acc, acc06 = short_runs
    _fig, ax = plt.subplots()
    out = plotting.plot_compare({"acc h=1.1 s": acc, "acc h=0.6 s": acc06}, "accel_mps2", 2, ax, leader=True)
    assert out is ax
    assert ax.get_xlabel() == "time [s]"
    assert ax.get_ylabel() == "acceleration [m/s²]"
    assert _line_labels(ax) == ["leader", "acc h=1.1 s", "acc h=0.6 s"]
    # without an ax it makes one; speeds × 3.6 are labelled km/h; spacing error and pedals carry units
    assert plotting.plot_compare([("acc h=1.1 s", acc)], "speed_mps", scale=3.6).get_ylabel() == "speed [km/h]"
    assert plotting.signal_label("spacing_error_m").endswith("[m]")
    assert plotting.signal_label("gas_pedal").endswith("[–]")
    assert plotting.signal_label("some_new_signal_mps2") == "some_new_signal_mps2 [m/s²]"


def test_every_labelled_plot_has_units_on_both_axes(short_runs):
    acc, acc06 = short_runs
    results = {"acc h=1.1 s": acc, "acc h=0.6 s": acc06}
    axes = [
        plotting.plot_compare(results, "spacing_error_m", 1),
        plotting.plot_along_string(results),
        plotting.plot_range_plane(results, 1),
        plotting.plot_tfc({"h = 0.6 s": 0.6, "h = 1.1 s": 1.1}),
    ]
    for ax in axes:
        for text in (ax.get_xlabel(), ax.get_ylabel()):
            assert "[" in text and text.endswith("]"), text


def test_same_controller_same_colour_across_two_figures_and_styles_differ(short_runs):
    acc, acc06 = short_runs
    one = plotting.plot_compare({"acc h=1.1 s": acc, "acc h=0.6 s": acc06}, "gap_m", 1)
    two = plotting.plot_along_string([("acc h=0.6 s", acc06), ("acc h=1.1 s", acc)], column="min_gap_m")
    colour = {fig: {line.get_label(): mcolors.to_hex(line.get_color()) for line in ax.get_lines()}
              for fig, ax in (("one", one), ("two", two))}  # fmt: skip
    assert colour["one"]["acc h=1.1 s"] == colour["two"]["acc h=1.1 s"]
    assert colour["one"]["acc h=0.6 s"] == colour["two"]["acc h=0.6 s"]
    assert colour["one"]["acc h=1.1 s"] != colour["one"]["acc h=0.6 s"]
    styles = [line.get_linestyle() for line in one.get_lines()]
    assert len(set(styles)) == len(styles)  # told apart in grayscale too
    # every fixed style is unique in colour and in dash pattern (the leader is black and
    # thicker); unknown labels are stable
    fixed = [v for k, v in plotting.CONTROLLER_STYLES.items() if k != plotting.LEADER_LABEL]
    assert len({c for c, _ in fixed}) == len(fixed) and len({str(d) for _, d in fixed}) == len(fixed)
    assert plotting.controller_style("my law h=0.9 s") == plotting.controller_style("my law h=0.9 s")


def test_identical_curves_are_drawn_once_and_named_together(short_runs):
    acc, acc06 = short_runs
    ax = plotting.plot_compare({"acc h=1.1 s": acc, "acc again": acc, "acc h=0.6 s": acc06}, "gap_m", 2)
    assert _line_labels(ax) == ["acc h=1.1 s = acc again", "acc h=0.6 s"]
    # nearly equal: within 1 % of the plotted range, one line and the largest difference named
    x = np.linspace(0.0, 1.0, 11)
    _fig, ax2 = plt.subplots()
    plotting.draw_curves(ax2, [("a", x, x), ("b", x, x + 0.004), ("c", x, 1 - x)], "m")
    assert _line_labels(ax2) == ["a ≈ b (differ ≤ 0.004 m)", "c"]


def test_labelled_results_are_checked(short_runs):
    with pytest.raises(cacc_mpc.errors.ConfigError, match="labels"):
        plotting.plot_compare([("acc", "not a result")], "gap_m")
    with pytest.raises(cacc_mpc.errors.ConfigError, match="vehicle must be in"):
        plotting.plot_compare({"acc": short_runs[0]}, "gap_m", 5)


def test_heatmaps_of_one_metric_share_the_colour_scale_of_their_figure():
    # two panels of one figure: values 0..1 and 10..11; each panel alone would span its own
    # range, shared they both span 0..11 (the text of a cell follows the shared scale)
    def table(offset):
        return pd.DataFrame(
            {"mu": [0.5, 0.5, 0.8, 0.8], "h": [0.6, 1.1, 0.6, 1.1], "min_gap_m": np.array([0, 0.5, 0.7, 1.0]) + offset}
        )

    _fig, axes = plt.subplots(1, 2)
    study_plots.heatmap(table(0.0), "h", "mu", "min_gap_m", ax=axes[0])
    study_plots.heatmap(table(10.0), "h", "mu", "min_gap_m", ax=axes[1])
    assert axes[0].images[0].get_clim() == (0.0, 11.0)
    assert axes[1].images[0].get_clim() == (0.0, 11.0)
    # the first panel's 1.0 cell is dark on the shared scale (white text), not the brightest
    text = next(t for t in axes[0].texts if t.get_text() == "1")
    assert mcolors.to_hex(text.get_color()) == "#ffffff"
    # fixed limits are kept
    ax = study_plots.heatmap(table(0.0), "h", "mu", "min_gap_m", vmin=-1.0, vmax=2.0)
    assert ax.images[0].get_clim() == (-1.0, 2.0)


def test_plot_signal_tells_the_cars_apart_in_grayscale_and_labels_units():
    result = cacc_mpc.simulate(scenarios.paper_braking(0.8, "ctg", duration_s=2.0))
    ax = plot_signal(result, "speed_mps", scale=3.6)
    styles = [str(line.get_linestyle()) for line in ax.get_lines()]
    assert len(set(styles)) == len(styles) == 3
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("time [s]", "speed [km/h]")
