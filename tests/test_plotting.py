"""Figures: each vehicle keeps its colour in every panel."""

from __future__ import annotations

import dataclasses
import math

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
    assert len({c for c, _, _ in fixed}) == len(fixed) and len({str(d) for _, d, _ in fixed}) == len(fixed)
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
    # eight cars: dashes and markers differ from car to car in every panel of the overview (two
    # dash-dot patterns alone, "-." and (5, 1, 1, 1), look alike in print: the markers tell)
    fig = plot_overview(cacc_mpc.simulate(scenarios.paper_oscillation(20.0, "ctg", duration_s=2.0)))
    assert_told_apart_in_grayscale(fig, at_least=8)
    followers = [line.get_marker() for line in fig.axes[0].get_lines()[1:]]
    assert len(set(followers)) == len(followers) == 7 and "None" not in followers


# --------------------------------------------------------------------------- grayscale

from matplotlib.lines import Line2D  # noqa: E402

from cacc_mpc.reports import detailed_plant, main_job  # noqa: E402
from cacc_mpc.studies import builtin  # noqa: E402


def _gray_key(line):
    """What a line keeps in a grayscale print: its dash pattern and its marker (not its colour)."""
    _offset, dashes = line._unscaled_dash_pattern  # the pattern whatever the line width
    return (tuple(dashes) if dashes else None, line.get_marker() or "None")


def _scopes(fig):
    """Groups of (label, line) a reader compares: each axes' lines with its legend, and each
    figure legend (whose entries stand for lines in several panels)."""
    scopes = []
    for ax in fig.axes:
        lines = [(line.get_label(), line) for line in ax.get_lines() if not line.get_label().startswith("_")]
        scopes.append(lines + (_legend_lines(ax.get_legend()) if ax.get_legend() else []))
    return scopes + [_legend_lines(legend) for legend in fig.legends]


def _legend_lines(legend):
    texts = [t.get_text() for t in legend.get_texts()]
    return [(t, h) for t, h in zip(texts, legend.legend_handles, strict=True) if isinstance(h, Line2D)]


def assert_told_apart_in_grayscale(fig, at_least=2):
    """Lines of different labels differ in (dash pattern, marker) — not only in colour — in
    every panel and legend, and a label keeps its pair in every panel of the figure."""
    keys = {}
    for scope in _scopes(fig):
        for label, line in scope:
            keys.setdefault(label, set()).add(_gray_key(line))
    assert len(keys) >= at_least, sorted(keys)
    for label, seen in keys.items():
        assert len(seen) == 1, (label, seen)
    for scope in _scopes(fig):
        owners = {}
        for label in dict(scope):
            owners.setdefault(next(iter(keys[label])), []).append(label)
        clashes = {key: labels for key, labels in owners.items() if len(labels) > 1}
        assert not clashes, clashes


def test_every_controller_has_its_own_line_style_and_marker():
    styles = {k: v for k, v in plotting.CONTROLLER_STYLES.items() if k != plotting.LEADER_LABEL}
    assert len({(str(dash), marker) for _, dash, marker in styles.values()}) == len(styles)
    assert len({marker for _, _, marker in styles.values()}) == len(styles)
    assert all(marker for _, _, marker in styles.values())
    # a controller draws by its registered name at any h; unknown names are stable
    assert plotting.controller_style("ploeg") == plotting.controller_style("ploeg", 1.4)
    assert plotting.controller_style("my law h=0.9 s") == plotting.controller_style("my law h=0.9 s")
    # two unknown labels whose CRC-32 styles clash still get different markers in one axes
    x = np.linspace(0.0, 1.0, 50)
    _fig, ax = plt.subplots()
    lines = plotting.draw_curves(ax, [(f"law {k}", x, x * k) for k in range(1, 40)], "m")
    assert len({_gray_key(line) for line in lines}) == len(lines) == 39


@pytest.fixture(scope="module")
def short_main_job():
    return main_job.run_main_job(workers=1, duration_s=6.0)


@pytest.mark.parametrize(
    "make",
    [
        lambda job: main_job.braking_figure(job.runs, "braking_mu0.8"),
        lambda job: main_job.oscillation_figure(job.runs, "oscillation_T20"),
        lambda job: main_job.pedal_figure(job.detailed),
        lambda job: main_job.tfc_figure(job.runs),
        lambda job: main_job.string_figure(job.runs),
        lambda job: main_job.range_plane_figure(job.runs),
        lambda job: main_job.solve_time_figure([*job.runs, dataclasses.replace(job.runs[-1], run="again")]),
    ],
    ids=["braking", "oscillation", "pedals", "tfc", "along_string", "range_plane", "solve_time"],
)
def test_main_job_figures_tell_the_controllers_apart_in_grayscale(short_main_job, make):
    assert_told_apart_in_grayscale(make(short_main_job))


def test_study_figures_tell_the_controllers_apart_in_grayscale():
    summary = pd.DataFrame(
        {"controller": ["cacc", "cacc", "ploeg", "ploeg", "mpc", "mpc"], "latency_s": [0.02, 0.1] * 3,
         "min_stable_time_gap_s": [0.9, np.inf, 0.4, 0.6, 0.3, 0.5]}
    )  # fmt: skip
    analytic = pd.DataFrame(
        {"controller": ["cacc", "cacc", "ploeg", "ploeg", "mpc", "mpc"], "delay_s": [0.02, 0.1] * 3,
         "analytic_min_time_gap_s": [1.0, 1.0, 0.2, 0.45, 0.1, 0.3]}
    )  # fmt: skip
    fig = builtin._stability_figure(summary, analytic, [0.2, 1.6], ("l2",), 20.0, False)
    assert_told_apart_in_grayscale(fig, at_least=6)
    # the markers at the top (no grid value passes) are the controller's own, open
    unlabelled = [line for line in fig.axes[0].get_lines() if line.get_label().startswith("_")]
    (top,) = [line for line in unlabelled if line.get_ydata()[0] == 1.6]
    assert top.get_marker() == plotting.controller_style("cacc")["marker"] and top.get_markerfacecolor() == "none"
    trade = pd.DataFrame(
        {"controller": ["acc", "acc", "ploeg", "ploeg"], "time_gap_s": [0.6, 1.1] * 2,
         "max_ttc_inv_1ps": [0.2, 0.1, 0.3, 0.2], "rms_accel_mps2": [0.3, 0.2, 0.2, 0.1],
         "tfc_vph": [2500.0, 2000.0] * 2, "collided_braking": 0.0, "collided_oscillation": 0.0}
    )  # fmt: skip
    fig = builtin._tradeoff_figure(trade, 0.8, 20.0)
    assert_told_apart_in_grayscale(fig)
    markers = [c.get_paths()[0] for c in fig.axes[0].collections]
    assert len(markers) == 2 and not np.array_equal(markers[0].vertices, markers[1].vertices)


def test_detailed_plant_figures_tell_their_lines_apart_in_grayscale(tmp_path, monkeypatch):
    saved = []
    monkeypatch.setattr(plt.Figure, "savefig", lambda fig, *a, **k: saved.append(fig))  # closed, still whole
    detailed_plant.traction_figure([(1, 10.0, 6000.0)], tmp_path)
    response = detailed_plant.step_response(detailed_plant.CFG, step_mps2=1.0)
    fit = detailed_plant.identify_lag(response.time_s, response.accel_cmd_mps2, response.accel_mps2)
    dead = detailed_plant.identify_lag(response.time_s, response.accel_cmd_mps2, response.accel_mps2,
                                       fit_dead_time=True)  # fmt: skip
    detailed_plant.step_figure(response, fit, dead, tmp_path)
    assert len(saved) == 2
    for fig in saved:
        assert_told_apart_in_grayscale(fig)


def test_plot_table_draws_one_line_per_controller_in_its_style_and_averages_the_seeds():
    # two seeds per point: the line is their mean, worked out by hand
    table = pd.DataFrame(
        {"controller": ["acc"] * 4 + ["ploeg"] * 4, "mu": [0.5, 0.5, 0.8, 0.8] * 2, "seed": [0, 1] * 4,
         "min_gap_m": [4.0, 6.0, 8.0, 10.0, 1.0, 3.0, 2.0, 2.0]}
    )  # fmt: skip
    _fig, ax = plt.subplots()
    assert plotting.plot_table(table, "mu", "min_gap_m", ax) is ax
    lines = {line.get_label(): line for line in ax.get_lines()}
    assert list(lines) == ["acc", "ploeg"]
    assert lines["acc"].get_ydata().tolist() == [5.0, 9.0] and lines["ploeg"].get_ydata().tolist() == [2.0, 2.0]
    assert lines["ploeg"].get_marker() == plotting.controller_style("ploeg")["marker"]
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("mu [–]", "smallest gap [m]")
    assert_told_apart_in_grayscale(ax.figure)
    with pytest.raises(cacc_mpc.errors.ConfigError, match="no column 'max_gap_m'"):
        plotting.plot_table(table, "mu", "max_gap_m")


def test_the_braking_study_labels_its_axes_with_units():
    result = builtin.braking_vs_mu_and_h(mus=(0.5, 0.8), time_gaps_s=(1.1,), controllers=("acc",), duration_s=2.0,
                                         executor="serial", progress=False)  # fmt: skip
    for ax in result.figure.axes[:2]:
        assert (ax.get_xlabel(), ax.get_ylabel()) == ("time gap h [s]", "road friction μ [–]")


# --------------------------------------------------------------------------- what a label says

from cacc_mpc import metrics  # noqa: E402
from cacc_mpc.channel import ChannelConfig  # noqa: E402
from cacc_mpc.studies import plots as study_plots_module  # noqa: E402


@pytest.fixture(scope="module")
def steady_ctg():
    # CTG h = 1 s, d0 = 2 m, 4 cars in steady following at 80 km/h (the oscillation starts at 130 s)
    return cacc_mpc.simulate(scenarios.paper_oscillation(40.0, "ctg", 1.0, n_vehicles=4, duration_s=60.0))


def test_effective_time_gap_of_a_steady_ctg_run_is_h_plus_d0_over_v(steady_ctg):
    # steady spacing d0 + h·v: gap/v = h + d0/v = 1 s + 2 m/(80/3.6 m/s) = 1.09 s exactly
    v = 80.0 / 3.6
    assert steady_ctg.standstill_gap_m[1:].tolist() == [2.0, 2.0, 2.0]
    assert metrics.effective_time_gap_s(steady_ctg) == pytest.approx(1.0 + 2.0 / v, abs=1e-6)
    assert metrics.effective_time_gaps_s(steady_ctg)[1:] == pytest.approx([1.09] * 3, abs=1e-6)
    assert np.isnan(metrics.effective_time_gaps_s(steady_ctg)[0])  # the leader follows no one
    assert metrics.kept_time_gap_s(steady_ctg) == pytest.approx(1.0, abs=1e-6)  # d0/v taken out
    # the label names both: the nominal h and the measured gap
    assert plotting.controller_label("ctg", 1.0, effective_time_gap_s=1.09) == "ctg h=1 s (eff. 1.09 s)"
    assert plotting.controller_label("ctg", 1.0) == "ctg h=1 s"
    assert plotting.result_label("ctg", 1.0, steady_ctg) == "ctg h=1 s (eff. 1.09 s)"
    # a window with no steady following at speed: no number
    crawl = dataclasses.replace(steady_ctg, speed_mps=np.full_like(steady_ctg.speed_mps, 3.0))
    assert np.isnan(metrics.effective_time_gap_s(crawl))
    assert plotting.controller_label("ctg", 1.0, effective_time_gap_s=math.nan) == "ctg h=1 s"


def test_the_mpc_label_carries_the_larger_gap_it_keeps():
    # the MPC plans on its safety policy: at h = 0.6 s it keeps more than 0.6 s + d0/v = 0.69 s
    result = cacc_mpc.simulate(scenarios.paper_oscillation(40.0, "mpc", 0.6, n_vehicles=3, duration_s=30.0))
    measured = metrics.effective_time_gap_s(result)
    assert measured > 0.6 + 2.0 / (80 / 3.6) + 0.1
    assert plotting.result_label("mpc", 0.6, result) == f"mpc h=0.6 s (eff. {measured:.2f} s)"
    # the run overview's title says μ, the law with both gaps and the seed
    assert plotting.run_settings_text(result) == f"μ = 0.8; mpc h=0.6 s (eff. {measured:.2f} s); seed 0"


def test_loss_label_names_the_loss_model():
    assert plotting.loss_label(ChannelConfig(loss_probability=0.3)) == (
        "30 % loss (delay model: late by 0.1 s, never dropped)"
    )
    assert plotting.loss_label(ChannelConfig(loss_probability=0.3, loss_delay_s=0.2)).endswith(
        "late by 0.2 s, never dropped)"
    )
    assert plotting.loss_label(ChannelConfig(loss_probability=0.3, loss_model="bernoulli")) == (
        "30 % loss (bernoulli model: dropped, each message independently)"
    )
    ge = ChannelConfig(loss_probability=0.1, loss_model="gilbert_elliott", burst_mean_length=3.0)
    assert plotting.loss_label(ge) == "10 % loss (gilbert_elliott model: dropped in bursts of 3 messages on average)"
    assert plotting.loss_label(ChannelConfig(loss_model="none")) == "no loss"
    assert plotting.loss_label(ChannelConfig(enabled=False)) == "no V2V"
    with pytest.raises(cacc_mpc.errors.ConfigTypeError, match="loss_label"):
        plotting.loss_label("delay")


def test_styles_follow_the_registered_name_not_the_label_text():
    known = {plotting.controller_style(name)["color"] for name in plotting.NAME_STYLES}
    # a label is not parsed: "cacc h=1.0 s" as a name is unknown, in a colour no known law has
    assert plotting.controller_style("cacc h=1.0 s")["color"] not in known
    # the CACC at any h keeps the CACC's style; the MPC at 1 s keeps the MPC's marker
    assert plotting.controller_style("cacc", 1.0) == plotting.controller_style("cacc", 0.6)
    assert plotting.controller_style("cacc", 1.0)["color"] != plotting.controller_style("ctg")["color"]
    assert plotting.controller_style("mpc", 1.0)["marker"] == plotting.controller_style("mpc")["marker"] == "P"
    assert plotting.controller_style("mpc", 1.0)["marker"] != plotting.controller_style("cacc")["marker"]
    # the paper's ACC at its two gaps: two styles
    assert plotting.controller_style("acc", 0.6) != plotting.controller_style("acc", 1.1)
    # a run is drawn in its controller's style whatever its label says
    cacc = cacc_mpc.simulate(scenarios.paper_braking(0.8, "cacc", 1.0, duration_s=2.0))
    ax = plotting.plot_compare({"cacc h=1.0 s": cacc}, "gap_m", 2)
    assert mcolors.to_hex(ax.get_lines()[0].get_color()) == plotting.controller_style("cacc")["color"]
    # the cars' colours are none of the controllers'
    assert not {mcolors.to_hex(vehicle_color(i)) for i in range(12)} & {mcolors.to_hex(c) for c in known}


def test_plot_table_draws_a_students_t_interval_over_the_seeds_and_a_legend():
    # two seeds 4 and 6: mean 5, s = √2, half-width t(0.975, 1)·s/√2 = 12.706 (Student's t, 1 dof)
    table = pd.DataFrame({"controller": ["acc"] * 4, "mu": [0.5, 0.5, 0.8, 0.8], "seed": [0, 1] * 2,
                          "min_gap_m": [4.0, 6.0, 8.0, 8.0]})  # fmt: skip
    _fig, ax = plt.subplots()
    plotting.plot_table(table, "mu", "min_gap_m", ax)
    assert ax.get_lines()[0].get_ydata().tolist() == [5.0, 8.0]
    (band,) = ax.collections
    ys = band.get_paths()[0].vertices[:, 1]
    assert ys.max() == pytest.approx(5.0 + 12.7062, abs=1e-3)  # the second point (8, 8) has no spread
    assert ys.min() == pytest.approx(5.0 - 12.7062, abs=1e-3)
    assert plotting.mean_interval(np.array([4.0, 6.0])) == pytest.approx((5.0, 12.7062), abs=1e-4)
    assert plotting.mean_interval(np.array([3.0])) == (3.0, 0.0)
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["acc"]
    assert legend.get_title().get_text() == "mean ± 95 % interval (Student t), n ≤ 2"


def test_space_time_diagram_draws_each_position_while_the_car_is_in_the_lane():
    result = cacc_mpc.simulate(scenarios.merge(duration_s=20.0))
    entry = result.metadata["in_lane_s"][-1][0]  # the merging car enters the lane at 10 s
    assert entry == 10.0
    ax = plotting.plot_space_time(result)
    lines = ax.collections[: result.n_vehicles]
    for i, lines_i in enumerate(lines):
        segments = np.asarray(lines_i.get_segments())
        starts = segments[:, 0, :]
        inside = result.time_s[:-1] >= (entry if i == result.n_vehicles - 1 else 0.0) - 1e-9
        assert starts[:, 0] == pytest.approx(result.time_s[:-1][inside])
        assert starts[:, 1] == pytest.approx(result.position_m[i, :-1][inside])
        speed = lines_i.get_array()  # coloured by the mean speed of each segment, km/h
        k = int(np.flatnonzero(inside)[0])
        assert speed[0] == pytest.approx(1.8 * (result.speed_mps[i, k] + result.speed_mps[i, k + 1]))
    assert ax.figure.axes[-1].get_ylabel() == "speed [km/h]"


def test_mpc_plan_plot_draws_the_recorded_plans():
    scenario = scenarios.paper_braking(0.8, "mpc", duration_s=3.0)
    result = cacc_mpc.simulate(scenario, record_plans=True)
    plans = result.plans[2]
    assert [p.start_time_s for p in plans[:3]] == pytest.approx([0.0, 0.1, 0.2])  # one per 0.1 s sample
    ax = plotting.plot_mpc_plan(result, 2, [1.0, 2.05])
    drawn = [line for line in ax.get_lines() if line.get_label().startswith("plan made at")]
    assert [line.get_label().split(" s ")[0] for line in drawn] == ["plan made at 1", "plan made at 2"]
    at_2 = next(p for p in plans if p.start_time_s == pytest.approx(2.0))  # the latest plan before 2.05 s
    assert drawn[1].get_ydata().tolist() == list(at_2.accel_mps2)
    assert drawn[1].get_xdata() == pytest.approx(2.0 + 0.1 * np.arange(len(at_2.accel_mps2)))
    assert plotting.plot_mpc_plan(result, 2, [1.0]).get_ylabel() == "acceleration [m/s²]"
    with pytest.raises(cacc_mpc.errors.ConfigError, match="record_plans=True"):
        plotting.plot_mpc_plan(cacc_mpc.simulate(scenario), 2, [1.0])
    with pytest.raises(cacc_mpc.errors.ConfigError, match="times_s must lie"):
        plotting.plot_mpc_plan(result, 2, [9.0])
    assert not cacc_mpc.simulate(scenario).plans  # off by default


def test_string_gain_heatmaps_diverge_about_one_and_say_collision_only_when_drawn():
    table = pd.DataFrame({"mu": [0.5, 0.5, 0.8, 0.8], "h": [0.6, 1.1, 0.6, 1.1],
                          "string_gain_l2_max": [0.8, 0.95, 1.2, 1.0], "status": ["ok"] * 4})  # fmt: skip
    ax = study_plots_module.heatmap(table, "h", "mu", "string_gain_l2_max")
    norm = ax.images[0].norm
    assert isinstance(norm, mcolors.TwoSlopeNorm) and norm.vcenter == 1.0
    assert (norm.vmin, norm.vmax) == (0.8, 1.2)
    assert ax.get_title() == "string_gain_l2_max, mean over seeds"
    hit = table.assign(status=["ok", "ok", "collision", "ok"])
    assert study_plots_module.heatmap(hit, "h", "mu", "string_gain_l2_max").get_title().endswith("(× collision)")
    # other metrics keep the sequential map
    other = table.rename(columns={"string_gain_l2_max": "min_gap_m"})
    assert not isinstance(
        study_plots_module.heatmap(other, "h", "mu", "min_gap_m").images[0].norm, mcolors.TwoSlopeNorm
    )


def test_point_labels_are_placed_without_overlap():
    _fig, ax = plt.subplots()
    ax.scatter([0.0, 0.0, 0.01], [1.0, 1.0, 1.0])
    notes = builtin.place_labels(ax, [("0.4", 0.0, 1.0), ("0.6", 0.0, 1.0), ("0.8", 0.01, 1.0)])
    renderer = ax.figure.canvas.get_renderer()
    boxes = [n.get_window_extent(renderer) for n in notes]
    assert len(boxes) == 3
    assert not any(a.overlaps(b) for k, a in enumerate(boxes) for b in boxes[k + 1 :])


def test_main_job_labels_and_capacity_curves_use_the_measured_gap(short_main_job):
    osc = [r for r in short_main_job.runs if r.run == "oscillation_T40"]
    mpc = next(r for r in osc if r.controller == "mpc")
    measured = metrics.effective_time_gap_s(mpc.result)
    assert main_job.label(mpc) == f"mpc h=0.6 s (eff. {measured:.2f} s)"
    # the capacity figure places the MPC at the h it kept, the median over its runs
    kept = [metrics.kept_time_gap_s(r.result) for r in short_main_job.runs if r.controller == "mpc"]
    value = float(np.median([k for k in kept if np.isfinite(k)]))
    # behind declaring predecessors the connected credit lets it keep its nominal h (without the
    # credit it kept 0.87–0.96 s)
    assert value == pytest.approx(0.6, abs=0.05)
    ax = main_job.tfc_figure(short_main_job.runs).axes[0]
    # (at 0.60 s its curve coincides with the 0.6 s laws': one line labelled "A ≈ B ≈ …")
    line = next(line for line in ax.get_lines() if f"mpc h=0.6 s: keeps {value:.2f} s" in line.get_label())
    speed_kmh = line.get_xdata()[100]
    v = speed_kmh / 3.6
    assert line.get_ydata()[100] == pytest.approx(3600 * v / (2.0 + value * v + 4.1), rel=1e-3)
    # the metrics table has the measured gap beside the nominal one
    table = main_job.metrics_table(osc)
    assert table.columns.tolist()[2:4] == ["time_gap_s", "effective_time_gap_s"]
    assert table.set_index("controller").loc["mpc", "effective_time_gap_s"] == pytest.approx(measured)


def test_step_times_plot_names_what_the_clock_and_the_load():
    _fig, ax = plt.subplots()
    plotting.plot_step_times({"run": np.array([1e-3, 2e-3, np.nan, 0.0, 4e-3])}, ax, clock="thread CPU time",
                             what="QP time", load="load average 1.00")  # fmt: skip
    line = ax.get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), [1.0, 2.0, 4.0])  # ms; NaN and 0 are no step
    np.testing.assert_allclose(line.get_ydata(), [1 / 3, 2 / 3, 1.0])
    assert ax.get_xlabel() == "per-step QP time [ms], thread CPU time; load average 1.00"


def test_solve_time_figure_shows_cpu_time_with_clock_and_load(short_main_job):
    fig = main_job.solve_time_figure(short_main_job.runs)
    ax = fig.axes[0]
    assert "thread CPU time" in ax.get_title() and "load average" in ax.get_xlabel()
    # one point per QP step of every MPC follower: the steps with a recorded solve time
    for run, line in zip([r for r in short_main_job.runs if r.controller == "mpc"], ax.get_lines(), strict=False):
        assert len(line.get_xdata()) == np.isfinite(run.result.solve_time_s[1:]).sum(), run.run
    wall = main_job.solve_time_figure(short_main_job.runs, cpu=False).axes[0]
    assert "wall clock" in wall.get_xlabel() and "wall-clock" in wall.get_title()
