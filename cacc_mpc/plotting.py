"""Plots of :class:`~cacc_mpc.result.Result` objects. Each function takes one result or
several labelled ones and an optional ``ax`` (or ``fig``) and returns it; none calls
``plt.show()``. Every axis carries its unit."""

from __future__ import annotations

import zlib
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from . import metrics
from .constants import KMH_PER_MPS
from .errors import ConfigError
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


def plot_overview(result: Result, fig: Figure | None = None) -> Figure:
    """Speed [km/h], acceleration [m/s²] and gap [m] of every vehicle, stacked."""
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
    fig.suptitle(title + (f" — {hits}" if hits else ""))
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
"""(colour, line style, marker) of each controller label of the paper's comparison, the one
place that fixes them: ``"<controller> h=<time gap> s"`` as :func:`controller_label` writes it.
Style and marker differ from label to label, so that the lines can be told apart in a
grayscale print too. A bare controller name (a study's ``"cacc"``) takes the style of its
label in :data:`CONTROLLER_NAMES`; other labels get colour, style and marker from the
label's CRC-32 (the same in every figure)."""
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
"""Registered controller name → the label of :data:`CONTROLLER_STYLES` whose style it takes
(the paper's time gap of that controller): a study that varies h draws one controller in one
style whatever h."""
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


def controller_label(controller: str, time_gap_s: float) -> str:
    """``"acc h=1.1 s"``: the label :data:`CONTROLLER_STYLES` is keyed by."""
    return f"{controller} h={time_gap_s:g} s"


def controller_style(label: str) -> dict[str, Any]:
    """``color``, ``linestyle`` and ``marker`` of ``label``: :data:`CONTROLLER_STYLES`, a bare
    controller name by :data:`CONTROLLER_NAMES`, else from the label's CRC-32. The marker is
    what a line keeps in grayscale besides its dashes; draw it sparsely on long series
    (:func:`marker_every`)."""
    key = CONTROLLER_NAMES.get(label, label)
    if key in CONTROLLER_STYLES:
        color, dash, marker = CONTROLLER_STYLES[key]
    else:
        code = zlib.crc32(label.encode("utf-8"))
        color, dash = _PALETTE[code % len(_PALETTE)], _DASHES[(code // len(_PALETTE)) % len(_DASHES)]
        marker = _MARKERS[(code // (len(_PALETTE) * len(_DASHES))) % len(_MARKERS)]
    return {"color": color, "linestyle": dash, "marker": marker or "None"}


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


def draw_curves(ax: Axes, curves: Sequence[tuple[str, np.ndarray, np.ndarray]], unit: str = "") -> list[Any]:
    """Draw (label, x, y) curves in their :func:`controller_style`, each coinciding group once.

    Curves equal sample by sample get one line labelled "A = B"; curves whose largest
    difference is below :data:`SAME_CURVE_FRACTION` of the plotted range one line labelled
    "A ≈ B (≤ d unit)". Returns the lines drawn.
    """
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
        style = _distinct(controller_style(labels[0]), used)
        (line,) = ax.plot(x, y, label=text, lw=width, ms=5, markevery=marker_every(labels[0]), **style)
        if len(labels) > 1:  # read back by legend_below
            line.set_gid(_GROUP_GID + _GROUP_SEP.join(labels))
        lines.append(line)
    return lines


_GROUP_GID, _GROUP_SEP = "cacc-mpc-group:", "\x1f"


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
    if leader and items:
        res = items[0][1]
        keep = res.window_mask(window_s)
        curves.append((LEADER_LABEL, res.time_s[keep], _signal(res, signal)[0, keep] * scale))
    for label, res in items:
        keep = res.window_mask(window_s)
        curves.append((label, res.time_s[keep], _signal(res, signal)[_vehicle(res, vehicle), keep] * scale))
    ylabel = ylabel or signal_label(signal, scale)
    draw_curves(ax, curves, _unit(ylabel))
    for (label, res), (_, t, y) in zip(items, curves[1:] if leader and items else curves, strict=True):
        if res.collided and np.isfinite(y).any():  # the run stops there: mark where its line ends
            k = int(np.flatnonzero(np.isfinite(y))[-1])
            ax.plot([t[k]], [y[k]], "x", ms=9, mew=2, color=controller_style(label)["color"])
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
    curves = []
    for label, res in labelled(results):
        table = metrics.summarize(res, window_s=window_s)
        text = label + (" (collided: up to the collision)" if res.collided else "")
        curves.append((text, table["vehicle"].to_numpy(float), table[column].to_numpy(float)))
    ylabel = signal_label(column)
    for line in draw_curves(ax, curves, _unit(ylabel)):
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
    draw_curves(ax, curves, "m")
    lowest = min([float(np.nanmin(x)) for _, x, _ in curves if np.isfinite(x).any()] + [0.0])
    span = np.array([lowest, 0.0])
    for (rh, slope), owners in lines.items():
        text = f"switching line R = RH − T·Ṙ of {', '.join(owners)} (RH = {rh:.1f} m, T = {slope:.2f} s)"
        style = controller_style(owners[0])
        ax.plot(span, rh - slope * span, ls=":", lw=1.0, color=style["color"], marker=style["marker"], mfc="none",
                markevery=marker_every(text), label=text)  # fmt: skip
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
) -> Axes:
    """Traffic-flow capacity 3600·v/(d₀ + h·v + L_c) [vehicles/lane/h] against speed [km/h]
    (:func:`cacc_mpc.metrics.traffic_flow_capacity`), one line per (label, time gap h)."""
    ax = _axes(ax)
    speeds = np.linspace(0.0, 150.0, 301) if speeds_kmh is None else np.asarray(speeds_kmh, dtype=float)
    curves = [
        (label, speeds, np.asarray(metrics.traffic_flow_capacity(speeds / KMH_PER_MPS, h, standstill_gap_m)))
        for label, h in time_gaps_s.items()
    ]
    draw_curves(ax, curves, "veh/h")
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("traffic-flow capacity [vehicles/lane/h]")
    ax.grid(True, alpha=0.3)
    return ax


def plot_table(
    table: Any,
    x: str,
    y: str,
    ax: Axes | None = None,
    *,
    by: str = "controller",
    xlabel: str | None = None,
    ylabel: str | None = None,
) -> Axes:
    """Column ``y`` of a table (a sweep's, :func:`cacc_mpc.studies.sweep`) against column
    ``x``, one line per value of ``by`` in that value's :func:`controller_style` (a marker on
    every point), the mean over the other columns (seeds, a grid name held) where a pair
    (``by``, ``x``) has several rows. The axis labels default to :func:`signal_label`."""
    import pandas as pd

    ax = _axes(ax)
    for name in (x, y, by):
        if name not in table.columns:
            raise ConfigError(f"table has no column {name!r}; its columns: {', '.join(map(str, table.columns))}")
    frame = table[[by, x]].copy()
    frame["value"] = pd.to_numeric(table[y], errors="coerce")
    means = frame.groupby([by, x], sort=False)["value"].mean()
    curves = []
    for label in dict.fromkeys(frame[by]):
        line = means.loc[label].sort_index()
        curves.append((str(label), line.index.to_numpy(float), line.to_numpy(float)))
    ylabel = ylabel or signal_label(y)
    for line in draw_curves(ax, curves, _unit(ylabel)):
        line.set_markevery(None)  # a marker on every grid point
    ax.set_xlabel(xlabel or signal_label(x))
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    return ax


def legend_below(fig: Figure, axes: Any, ncol: int = 2, target: Axes | None = None) -> None:
    """One legend for the figure, from the labels of ``axes`` (first seen wins): below the
    panels, or in the (empty) axes ``target``. Every controller of a coinciding group gets its
    own entry there; the group itself ("A = B") is noted in a small legend of the panel where
    it occurs, since other panels may tell the same controllers apart."""
    import math

    from matplotlib.lines import Line2D

    handles: dict[str, Any] = {}
    for ax in np.ravel(axes):
        groups = []
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            members = group_members(handle)
            if len(members) == 1:
                handles.setdefault(label, handle)
                continue
            groups.append((handle, label))
            for m in members:
                handles.setdefault(m, Line2D([], [], lw=1.2, ms=5, **controller_style(m)))
        if groups:
            ax.legend(*zip(*groups, strict=True), fontsize="x-small", title="drawn as one line",
                      title_fontsize="x-small", loc="best")  # fmt: skip
    if target is not None:
        target.axis("off")
        target.legend(list(handles.values()), list(handles), loc="center", fontsize="small", frameon=False)
        fig.tight_layout()
        return
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=ncol, fontsize="small", frameon=False)
    rows = math.ceil(len(handles) / ncol)
    fig.tight_layout(rect=(0.0, min(0.5, 0.03 * rows + 0.02), 1.0, 1.0))
