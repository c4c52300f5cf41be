"""Plots of a :class:`~cacc_mpc.result.Result`. Each function takes the result and an optional
``ax`` and returns the axes; none calls ``plt.show()``."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .constants import KMH_PER_MPS
from .result import Result

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.figure().add_subplot()


def vehicle_color(vehicle: int) -> str:
    """The colour of ``vehicle`` in every plot of this module (matplotlib's cycle, C0 the leader)."""
    return f"C{vehicle % 10}"


def plot_signal(result: Result, signal: str, ax: Axes | None = None, scale: float = 1.0, ylabel: str = "") -> Axes:
    """One line per vehicle of ``result[signal]`` × ``scale`` over time, in :func:`vehicle_color`.

    ``signal`` is any name ``result[...]`` accepts, the controllers' diagnostics included
    (e.g. ``"ttc_inv_lead_1ps"`` of the CACC). Vehicles without a finite value are skipped;
    a vehicle keeps its colour whichever are skipped (the leader has no gap, so the gap plot
    has no line in the leader's colour).
    """
    ax = _axes(ax)
    values = result[signal]
    for i in range(result.n_vehicles):
        if np.isfinite(values[i]).any():
            label = "leader" if i == 0 else f"{i}: {result.controller_names[i]}"
            ax.plot(result.time_s, values[i] * scale, label=label, lw=1.0, color=vehicle_color(i))
    ax.set_ylabel(ylabel or signal)
    ax.grid(True, alpha=0.3)
    return ax


def plot_overview(result: Result, fig: Figure | None = None) -> Figure:
    """Speed [km/h], acceleration [m/s²] and gap [m] of every vehicle, stacked."""
    if fig is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(9, 8))
    axes = fig.subplots(3, 1, sharex=True)
    plot_signal(result, "speed_mps", axes[0], KMH_PER_MPS, "speed [km/h]")
    plot_signal(result, "accel_mps2", axes[1], 1.0, "acceleration [m/s²]")
    plot_signal(result, "gap_m", axes[2], 1.0, "gap to the car ahead [m]")
    axes[2].set_xlabel("time [s]")
    axes[0].legend(fontsize="small", ncol=4)
    for c in result.collisions:
        for ax in axes:
            ax.axvline(c.time_s, color="black", ls="--", lw=1.0)
    hits = "; ".join(f"car {c.follower} hits car {c.leader_index} at {c.time_s:.2f} s" for c in result.collisions)
    fig.suptitle(f"{result.scenario_name}: car 0 is the leader, each colour one car" + (f" — {hits}" if hits else ""))
    fig.tight_layout()
    return fig
