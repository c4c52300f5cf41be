"""Figures of a sweep table: a heatmap per metric over two grid names, or a line over one.

Values are the mean over seeds (and over any grid name held at one value); a cell or point
where any run collided is marked ×, one where every run failed is left blank. Grid values
are placed in their grid order as categories, so string values (controller names) work as
well as numbers.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import check_file_stem

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is read

UNITS = {
    "collided": "share of runs",
    "n_collisions": "–",
    "first_collision_s": "s",
    "min_gap_m": "m",
    "min_gap_vehicle": "vehicle",
    "max_ttc_inv_1ps": "1/s",
    "min_ttc_s": "s",
    "max_decel_mps2": "m/s²",
    "rms_accel_mps2": "m/s²",
    "rms_accel_last_mps2": "m/s²",
    "rms_jerk_mps3": "m/s³",
    "min_spacing_error_m": "m",
    "string_gain_l2_max": "–",
    "string_gain_linf_max": "–",
    "string_gain_l2_max_from_car2": "–",
    "string_gain_linf_max_from_car2": "–",
    "tfc_vph": "veh/h",
}
"""Colour-bar units of the named metrics."""
DEFAULT_PLOTTED = (
    "collided",
    "min_gap_m",
    "max_ttc_inv_1ps",
    "max_decel_mps2",
    "rms_accel_mps2",
    "string_gain_l2_max",
    "string_gain_linf_max",
)
"""The metrics :func:`plot_sweep` draws when none are chosen."""
GAIN_METRICS = (
    "string_gain_l2_max",
    "string_gain_linf_max",
    "string_gain_l2_max_from_car2",
    "string_gain_linf_max_from_car2",
)
"""String gains: drawn on a diverging colour map centred on 1 (growth along the string above,
damping below: the threshold of string stability, Ploeg et al. 2014, IEEE T-ITS 15(2))."""


def is_gain(metric: str) -> bool:
    """A string-gain metric (:data:`GAIN_METRICS`, or any name starting ``string_gain``)."""
    return metric in GAIN_METRICS or metric.startswith("string_gain")


def varying_names(table: pd.DataFrame, names: Sequence[str]) -> list[str]:
    """The grid names among ``names`` that take more than one value in ``table``."""
    return [n for n in names if n in table.columns and table[n].nunique(dropna=False) > 1]


def numeric_metrics(table: pd.DataFrame, candidates: Sequence[str]) -> list[str]:
    """The columns of ``candidates`` that hold numbers or booleans (plottable)."""
    import pandas as pd

    out = []
    for c in candidates:
        if c not in table.columns:
            continue
        values = pd.to_numeric(table[c].map(lambda v: float(v) if isinstance(v, bool) else v), errors="coerce")
        if values.notna().any():
            out.append(c)
    return out


def _numbers(series: pd.Series) -> pd.Series:
    import pandas as pd

    return pd.to_numeric(series.map(lambda v: float(v) if isinstance(v, bool) else v), errors="coerce")


def _ordered(values: pd.Series) -> list[Any]:
    return list(dict.fromkeys(values.tolist()))


def _fmt(v: Any) -> str:
    return f"{v:g}" if isinstance(v, float) else str(v)


def aggregate(table: pd.DataFrame, by: Sequence[str], metric: str) -> pd.DataFrame:
    """Per combination of ``by``: ``mean`` of ``metric`` over the rest (NaN ignored) and
    ``collided`` (any run of the combination collided)."""
    frame = table[list(by)].copy()
    frame["value"] = _numbers(table[metric]).replace([np.inf, -np.inf], np.nan)
    frame["hit"] = table["status"].eq("collision") if "status" in table.columns else False
    grouped = frame.groupby(list(by), sort=False, dropna=False)
    return grouped.agg(mean=("value", "mean"), collided=("hit", "any")).reset_index()


def heatmap(
    table: pd.DataFrame,
    x: str,
    y: str,
    metric: str,
    ax: Any = None,
    title: str | None = None,
    *,
    vmin: float | None = None,
    vmax: float | None = None,
    share: bool = True,
) -> Any:
    """Heatmap of the mean ``metric`` over the grid names ``x`` (columns) and ``y`` (rows).

    ``vmin``/``vmax`` fix the colour scale. Otherwise, with ``share``, the heatmaps of the
    same ``metric`` in one figure share one scale (the range over all their cells, widened as
    panels are added), so that a colour means the same value in every panel compared. A
    string gain (:func:`is_gain`) is drawn on a diverging map centred on 1
    (:class:`matplotlib.colors.TwoSlopeNorm`); the default title says "(× collision)" only
    when a cell has one.
    """
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.8))
    agg = aggregate(table, [y, x], metric)
    xs, ys = _ordered(table[x]), _ordered(table[y])
    grid = np.full((len(ys), len(xs)), np.nan)
    hit = np.zeros_like(grid, dtype=bool)
    for row in agg.itertuples(index=False):
        i, j = ys.index(row[0]), xs.index(row[1])
        grid[i, j], hit[i, j] = row.mean, row.collided
    gain = is_gain(metric)
    cmap = "RdBu_r" if gain else "viridis"
    image = ax.imshow(np.ma.masked_invalid(grid), origin="lower", aspect="auto", cmap=cmap, vmin=vmin, vmax=vmax)
    ax.set_xticks(range(len(xs)), [_fmt(v) for v in xs], rotation=45 if len(xs) > 8 else 0)
    ax.set_yticks(range(len(ys)), [_fmt(v) for v in ys])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    cells = []
    if grid.size <= 150:
        for i in range(len(ys)):
            for j in range(len(xs)):
                if np.isfinite(grid[i, j]):
                    text = f"{grid[i, j]:.3g}" + (" ×" if hit[i, j] else "")
                    cells.append((ax.text(j, i, text, ha="center", va="center", fontsize=7), float(grid[i, j])))
    else:
        iy, ix = np.nonzero(hit)
        ax.scatter(ix, iy, marker="x", color="red", s=12)
    unit = UNITS.get(metric, "")
    ax.figure.colorbar(image, ax=ax, label=f"{metric} [{unit}]" if unit else metric)
    ax.set_title(title or f"{metric}, mean over seeds" + (" (× collision)" if hit.any() else ""))
    shared = share and vmin is None and vmax is None
    panels = _SHARED.setdefault(ax.figure, {}).setdefault(metric, []) if shared else []
    panels.append((image, grid, cells))
    _rescale(panels, vmin, vmax, centre=1.0 if gain else None)
    return ax


_SHARED: weakref.WeakKeyDictionary[Any, dict[str, list[tuple[Any, np.ndarray, list[tuple[Any, float]]]]]]
_SHARED = weakref.WeakKeyDictionary()
"""figure → metric → its heatmaps (image, values, cell labels): the panels sharing a scale."""


def _rescale(
    panels: list[tuple[Any, np.ndarray, list[tuple[Any, float]]]],
    vmin: float | None,
    vmax: float | None,
    centre: float | None = None,
) -> None:
    """One colour scale over ``panels`` (their finite values, unless ``vmin``/``vmax`` fix it),
    and the cell labels black on the bright half of it, white on the dark half. With
    ``centre`` a diverging scale whose middle colour is that value (a
    :class:`~matplotlib.colors.TwoSlopeNorm`, widened to hold it): white near the centre,
    so the labels are black within half a slope of it, white beyond."""
    from matplotlib.colors import TwoSlopeNorm

    values = np.concatenate([grid[np.isfinite(grid)] for _, grid, _ in panels])
    lo = vmin if vmin is not None else (float(values.min()) if values.size else 0.0)
    hi = vmax if vmax is not None else (float(values.max()) if values.size else 1.0)
    if centre is not None:
        lo, hi = min(lo, centre - 1e-3), max(hi, centre + 1e-3)
        for image, _, cells in panels:
            image.set_norm(TwoSlopeNorm(centre, lo, hi))
            for text, value in cells:
                near = (value - centre) / ((hi if value > centre else lo) - centre)
                text.set_color("black" if abs(near) < 0.6 else "white")
        return
    mid = 0.5 * (lo + hi)
    for image, _, cells in panels:
        image.set_clim(lo, hi)
        for text, value in cells:
            text.set_color("black" if value > mid else "white")


def line(table: pd.DataFrame, x: str, metric: str, ax: Any = None, title: str | None = None) -> Any:
    """Mean ``metric`` against the grid name ``x``, with the min–max band over seeds."""
    import matplotlib.pyplot as plt

    if ax is None:
        _, ax = plt.subplots(figsize=(6.4, 4.0))
    xs = _ordered(table[x])
    numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in xs)
    values = table[[x]].copy()
    values["v"] = _numbers(table[metric]).replace([np.inf, -np.inf], np.nan)
    stats = values.groupby(x, sort=False)["v"].agg(["mean", "min", "max"]).reindex(xs)
    pos = np.asarray(xs, dtype=float) if numeric else np.arange(len(xs), dtype=float)
    ax.plot(pos, stats["mean"], marker="o")
    ax.fill_between(pos, stats["min"].to_numpy(float), stats["max"].to_numpy(float), alpha=0.2)
    hits = aggregate(table, [x], metric).set_index(x).reindex(xs)["collided"].fillna(False).to_numpy(bool)
    if hits.any():
        ax.scatter(pos[hits], stats["mean"].to_numpy(float)[hits], marker="x", color="red", zorder=3, label="collision")
        ax.legend()
    if not numeric:
        ax.set_xticks(pos, [_fmt(v) for v in xs])
    unit = UNITS.get(metric, "")
    ax.set_xlabel(x)
    ax.set_ylabel(f"{metric} [{unit}]" if unit else metric)
    ax.set_title(title or f"{metric}: mean over seeds, band min–max")
    ax.grid(True, alpha=0.3)
    return ax


def plot_sweep(
    table: pd.DataFrame, names: Sequence[str], metrics: Sequence[str] | None, out_dir: str | Path
) -> tuple[list[Path], list[str]]:
    """One PNG per metric of ``metrics`` (None: :data:`DEFAULT_PLOTTED`) in ``out_dir``: a
    heatmap when two grid names vary, a line plot when one does; otherwise none. Returns
    (files written, notes on what was skipped). Each metric name becomes part of a file name
    (``heatmap_<metric>.png``): one with a path separator or a control character is a
    :class:`~cacc_mpc.errors.ConfigError` before any figure is drawn
    (:func:`~cacc_mpc.errors.check_file_stem`)."""
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    candidates = list(metrics) if metrics else [c for c in DEFAULT_PLOTTED if c in table.columns]
    for metric in candidates:  # each becomes a file name: refused before any figure is drawn
        check_file_stem("plot_sweep metric", metric)
    chosen = numeric_metrics(table, candidates)
    notes = [f"{m}: no numeric values, no figure" for m in candidates if m not in chosen]
    vary = varying_names(table, names)
    if len(vary) > 2 or not vary:
        what = "no grid name varies" if not vary else f"{len(vary)} grid names vary ({', '.join(vary)})"
        return [], [*notes, f"{what}: heatmaps need two, line plots one; no figures"]
    paths = []
    for metric in chosen:
        if len(vary) == 2:
            ax = heatmap(table, vary[1], vary[0], metric)
            path = out / f"heatmap_{metric}.png"
        else:
            ax = line(table, vary[0], metric)
            path = out / f"line_{metric}.png"
        ax.figure.tight_layout()
        ax.figure.savefig(path, dpi=110)
        plt.close(ax.figure)
        paths.append(path)
    return paths, notes
