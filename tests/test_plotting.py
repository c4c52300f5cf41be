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
