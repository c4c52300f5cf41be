"""Plots of :class:`~cacc_mpc.result.Result` objects. Each function takes one result or
several labelled ones and an optional ``ax`` (or ``fig``) and returns it; none calls
``plt.show()``. Every axis carries its unit."""

from __future__ import annotations

import math
import weakref
import zlib
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import metrics
from .channel import ChannelConfig
from .constants import KMH_PER_MPS
from .errors import ConfigError, check_instance
from .result import Result

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure


def _axes(ax: Axes | None) -> Axes:
    if ax is not None:
        return ax
    import matplotlib.pyplot as plt

    return plt.figure().add_subplot()


CAR_PALETTE = ("#000000", "#0d0887", "#5302a3", "#8b0aa5", "#b83289", "#db5c68", "#f48849", "#febd2a", "#c2df23",
               "#2a788e")  # fmt: skip
"""The colours of the cars (by row, the leader black) in the per-car plots (:func:`plot_signal`,
:func:`plot_overview`, :func:`plot_space_time`): the plasma colour map from front to tail
(Smith & van der Walt, matplotlib 1.5), so the order in the string reads off the colour, and
no colour of a controller's (:data:`NAME_STYLES`): a car is never mistaken for a law."""


def vehicle_color(vehicle: int) -> str:
    """The colour of ``vehicle`` in every per-car plot of this module (:data:`CAR_PALETTE`,
    black the leader; cars beyond the tenth repeat the followers' colours)."""
    if vehicle <= 0:
        return CAR_PALETTE[0]
    return CAR_PALETTE[1 + (vehicle - 1) % (len(CAR_PALETTE) - 1)]


def vehicle_linestyle(vehicle: int) -> Any:
    """The line style of ``vehicle`` in :func:`plot_signal` (solid for the leader), so that the
    cars can be told apart in grayscale too."""
    return _DASHES[vehicle % len(_DASHES)]


def vehicle_marker(vehicle: int) -> str:
    """The marker of ``vehicle`` in :func:`plot_signal` (none for the leader), drawn sparsely
    (:func:`marker_every`): with :func:`vehicle_linestyle` what tells the cars apart in grayscale."""
    return "None" if vehicle == 0 else _MARKERS[(vehicle - 1) % len(_MARKERS)]


def plot_signal(result: Result, signal: str, ax: Axes | None = None, scale: float = 1.0, ylabel: str = "") -> Axes:
    """One line per vehicle of ``result[signal]`` × ``scale`` over time, in :func:`vehicle_color`,
    :func:`vehicle_linestyle` and :func:`vehicle_marker`; the axis label defaults to
    :func:`signal_label` (with unit).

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
            ax.plot(result.time_s, values[i] * scale, label=label, lw=1.0, color=vehicle_color(i),
                    ls=vehicle_linestyle(i), marker=vehicle_marker(i), ms=4, markevery=marker_every(label))  # fmt: skip
    ax.set_ylabel(ylabel or signal_label(signal, scale))
    ax.set_xlabel("time [s]")
    ax.grid(True, alpha=0.3)
    return ax


def run_settings_text(result: Result) -> str:
    """What a figure of one run must say about it: the road friction μ (its range when it
    varies), each controller with its nominal and effective time gap
    (:func:`result_label`) and the seed: "μ = 0.8; mpc h=0.6 s (eff. 0.99 s); seed 7"."""
    mu = result.mu[np.isfinite(result.mu)]
    lo, hi = (float(mu.min()), float(mu.max())) if mu.size else (math.nan, math.nan)
    road = f"μ = {lo:g}" if lo == hi else f"μ = {lo:g}…{hi:g}"
    laws: dict[tuple[str, float], None] = {}
    for name, h in zip(result.controller_names[1:], result.time_gap_s[1:], strict=True):
        laws.setdefault((name, float(h)), None)
    names = []
    for name, h in laws:
        if math.isfinite(h):
            names.append(result_label(name, h, _only(result, name, h)))
        else:
            names.append(name)
    seed = result.metadata.get("seed")
    return "; ".join([road, ", ".join(names), *([f"seed {seed}"] if seed is not None else [])])


def _only(result: Result, name: str, time_gap_s: float) -> Result:
    """``result`` with the gaps of the cars not running ``name`` at ``time_gap_s`` masked (for
    the effective gap of one law in a mixed platoon)."""
    import dataclasses

    rows = [i for i, (n, h) in enumerate(zip(result.controller_names, result.time_gap_s, strict=True))
            if n == name and h == time_gap_s]  # fmt: skip
    if len(rows) == result.n_vehicles - 1:
        return result
    gap = np.full_like(result.gap_m, np.nan)
    gap[rows] = result.gap_m[rows]
    return dataclasses.replace(result, gap_m=gap)


def plot_overview(result: Result, fig: Figure | None = None) -> Figure:
    """Speed [km/h], acceleration [m/s²] and gap [m] of every vehicle, stacked; the title
    names the run's μ, controllers with their nominal and effective h, and seed
    (:func:`run_settings_text`)."""
    if fig is None:
        import matplotlib.pyplot as plt

        fig = plt.figure(figsize=(9, 8))
    axes = fig.subplots(3, 1, sharex=True)
    plot_signal(result, "speed_mps", axes[0], KMH_PER_MPS, "speed [km/h]")
    plot_signal(result, "accel_mps2", axes[1], 1.0, "acceleration [m/s²]")
    plot_signal(result, "gap_m", axes[2], 1.0, "gap to the car ahead [m]")
    for ax in axes[:2]:
        ax.set_xlabel("")
    axes[0].legend(fontsize="small", ncol=4)
    for c in result.collisions:
        for ax in axes:
            ax.axvline(c.time_s, color="black", ls="--", lw=1.0)
    hits = "; ".join(f"car {c.follower} hits car {c.leader_index} at {c.time_s:.2f} s" for c in result.collisions)
    title = f"{result.scenario_name}: car 0 is the leader, each colour and line style one car"
    fig.suptitle(title + (f" — {hits}" if hits else "") + "\n" + run_settings_text(result), fontsize="medium")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- labelled results
# Every function below takes one or several labelled results (a ``dict[str, Result]`` or a
# sequence of ``(label, Result)``) and an optional ``ax``, and returns the axes. A label keeps
# its colour, line style and marker in every figure (:func:`controller_style`); styles and
# markers differ, so the lines can be told apart in grayscale too; curves that coincide are
# drawn once and the legend names them together ("A = B", or "A ≈ B" with the largest
# difference).

LabelledResults = Mapping[str, Result] | Sequence[tuple[str, Result]]

LEADER_LABEL = "leader"
_DASHES: tuple[Any, ...] = (
    "-",
    "--",
    "-.",
    ":",
    (0, (5, 1, 1, 1)),
    (0, (8, 2)),
    (0, (1, 1)),
    (0, (3, 1, 1, 1, 1, 1)),
    (0, (6, 2, 1, 2, 1, 2)),
    (0, (2, 3)),
)
CONTROLLER_STYLES: dict[str, tuple[str, Any, str]] = {
    LEADER_LABEL: ("black", "-", ""),
    "acc h=1.1 s": ("#1f77b4", "-", "o"),
    "acc h=0.6 s": ("#ff7f0e", "--", "s"),
    "cacc h=0.6 s": ("#2ca02c", "-.", "^"),
    "cacc_h_mod_gains h=0.6 s": ("#d62728", ":", "v"),
    "ploeg h=0.6 s": ("#9467bd", (0, (3, 1, 1, 1, 1, 1)), "D"),
    "mpc h=0.6 s": ("#8c564b", (0, (8, 2)), "P"),
    "ctg h=1.1 s": ("#e377c2", (0, (1, 1)), "X"),
    "acc_spacing_to_parabolic h=1.1 s": ("#bcbd22", (0, (5, 1, 1, 1)), "<"),
    "acc_spacing_to_parabolic h=0.6 s": ("#7f7f7f", (0, (6, 2, 1, 2, 1, 2)), ">"),
    "cacc_spacing_to_parabolic h=0.6 s": ("#17becf", (0, (2, 3)), "*"),
}
"""(colour, line style, marker) of each controller label of the paper's comparison as
:func:`controller_label` writes it, kept for code that looks a label up; the figures take a
controller's style from its registered name and h (:func:`controller_style`): the same
entries as :data:`NAME_STYLES` and :data:`TIME_GAP_STYLES`."""
NAME_STYLES: dict[str, tuple[str, Any, str]] = {
    "acc": CONTROLLER_STYLES["acc h=1.1 s"],
    "cacc": CONTROLLER_STYLES["cacc h=0.6 s"],
    "cacc_h_mod_gains": CONTROLLER_STYLES["cacc_h_mod_gains h=0.6 s"],
    "ploeg": CONTROLLER_STYLES["ploeg h=0.6 s"],
    "mpc": CONTROLLER_STYLES["mpc h=0.6 s"],
    "ctg": CONTROLLER_STYLES["ctg h=1.1 s"],
    "acc_spacing_to_parabolic": CONTROLLER_STYLES["acc_spacing_to_parabolic h=1.1 s"],
    "cacc_spacing_to_parabolic": CONTROLLER_STYLES["cacc_spacing_to_parabolic h=0.6 s"],
    "idm": ("#393b79", (0, (4, 1, 1, 1, 1, 1, 1, 1)), "h"),
}
"""(colour, line style, marker) of each registered controller name: a controller keeps it at
every h (a study that varies h draws one controller in one style; two h of one controller in
one axes differ in marker, :func:`draw_curves`)."""
TIME_GAP_STYLES: dict[tuple[str, float], tuple[str, Any, str]] = {
    ("acc", 0.6): CONTROLLER_STYLES["acc h=0.6 s"],
    ("acc_spacing_to_parabolic", 0.6): CONTROLLER_STYLES["acc_spacing_to_parabolic h=0.6 s"],
}
"""The paper's comparison runs the ACC and its variant at two time gaps side by side: the
second h of each has a style of its own (name, h [s]) → (colour, line style, marker)."""
CONTROLLER_NAMES: dict[str, str] = {
    "acc": "acc h=1.1 s",
    "cacc": "cacc h=0.6 s",
    "cacc_h_mod_gains": "cacc_h_mod_gains h=0.6 s",
    "ploeg": "ploeg h=0.6 s",
    "mpc": "mpc h=0.6 s",
    "ctg": "ctg h=1.1 s",
    "acc_spacing_to_parabolic": "acc_spacing_to_parabolic h=1.1 s",
    "cacc_spacing_to_parabolic": "cacc_spacing_to_parabolic h=0.6 s",
}
"""Registered controller name → its label at the paper's time gap (kept for code that looks it
up; :data:`NAME_STYLES` is what the figures use)."""
_OTHER_PALETTE = ("#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354", "#756bb1", "#636363")
"""Colours of names without a style of their own (by CRC-32): none is a colour of
:data:`NAME_STYLES`, so an unknown law is never drawn in a known law's colour."""
_PALETTE = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22")
_MARKERS = ("o", "s", "^", "v", "D", "P", "X", "<", ">", "*", "h")
MARKER_SPACING = 0.12
"""Markers on a line drawn by :func:`draw_curves` are this fraction of the axes' diagonal
apart (matplotlib's float ``markevery``), each label's offset staggered so that the markers
of lines that run close together do not hide one another."""
SAME_CURVE_FRACTION = 0.005
"""Curves whose largest difference is below this fraction of the plotted range are drawn once
("A ≈ B" in the legend): at the figures' scale (a panel a few hundred pixels tall) they lie
within a pixel or two of one another; a larger share would hide differences a reader can see."""

_UNITS = (("_mps2", "m/s²"), ("_mps3", "m/s³"), ("_mps", "m/s"), ("_1ps", "1/s"), ("_m", "m"), ("_s", "s"))
SIGNAL_LABELS = {
    "accel_mps2": "acceleration [m/s²]",
    "accel_cmd_mps2": "commanded acceleration [m/s²]",
    "speed_mps": "speed [m/s]",
    "gap_m": "gap to the car ahead [m]",
    "spacing_error_m": "spacing error gap − (d₀ + h·v) [m]",
    "ttc_inv_1ps": "TTC⁻¹ = (v − v_ahead)/gap, > 0 closing [1/s]",
    "rms_accel_mps2": "RMS acceleration [m/s²]",
    "rms_jerk_mps3": "RMS jerk [m/s³]",
    "min_gap_m": "smallest gap [m]",
    "range_rate_mps": "range rate Ṙ [m/s]",
    "solve_time_s": "solve time [s]",
    "gas_pedal": "gas pedal, 0 released … 1 floored [–]",
    "brake_pedal": "brake pedal, 0 released … 1 floored [–]",
    "msg_age_s": "V2V message age [s]",
}
"""Axis labels with units of the signals the figures use; other names get their unit from
the name's suffix (``_mps2`` → m/s², ``_m`` → m, ...) or "[–]"."""


def controller_label(controller: str, time_gap_s: float, *, effective_time_gap_s: float | None = None) -> str:
    """``"acc h=1.1 s"``: a controller and its nominal time gap; with ``effective_time_gap_s``
    (the gap the run kept, :func:`cacc_mpc.metrics.effective_time_gap_s`) beside it,
    ``"mpc h=0.6 s (eff. 0.99 s)"``, so that no legend shows an h the law does not keep."""
    text = f"{controller} h={time_gap_s:g} s"
    if effective_time_gap_s is not None and math.isfinite(effective_time_gap_s):
        text += f" (eff. {effective_time_gap_s:.2f} s)"
    return text


def result_label(
    controller: str, time_gap_s: float, result: Result, window_s: tuple[float, float] | None = None
) -> str:
    """:func:`controller_label` with the effective gap measured on ``result`` in ``window_s``
    (:func:`cacc_mpc.metrics.effective_time_gap_s`): the label of a run in every figure."""
    measured = metrics.effective_time_gap_s(result, window_s)
    return controller_label(controller, time_gap_s, effective_time_gap_s=measured)


def loss_label(channel: ChannelConfig) -> str:
    """The loss of ``channel`` by its model, for a legend or title: ``"30 % loss (delay model:
    late by 0.1 s, never dropped)"``, ``"30 % loss (bernoulli model: dropped)"``, ``"30 % loss
    (gilbert_elliott model: dropped in bursts of 2 messages on average)"``, ``"no loss"``, or
    ``"no V2V"`` (:mod:`cacc_mpc.channel` defines the models)."""
    check_instance("plotting.loss_label(channel)", channel, ChannelConfig)
    if not channel.enabled:
        return "no V2V"
    pl = channel.loss_probability
    if channel.loss_model == "none" or pl == 0.0:
        return "no loss"
    share = f"{100 * pl:g} % loss"
    if channel.loss_model == "delay":
        return f"{share} (delay model: late by {channel.effective_loss_delay_s:g} s, never dropped)"
    if channel.loss_model == "bernoulli":
        return f"{share} (bernoulli model: dropped, each message independently)"
    return (
        f"{share} ({channel.loss_model} model: dropped in bursts of {channel.burst_mean_length:g} messages on average)"
    )


def controller_style(name: str, time_gap_s: float | None = None) -> dict[str, Any]:
    """``color``, ``linestyle`` and ``marker`` of the controller registered as ``name`` (at
    ``time_gap_s``): :data:`TIME_GAP_STYLES` for the paper's second h of the ACC, else
    :data:`NAME_STYLES`; a name without a style of its own (or a label such as "cacc h=1.0 s",
    which is not parsed) gets them from its CRC-32 in colours no known controller has. The
    marker is what a line keeps in grayscale besides its dashes; draw it sparsely on long
    series (:func:`marker_every`)."""
    h = None if time_gap_s is None or not math.isfinite(time_gap_s) else round(float(time_gap_s), 3)
    if h is not None and (name, h) in TIME_GAP_STYLES:
        color, dash, marker = TIME_GAP_STYLES[(name, h)]
    elif name in NAME_STYLES:
        color, dash, marker = NAME_STYLES[name]
    elif name == LEADER_LABEL:
        color, dash, marker = CONTROLLER_STYLES[LEADER_LABEL]
    else:
        code = zlib.crc32(name.encode("utf-8"))
        color = _OTHER_PALETTE[code % len(_OTHER_PALETTE)]
        dash = _DASHES[(code // len(_OTHER_PALETTE)) % len(_DASHES)]
        marker = _MARKERS[(code // (len(_OTHER_PALETTE) * len(_DASHES))) % len(_MARKERS)]
    return {"color": color, "linestyle": dash, "marker": marker or "None"}


def result_style(result: Result, vehicle: int = -1) -> dict[str, Any]:
    """:func:`controller_style` of car ``vehicle``'s controller in ``result`` (its registered
    name and h as the run recorded them), whatever the run's label says."""
    i = _vehicle(result, vehicle)
    return controller_style(result.controller_names[i], float(result.time_gap_s[i]))


def marker_every(label: str) -> tuple[float, float]:
    """matplotlib ``markevery`` for ``label``'s line: a marker every :data:`MARKER_SPACING` of
    the axes' diagonal, starting at an offset that depends on the label."""
    code = zlib.crc32(label.encode("utf-8"))
    return ((code % 6) * MARKER_SPACING / 6, MARKER_SPACING)


def signal_label(signal: str, scale: float = 1.0) -> str:
    """Axis label with unit of ``signal`` (speeds × 3.6 in km/h)."""
    if signal == "speed_mps" and scale == KMH_PER_MPS:
        return "speed [km/h]"
    if signal == "solve_time_s" and scale == 1000.0:
        return "solve time [ms]"
    if signal in SIGNAL_LABELS:
        return SIGNAL_LABELS[signal]
    unit = next((u for suffix, u in _UNITS if signal.endswith(suffix)), "–")
    return f"{signal} [{unit}]"


def labelled(results: LabelledResults | Result) -> list[tuple[str, Result]]:
    """``results`` as a list of (label, result); a bare result is labelled by its controller."""
    if isinstance(results, Result):
        return [(results.controller_names[-1], results)]
    raw: list[Any] = list(results.items()) if isinstance(results, Mapping) else list(results)
    items: list[tuple[str, Result]] = []
    for item in raw:
        pair = isinstance(item, tuple | list) and len(item) == 2
        if not (pair and isinstance(item[0], str) and isinstance(item[1], Result)):
            raise ConfigError(f"results must map labels (str) to Result objects, got an item {item!r:.80}")
        items.append((item[0], item[1]))
    return items


def _signal(result: Result, signal: str) -> np.ndarray:
    return metrics.spacing_error_m(result) if signal == "spacing_error_m" else result[signal]


def _vehicle(result: Result, vehicle: int) -> int:
    n = result.n_vehicles
    if not -n <= vehicle < n:
        raise ConfigError(f"vehicle must be in [{-n}, {n - 1}] for {result.scenario_name} with {n} cars, got {vehicle}")
    return vehicle % n


def draw_curves(
    ax: Axes,
    curves: Sequence[tuple[str, np.ndarray, np.ndarray]],
    unit: str = "",
    styles: Mapping[str, dict[str, Any]] | None = None,
) -> list[Any]:
    """Draw (label, x, y) curves, each coinciding group once, each label in its style:
    ``styles[label]`` (a :func:`controller_style`, from the run's controller), else
    :func:`controller_style` of the label taken as a name.

    Curves equal sample by sample get one line labelled "A = B"; curves whose largest
    difference is below :data:`SAME_CURVE_FRACTION` of the plotted range one line labelled
    "A ≈ B (≤ d unit)". Returns the lines drawn; the style of every label is kept with the
    axes (:func:`label_style`) for a figure legend.
    """
    given = dict(styles or {})
    kept = _AXES_STYLES.setdefault(ax, {})
    finite = [y[np.isfinite(y)] for _, _, y in curves]
    values = np.concatenate(finite) if finite else np.array([])
    span = float(values.max() - values.min()) if values.size else 0.0
    groups: list[list[Any]] = []  # [labels, x, y, largest difference]
    for label, x, y in curves:
        for group in groups:
            gx, gy = group[1], group[2]
            if gx.shape != x.shape or not np.array_equal(gx, x) or not np.array_equal(np.isnan(gy), np.isnan(y)):
                continue
            diff = float(np.nanmax(np.abs(gy - y))) if np.isfinite(y).any() else 0.0
            if diff == 0.0 or diff < SAME_CURVE_FRACTION * span:
                group[0].append(label)
                group[3] = max(group[3], diff)
                break
        else:
            groups.append([[label], x, y, 0.0])
    lines = []
    used: set[tuple[str, str]] = set()
    for labels, x, y, diff in groups:
        if len(labels) == 1:
            text = labels[0]
        elif diff == 0.0:
            text = " = ".join(labels)
        else:
            text = " ≈ ".join(labels) + f" (differ ≤ {diff:.2g}{' ' + unit if unit not in ('', '–') else ''})"
        width = 1.6 if labels[0] == LEADER_LABEL else 1.2
        style = _distinct(given.get(labels[0]) or controller_style(labels[0]), used)
        for member in labels:
            kept[member] = {**(given.get(member) or controller_style(member)), **({"marker": style["marker"]}
                            if member == labels[0] else {})}  # fmt: skip
        (line,) = ax.plot(x, y, label=text, lw=width, ms=5, markevery=marker_every(labels[0]), **style)
        if len(labels) > 1:  # read back by legend_below
            line.set_gid(_GROUP_GID + _GROUP_SEP.join(labels))
        lines.append(line)
    return lines


_GROUP_GID, _GROUP_SEP = "cacc-mpc-group:", "\x1f"
_AXES_STYLES: weakref.WeakKeyDictionary[Any, dict[str, dict[str, Any]]] = weakref.WeakKeyDictionary()
"""axes → label → the style :func:`draw_curves` drew it in."""


def label_style(ax: Axes, label: str) -> dict[str, Any]:
    """The style ``label`` was drawn in by :func:`draw_curves` on ``ax`` (else
    :func:`controller_style` of the label taken as a name)."""
    return _AXES_STYLES.get(ax, {}).get(label) or controller_style(label)


def _key(dash: Any, marker: Any) -> tuple[str, str]:
    return (str(dash), str(marker or "None"))


def _distinct(style: dict[str, Any], used: set[tuple[str, str]]) -> dict[str, Any]:
    """``style`` with its marker moved along the marker list until (line style, marker) is
    not among ``used`` (two labels whose CRC-32 styles clash stay apart in grayscale); the
    chosen pair is added to ``used``."""
    out = dict(style)
    start = _MARKERS.index(out["marker"]) if out["marker"] in _MARKERS else 0
    for k in range(len(_MARKERS) + 1):
        if _key(out["linestyle"], out["marker"]) not in used:
            break
        out["marker"] = _MARKERS[(start + k) % len(_MARKERS)]
    used.add(_key(out["linestyle"], out["marker"]))
    return out


def group_members(line: Any) -> list[str]:
    """The labels a line drawn by :func:`draw_curves` stands for (one unless curves coincided)."""
    gid = line.get_gid() if hasattr(line, "get_gid") else None
    if gid and gid.startswith(_GROUP_GID):
        return gid.removeprefix(_GROUP_GID).split(_GROUP_SEP)
    return [line.get_label()] if hasattr(line, "get_label") else []


def _unit(ylabel: str) -> str:
    return ylabel.rsplit("[", 1)[-1].rstrip("]") if "[" in ylabel else ""


def plot_compare(
    results: LabelledResults | Result,
    signal: str,
    vehicle: int = -1,
    ax: Axes | None = None,
    *,
    window_s: tuple[float, float] | None = None,
    scale: float = 1.0,
    ylabel: str | None = None,
    leader: bool = False,
) -> Axes:
    """``signal`` × ``scale`` of car ``vehicle`` (−1: the last) over time, one line per label.

    ``signal`` is any name ``result[...]`` accepts or ``"spacing_error_m"``
    (:func:`cacc_mpc.metrics.spacing_error_m`). ``leader`` adds the first result's car 0
    (black). A collision is marked × on the time axis of the run's line.
    """
    ax = _axes(ax)
    items = labelled(results)
    curves = []
    styles = {label: result_style(res, vehicle) for label, res in items}
    if leader and items:
        res = items[0][1]
        keep = res.window_mask(window_s)
        curves.append((LEADER_LABEL, res.time_s[keep], _signal(res, signal)[0, keep] * scale))
    for label, res in items:
        keep = res.window_mask(window_s)
        curves.append((label, res.time_s[keep], _signal(res, signal)[_vehicle(res, vehicle), keep] * scale))
    ylabel = ylabel or signal_label(signal, scale)
    draw_curves(ax, curves, _unit(ylabel), styles)
    for (label, res), (_, t, y) in zip(items, curves[1:] if leader and items else curves, strict=True):
        if res.collided and np.isfinite(y).any():  # the run stops there: mark where its line ends
            k = int(np.flatnonzero(np.isfinite(y))[-1])
            ax.plot([t[k]], [y[k]], "x", ms=9, mew=2, color=styles[label]["color"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return ax


def plot_along_string(
    results: LabelledResults | Result,
    ax: Axes | None = None,
    *,
    window_s: tuple[float, float] | None = None,
    column: str = "rms_accel_mps2",
) -> Axes:
    """``column`` of :func:`cacc_mpc.metrics.summarize` (default the RMS acceleration) against
    the vehicle index (0 the leader), one line per label. A run with a collision is drawn up
    to its end (its figures cover less than the window; the legend says so)."""
    ax = _axes(ax)
    curves, styles = [], {}
    for label, res in labelled(results):
        table = metrics.summarize(res, window_s=window_s)
        text = label + (" (collided: up to the collision)" if res.collided else "")
        curves.append((text, table["vehicle"].to_numpy(float), table[column].to_numpy(float)))
        styles[text] = result_style(res, -1)
    ylabel = signal_label(column)
    for line in draw_curves(ax, curves, _unit(ylabel), styles):
        line.set_markevery(None)  # a marker on every vehicle
    ax.set_xlabel("vehicle index (0 = leader) [–]")
    ax.set_ylabel(ylabel)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.grid(True, alpha=0.3)
    return ax


def plot_range_plane(
    results: LabelledResults | Result,
    vehicle: int = 1,
    ax: Axes | None = None,
    *,
    window_s: tuple[float, float] | None = None,
    decel_mps2: float = 5.0,
) -> Axes:
    """Car ``vehicle``'s trajectory in the range-rate / range plane (Ṙ across, R up), the ACC's
    switching line R_line = RH − T·Ṙ as the ACC recorded it (dotted, each label's colour) and
    the constant-deceleration parabola R = R_amn + Ṙ²/(2|a_min|) (``decel_mps2`` = |a_min|)
    through the point where the car entered the parabolic manoeuvre, else through the point
    furthest below the switching line (thin black)."""
    from .controllers.acc import parabola_range_m, parabola_vertex_m
    from .controllers.base import Mode

    ax = _axes(ax)
    items = labelled(results)
    curves, entry = [], None
    styles = {label: result_style(res, vehicle) for label, res in items}
    lines: dict[tuple[float, float], list[str]] = {}
    for label, res in items:
        i, keep = _vehicle(res, vehicle), res.window_mask(window_s)
        rdot, r = res.range_rate_mps[i, keep], res.gap_m[i, keep]
        curves.append((label, rdot, r))
        if "switching_line_range_m" in res.diagnostics:
            line, rh = res["switching_line_range_m"][i, keep], res["desired_range_m"][i, keep]
            found = _switching_line(rdot, line, rh, res.mode[i, keep])
            if found is not None:
                lines.setdefault((round(found[0], 3), round(found[1], 3)), []).append(label)
            parabolic = np.flatnonzero(res.mode[i, keep] == Mode.PARABOLIC)
            below = r - line
            if parabolic.size:
                entry = (rdot[parabolic[0]], r[parabolic[0]], f"{label} enters the parabola")
            elif entry is None and np.isfinite(below).any():
                k = int(np.nanargmin(below))
                entry = (rdot[k], r[k], f"through {label}'s point furthest below R_line")
    draw_curves(ax, curves, "m", styles)
    lowest = min([float(np.nanmin(x)) for _, x, _ in curves if np.isfinite(x).any()] + [0.0])
    span = np.array([lowest, 0.0])
    for (rh, slope), owners in lines.items():
        text = f"switching line R = RH − T·Ṙ of {', '.join(owners)} (RH = {rh:.1f} m, T = {slope:.2f} s)"
        style = styles[owners[0]]
        ax.plot(span, rh - slope * span, ls=":", lw=1.0, color=style["color"], marker=style["marker"], mfc="none",
                markevery=[0, span.size - 1], label=text)  # fmt: skip
    if entry is not None:
        rdot0, r0, why = entry
        vertex = parabola_vertex_m(r0, rdot0, decel_mps2)
        span = np.linspace(min(rdot0, 0.0), 0.0, 200)
        ax.plot(span, [parabola_range_m(vertex, x, decel_mps2) for x in span], color="black", lw=0.8,
                label=f"parabola a = −{decel_mps2:g} m/s² ({why})")  # fmt: skip
        ax.plot([rdot0], [r0], "o", color="black", ms=4)
    ax.set_xlabel("range rate Ṙ = v_ahead − v [m/s]")
    ax.set_ylabel("range R (gap) [m]")
    ax.grid(True, alpha=0.3)
    return ax


def _switching_line(rdot: np.ndarray, line: np.ndarray, rh: np.ndarray, mode: np.ndarray) -> tuple[float, float] | None:
    """(RH [m], T [s]) of the switching line R = RH − T·Ṙ as it stood when the car entered the
    linear manoeuvre (else at its first target), from the recorded R_line and RH:
    T = (RH − R_line)/Ṙ. None without a closing sample."""
    from .controllers.base import Mode

    valid = np.flatnonzero(np.isfinite(line) & np.isfinite(rh) & (rdot < -0.1))
    if not valid.size:
        return None
    linear = valid[mode[valid] == Mode.LINEAR]
    k = int(linear[0] if linear.size else valid[0])
    return float(rh[k]), float((rh[k] - line[k]) / rdot[k])


def plot_solve_time(
    results: LabelledResults | Result,
    ax: Axes | None = None,
    *,
    budget_s: float = 0.1,
    load: str | None = None,
) -> Axes:
    """Share of controller steps solved within t against t [ms] (log axis), one line per label
    over every follower that reports a solve time, with the budget (the MPC's sample period)
    drawn; the legend gives each label's 99th percentile and largest time. The labels are
    usually runs of one controller, so colour, line style and marker follow their order here.
    The recorded ``solve_time_s`` is wall-clock time (:func:`time.perf_counter` in the
    controller); the axis says so, with the machine's ``load`` when given
    (:func:`plot_step_times`)."""
    times = {label: res.solve_time_s[1:] for label, res in labelled(results)}
    return plot_step_times(times, ax, budget_s=budget_s, clock="wall clock", what="solve time", load=load)


def plot_step_times(
    times_s: Mapping[str, np.ndarray],
    ax: Axes | None = None,
    *,
    budget_s: float = 0.1,
    clock: str = "wall clock",
    what: str = "solve time",
    load: str | None = None,
) -> Axes:
    """Share of steps done within t against t [ms] (log axis), one line per label of per-step
    times [s] (NaN and non-positive entries are no step), the budget drawn; the x label names
    ``what`` is timed, the ``clock`` it is read on and the machine's ``load``."""
    ax = _axes(ax)
    k = 0
    for label, raw in times_s.items():
        times = np.asarray(raw, dtype=float).ravel()
        times = np.sort(times[np.isfinite(times) & (times > 0)]) * 1000.0
        if not times.size:
            continue
        share = np.arange(1, times.size + 1) / times.size
        text = f"{label}: p99 {np.percentile(times, 99):.2g} ms, max {times[-1]:.2g} ms"
        ax.plot(times, share, drawstyle="steps-post", lw=1.2, label=text,
                color=_PALETTE[k % len(_PALETTE)], linestyle=_DASHES[k % len(_DASHES)],
                marker=_MARKERS[k % len(_MARKERS)], ms=5, markevery=marker_every(label))  # fmt: skip
        k += 1
    ax.axvline(1000.0 * budget_s, color="black", lw=1.5, label=f"budget {1000 * budget_s:g} ms (sample period)")
    ax.set_xscale("log")
    ax.set_xlabel(f"per-step {what} [ms], {clock}" + (f"; {load}" if load else ""))
    ax.set_ylabel("share of steps solved within it [–]")
    ax.grid(True, which="both", alpha=0.3)
    return ax


def plot_tfc(
    time_gaps_s: Mapping[str, float],
    ax: Axes | None = None,
    *,
    speeds_kmh: np.ndarray | None = None,
    standstill_gap_m: float = 2.0,
    styles: Mapping[str, dict[str, Any]] | None = None,
) -> Axes:
    """Traffic-flow capacity 3600·v/(d₀ + h·v + L_c) [vehicles/lane/h] against speed [km/h]
    (:func:`cacc_mpc.metrics.traffic_flow_capacity`), one line per (label, time gap h);
    ``styles`` maps a label to its :func:`controller_style`. Give each law the gap it keeps
    (:func:`cacc_mpc.metrics.effective_time_gap_s` less d₀/v) to place it where it drives."""
    ax = _axes(ax)
    speeds = np.linspace(0.0, 150.0, 301) if speeds_kmh is None else np.asarray(speeds_kmh, dtype=float)
    curves = [
        (label, speeds, np.asarray(metrics.traffic_flow_capacity(speeds / KMH_PER_MPS, h, standstill_gap_m)))
        for label, h in time_gaps_s.items()
    ]
    draw_curves(ax, curves, "veh/h", styles)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("traffic-flow capacity [vehicles/lane/h]")
    ax.grid(True, alpha=0.3)
    return ax


CONFIDENCE = 0.95
"""The two-sided confidence of the interval :func:`plot_table` draws about a mean over seeds."""


def mean_interval(values: np.ndarray, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """(mean, half-width) of the ``confidence`` interval of the mean of the finite ``values``:
    x̄ ± t_{n−1, (1+c)/2} · s/√n with s the sample standard deviation (Student's t, for a
    few seeds whose spread is unknown; Student, *Biometrika* 6, 1908). Half-width 0 for
    one value, NaN mean for none."""
    from scipy import stats

    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if not x.size:
        return math.nan, math.nan
    if x.size == 1:
        return float(x[0]), 0.0
    t = float(stats.t.ppf(0.5 + confidence / 2.0, x.size - 1))
    return float(x.mean()), t * float(x.std(ddof=1)) / math.sqrt(x.size)


def plot_table(
    table: Any,
    x: str,
    y: str,
    ax: Axes | None = None,
    *,
    by: str = "controller",
    xlabel: str | None = None,
    ylabel: str | None = None,
    legend: bool = True,
) -> Axes:
    """Column ``y`` of a table (a sweep's, :func:`cacc_mpc.studies.sweep`) against column
    ``x``, one line per value of ``by`` in that value's :func:`controller_style` (a marker on
    every point), the mean over the other columns (seeds, a grid name held) where a pair
    (``by``, ``x``) has several rows, with a band of its 95 % interval (:func:`mean_interval`,
    Student's t over the n rows; the legend gives the largest n). With ``legend`` the axes
    get a legend. The axis labels default to :func:`signal_label`."""
    import pandas as pd

    ax = _axes(ax)
    for name in (x, y, by):
        if name not in table.columns:
            raise ConfigError(f"table has no column {name!r}; its columns: {', '.join(map(str, table.columns))}")
    frame = table[[by, x]].copy()
    frame["value"] = pd.to_numeric(table[y], errors="coerce")
    curves, bands, counts = [], {}, {}
    for label in dict.fromkeys(frame[by]):
        rows = frame[frame[by] == label]
        points = sorted(dict.fromkeys(rows[x]))
        stats = [mean_interval(rows.loc[rows[x] == p, "value"].to_numpy(float)) for p in points]
        xs = np.asarray(points, dtype=float)
        mean = np.array([m for m, _ in stats])
        half = np.array([w for _, w in stats])
        curves.append((str(label), xs, mean))
        bands[str(label)] = (xs, mean - half, mean + half)
        counts[str(label)] = int(rows.groupby(x)["value"].count().max()) if len(rows) else 0
    ylabel = ylabel or signal_label(y)
    for line in draw_curves(ax, curves, _unit(ylabel)):
        line.set_markevery(None)  # a marker on every grid point
        for member in group_members(line):
            xs, lo, hi = bands[member]
            if np.any(hi > lo):
                ax.fill_between(xs, lo, hi, color=line.get_color(), alpha=0.15, lw=0)
    ax.set_xlabel(xlabel or signal_label(x))
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if legend:
        n = max(counts.values(), default=0)
        title = f"mean ± {100 * CONFIDENCE:g} % interval (Student t), n ≤ {n}" if n > 1 else None
        ax.legend(fontsize="small", title=title, title_fontsize="small")
    return ax


def legend_below(fig: Figure, axes: Any, ncol: int = 2, target: Axes | None = None) -> None:
    """One legend for the figure, from the labels of ``axes`` (first seen wins): below the
    panels, or in the (empty) axes ``target``. Every controller of a coinciding group gets its
    own entry there; the group itself ("A = B") is noted in the figure's text under the
    legend, naming the panel (by its y label) where it occurs, since other panels may tell the
    same controllers apart: no note is drawn inside a panel, over its data."""
    import math

    from matplotlib.lines import Line2D

    handles: dict[str, Any] = {}
    notes: list[str] = []
    for ax in np.ravel(axes):
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            members = group_members(handle)
            if len(members) == 1:
                handles.setdefault(label, handle)
                continue
            panel = ax.get_ylabel().split(" [")[0] or ax.get_title() or "a panel"
            notes.append(f"{panel}: {label} (drawn as one line)")
            for m in members:
                handles.setdefault(m, Line2D([], [], lw=1.2, ms=5, **label_style(ax, m)))
        if ax.get_legend() is not None and ax.get_legend().get_title().get_text() == "drawn as one line":
            ax.get_legend().remove()
    import textwrap

    text = "\n".join(textwrap.fill(note, 150, subsequent_indent="    ") for note in notes)
    lines = text.count("\n") + 1 if text else 0
    if target is not None:
        target.axis("off")
        target.legend(list(handles.values()), list(handles), loc="upper center", fontsize="small", frameon=False)
        if text:
            target.text(0.5, 0.0, text, transform=target.transAxes, ha="center", va="bottom", fontsize="x-small",
                        wrap=True)  # fmt: skip
        fig.tight_layout()
        return
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize="small", frameon=False,
               bbox_to_anchor=(0.5, 0.017 * lines))  # fmt: skip
    if text:
        fig.text(0.5, 0.003, text, ha="center", va="bottom", fontsize="x-small")
    rows = math.ceil(len(handles) / ncol)
    fig.tight_layout(rect=(0.0, min(0.6, 0.03 * rows + 0.02 + 0.017 * lines), 1.0, 1.0))


# --------------------------------------------------------------------------- views of one run


def plot_space_time(result: Result, ax: Axes | None = None, *, cmap: str = "viridis") -> Axes:
    """Space–time diagram of the run: each vehicle's (front-bumper) position [m] against time
    [s], coloured by its speed [km/h] on one colour bar (the trajectory view of traffic flow
    theory, a shock wave a band of slow colour running back through the string; Treiber &
    Kesting, *Traffic Flow Dynamics*, 2013, ch. 2). A vehicle is drawn only while it is in
    the lane (:meth:`~cacc_mpc.result.Result.in_lane`: NaN before its entry and after it
    leaves), up to a collision (marked ×)."""
    from matplotlib.collections import LineCollection
    from matplotlib.colors import Normalize

    ax = _axes(ax)
    inside = result.in_lane()
    x = np.where(inside, result.position_m, np.nan)
    v = np.where(inside, result.speed_mps, np.nan) * KMH_PER_MPS
    finite = v[np.isfinite(v) & np.isfinite(x)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    norm = Normalize(lo, hi if hi > lo else lo + 1.0)
    t = result.time_s
    for i in range(result.n_vehicles):
        points = np.column_stack([t, x[i]])
        segments = np.stack([points[:-1], points[1:]], axis=1)
        keep = np.isfinite(segments).all(axis=(1, 2))
        speed = 0.5 * (v[i, :-1] + v[i, 1:])
        lines = LineCollection(segments[keep], cmap=cmap, norm=norm, lw=1.2 if i else 1.8, label=f"car {i}")
        lines.set_array(speed[keep])
        ax.add_collection(lines)
    for c in result.collisions:
        k = round(c.time_s / result.step_s)
        ax.plot([c.time_s], [result.position_m[c.follower, k]], "x", color="red", ms=9, mew=2)
    if np.isfinite(x).any():
        ax.set_xlim(float(t[0]), float(t[-1]))
        ax.set_ylim(float(np.nanmin(x)), float(np.nanmax(x)))
    ax.figure.colorbar(ax.collections[0], ax=ax, label="speed [km/h]")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position of the front bumper [m]")
    ax.grid(True, alpha=0.3)
    return ax


def plot_mpc_plan(result: Result, vehicle: int, times_s: Sequence[float], ax: Axes | None = None) -> Axes:
    """The plans car ``vehicle``'s controller had made at the instants ``times_s`` [s] (for
    each, the latest plan computed at or before it: :attr:`Result.plans`, recorded by
    ``simulate(..., record_plans=True)``) against what happened: the commanded and the actual
    acceleration [m/s²]. A plan is the predicted acceleration a_0 … a_N from its computation
    time on, its first move the command applied (:mod:`cacc_mpc.controllers.mpc.controller`);
    the actual acceleration follows the command through the plant's lag."""
    i = _vehicle(result, vehicle)
    plans = result.plans.get(i, ())
    if not plans:
        raise ConfigError(
            f"car {i} of {result.scenario_name} has no recorded plans: run simulate(..., record_plans=True) "
            f"with a planning controller (its controller: {result.controller_names[i]})"
        )
    times = [check_finite_time(t, result) for t in times_s]
    if not times:
        raise ConfigError("times_s must name at least one instant")
    starts = np.array([p.start_time_s for p in plans])
    ax = _axes(ax)
    chosen = []
    for t in times:
        k = int(np.searchsorted(starts, t + 1e-9, side="right")) - 1
        if k < 0:
            raise ConfigError(f"times_s: car {i} made its first plan at {starts[0]:g} s, after {t:g} s")
        chosen.append(plans[k])
    first = min(p.start_time_s for p in chosen)
    last = max(p.start_time_s + p.step_s * (len(p.accel_mps2) - 1) for p in chosen)
    span = (first - 0.1 * (last - first), last)
    keep = (result.time_s >= span[0]) & (result.time_s <= span[1])
    ax.plot(result.time_s[keep], result.accel_mps2[i, keep], color="black", lw=1.6, label="actual acceleration")
    ax.plot(result.time_s[keep], result.accel_cmd_mps2[i, keep], color="0.45", lw=1.0, ls="--",
            label="commanded acceleration")  # fmt: skip
    for n, plan in enumerate(chosen):
        grid = plan.start_time_s + plan.step_s * np.arange(len(plan.accel_mps2))
        colour = CAR_PALETTE[1 + n % (len(CAR_PALETTE) - 1)]
        ax.plot(grid, plan.accel_mps2, color=colour, ls=_DASHES[(n + 1) % len(_DASHES)],
                marker=_MARKERS[n % len(_MARKERS)], ms=4, lw=1.2,
                label=f"plan made at {plan.start_time_s:g} s ({len(plan.accel_mps2)} × {plan.step_s:g} s)")  # fmt: skip
    ax.set_xlabel("time [s]")
    ax.set_ylabel("acceleration [m/s²]")
    ax.grid(True, alpha=0.3)
    return ax


def check_finite_time(time_s: Any, result: Result) -> float:
    """``time_s`` as a float within the run's time axis, else a ConfigError naming it."""
    try:
        t = float(time_s)
    except (TypeError, ValueError):
        raise ConfigError(f"times_s must be numbers of seconds, got {time_s!r}") from None
    if not (math.isfinite(t) and result.time_s[0] <= t <= result.time_s[-1]):
        raise ConfigError(f"times_s must lie in [{result.time_s[0]:g}, {result.time_s[-1]:g}] s, got {time_s!r}")
    return t
