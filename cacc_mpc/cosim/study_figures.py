"""Figures of the mixed-traffic study (:mod:`cacc_mpc.cosim.study`): the space–time diagram
of one run and the study's measures against the penetration rate.

- :func:`space_time_figure` — position × time of every vehicle in the platoon's lane,
  coloured by speed (the diagram in which a braking wave is a band of low speed running
  upstream; Treiber & Kesting, *Traffic Flow Dynamics*, Springer 2013, ch. 3);
- :func:`study_figure` — per law, the stream's lane flow, the road throughput, the smallest
  TTC and the wave amplification against the penetration rate, mean over seeds with its
  95 % interval (:func:`cacc_mpc.plotting.mean_interval`) or, for the TTC, the smallest over
  seeds; runs with a collision marked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..result import Result


def space_time_figure(result: Result, path: Path | str, title: str = "") -> Path:
    """Write the space–time diagram of a traced :class:`~cacc_mpc.cosim.study.MixedTrafficRun`
    result (``traces=True``) to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    measures = result.metadata["mixed_traffic"]
    samples = np.asarray(measures["space_time"])
    fig, ax = plt.subplots(figsize=(8.0, 5.0))
    points = ax.scatter(
        samples[:, 0], samples[:, 1], c=3.6 * samples[:, 2], s=2.0, cmap="RdYlGn", vmin=0.0, vmax=130.0,
        linewidths=0.0,
    )  # fmt: skip
    fig.colorbar(points, ax=ax, label="speed [km/h]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position along the road [m]")
    ax.set_title(title or "platoon lane, every vehicle every 0.5 s")
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


PANELS = (
    ("stream_flow_veh_h", "stream's lane flow at the detector [veh/h]"),
    ("road_throughput_veh_h", "road throughput, 3 lanes [veh/h]"),
    ("min_ttc_s", "smallest TTC over seeds [s]"),
    ("wave_amplification", "speed drop, last car / lead car"),
)


def study_figure(summary: Any, path: Path | str) -> Path:
    """Write the four panels of :data:`PANELS` from a :func:`~cacc_mpc.cosim.study.summarize`
    table to ``path`` (PNG); the all-human 0 % point is drawn on every law's line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    human = summary[summary["law"] == "human"]
    laws = [law for law in summary["law"].unique() if law != "human"]
    fig, axes = plt.subplots(2, 2, figsize=(10.0, 7.0), sharex=True)
    for ax, (column, label) in zip(axes.flat, PANELS, strict=True):
        for law in laws:
            rows = summary[summary["law"] == law]
            rows = _with(human, rows)
            x = rows["rate_pct"].to_numpy(dtype=float)
            y = rows[column].to_numpy(dtype=float)
            ci = rows.get(f"{column}_ci")
            if ci is not None:
                ax.errorbar(x, y, yerr=ci.to_numpy(dtype=float), marker="o", capsize=3, label=law)
            else:
                ax.plot(x, y, marker="o", label=law)
            hit = rows["runs_with_collision"].to_numpy() > 0
            if hit.any():
                ax.scatter(x[hit], y[hit], marker="x", s=80, color="k", zorder=5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("penetration rate [%]")
    axes[0, 0].legend(title="law (× a run with a collision)")
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _with(human: Any, rows: Any) -> Any:
    """A law's rows with the all-human 0 % row in front (it is every law's 0 %)."""
    import pandas as pd

    return pd.concat([human, rows]).sort_values("rate_pct")
