"""What a study records of each run: named metrics over every follower, or a callable.

The named metrics (:data:`METRICS`) are computed from :mod:`cacc_mpc.metrics` over the
followers of one run (the leader is left out) in the study's window (None: the whole run):

==================================  =====================================================================
``collided``                        any follower hit the vehicle ahead (bool)
``n_collisions``                    number of collisions
``first_collision_s``               time of the first collision [s] (NaN without)
``min_gap_m``                       smallest bumper gap of any follower [m] (the worst follower)
``min_gap_vehicle``                 the follower with that gap (vehicle index, leader = 0)
``max_ttc_inv_1ps``                 largest closing TTC⁻¹ = (v − v_ahead)/gap of any follower [1/s]
``min_ttc_s``                       1/``max_ttc_inv_1ps`` [s] (inf when no follower ever closes in)
``max_decel_mps2``                  largest deceleration of any follower, positive [m/s²]
``rms_accel_mps2``                  largest RMS acceleration of any follower [m/s²] (worst comfort)
``rms_accel_last_mps2``             RMS acceleration of the last follower [m/s²] (the paper's 8th car)
``rms_jerk_mps3``                   largest RMS jerk of any follower [m/s³]
``min_spacing_error_m``             most negative gap − (d_min + h·v) of any follower [m]
``string_gain_l2_max``              largest L2 acceleration string gain over the followers [–]
``string_gain_linf_max``            largest L∞ acceleration string gain over the followers [–]
``string_gain_l2_max_from_car2``    the same as ``string_gain_l2_max`` over followers 2 … n (NaN
                                    with one follower): in the paper's runs the first follows
                                    a lag-free imposed leader, so its gain is not that of a
                                    string of identical vehicles
``string_gain_linf_max_from_car2``  the same for the L∞ gain
``tfc_vph``                         traffic-flow capacity 3600·v/(h·v + d_min + L) of the first
                                    follower's h, d_min and length at the leader's mean speed in the
                                    window [vehicles/lane/h] (paper, eq. lane_capac2)
==================================  =====================================================================

A string gain > 1 means the disturbance grows along the string (string instability); the
gains use :func:`cacc_mpc.metrics.string_gain`, so a follower's gain is its norm over its
predecessor's.

A *metric spec* is what ``sweep(metrics=...)`` accepts: None (all of :data:`METRICS`), a list
of names and/or callables, or one callable. A callable takes the
:class:`~cacc_mpc.result.Result` and returns a dict of scalars (its keys become columns).
"""

from __future__ import annotations

import contextlib
import dataclasses
import enum
import functools
import hashlib
import json
import math
import types
import warnings
from collections.abc import Callable, Iterable, Sequence
from typing import Any

import numpy as np

from .. import metrics
from ..errors import ConfigError
from ..result import Result

Window = tuple[float, float] | None
MetricFunction = Callable[[Result], dict[str, Any]]

METRICS: tuple[str, ...] = (
    "collided",
    "n_collisions",
    "first_collision_s",
    "min_gap_m",
    "min_gap_vehicle",
    "max_ttc_inv_1ps",
    "min_ttc_s",
    "max_decel_mps2",
    "rms_accel_mps2",
    "rms_accel_last_mps2",
    "rms_jerk_mps3",
    "min_spacing_error_m",
    "string_gain_l2_max",
    "string_gain_linf_max",
    "string_gain_l2_max_from_car2",
    "string_gain_linf_max_from_car2",
    "tfc_vph",
)
"""The named metrics, in their column order (see the module docstring for units)."""


def _max_finite(values: np.ndarray) -> float:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.max()) if x.size else math.nan


def default_metrics(result: Result, window_s: Window = None) -> dict[str, Any]:
    """Every metric of :data:`METRICS` of one run (see the module docstring)."""
    table = metrics.summarize(result, window_s=window_s)
    followers = table.iloc[1:]
    gap_vehicle, min_gap = metrics.worst_follower(table, "min_gap_m")
    _, max_ttc_inv = metrics.worst_follower(table, "max_ttc_inv_1ps", largest=True)
    _, max_decel = metrics.worst_follower(table, "max_decel_mps2", largest=True)
    _, rms_accel = metrics.worst_follower(table, "rms_accel_mps2", largest=True)
    _, rms_jerk = metrics.worst_follower(table, "rms_jerk_mps3", largest=True)
    _, min_err = metrics.worst_follower(table, "min_spacing_error_m")
    if math.isnan(max_ttc_inv):
        min_ttc = math.nan
    else:
        min_ttc = 1.0 / max_ttc_inv if max_ttc_inv > 0.0 else math.inf
    with np.errstate(divide="ignore", invalid="ignore"):
        l2 = metrics.string_gain(result, norm="l2", window_s=window_s)
        linf = metrics.string_gain(result, norm="linf", window_s=window_s)
    mask = result.window_mask(window_s)
    lead_speed = result.speed_mps[0, mask]
    lead_speed = lead_speed[np.isfinite(lead_speed)]
    h = float(result.time_gap_s[1])
    d0 = float(result.standstill_gap_m[1])
    if lead_speed.size and math.isfinite(h) and math.isfinite(d0):
        tfc = float(metrics.traffic_flow_capacity(float(np.mean(lead_speed)), h, d0, float(result.vehicle_length_m[1])))
    else:
        tfc = math.nan
    return {
        "collided": bool(result.collided),
        "n_collisions": len(result.collisions),
        "first_collision_s": min((c.time_s for c in result.collisions), default=math.nan),
        "min_gap_m": min_gap,
        "min_gap_vehicle": gap_vehicle,
        "max_ttc_inv_1ps": max_ttc_inv,
        "min_ttc_s": min_ttc,
        "max_decel_mps2": max_decel,
        "rms_accel_mps2": rms_accel,
        "rms_accel_last_mps2": float(followers["rms_accel_mps2"].iloc[-1]),
        "rms_jerk_mps3": rms_jerk,
        "min_spacing_error_m": min_err,
        "string_gain_l2_max": _max_finite(l2),
        "string_gain_linf_max": _max_finite(linf),
        "string_gain_l2_max_from_car2": _max_finite(l2[1:]),
        "string_gain_linf_max_from_car2": _max_finite(linf[1:]),
        "tfc_vph": tfc,
    }


class MetricContractError(ConfigError):
    """A metric callable broke its contract (a dict of scalars under names of its own): the
    sweep stops at once, with or without a cache, since every other run would break it too."""


NAMED_TYPES: dict[str, type | tuple[type, ...]] = {"collided": bool, "n_collisions": int, "min_gap_vehicle": int}
"""The type of each named metric that is not a float (a bool is an int too: the integer ones
and the float ones are checked to be no bool by :meth:`MetricSpec.fits`)."""

SCALAR_TYPES = (type(None), bool, int, float, str)
"""What a metric value may be (after NumPy scalars become Python ones): what a table cell,
a CSV field and a JSON cache record all hold as they are."""


def _plain(value: Any) -> Any:
    """NumPy scalars (and 0-d arrays) as Python scalars (for JSON and for equal tables)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray) and value.ndim == 0:
        return value.item()
    return value


def check_window(window_s: Any) -> Window:
    """``window_s`` as (start_s, end_s) floats with 0 <= start < end, finite; None stays None."""
    if window_s is None:
        return None
    form = "window_s must be None or (start_s, end_s), two finite numbers of seconds with 0 <= start < end"
    if isinstance(window_s, str | bytes) or not isinstance(window_s, Sequence | np.ndarray) or len(window_s) != 2:
        raise ConfigError(f"{form}, got {window_s!r}")
    bounds = []
    for what, v in zip(("start", "end"), window_s, strict=True):
        if isinstance(v, bool | np.bool_) or not isinstance(v, int | float | np.integer | np.floating):
            raise ConfigError(f"{form}; the {what} is {v!r} ({type(v).__name__})")
        bounds.append(float(v))
    if not all(math.isfinite(b) for b in bounds) or not 0.0 <= bounds[0] < bounds[1]:
        raise ConfigError(f"{form}, got {window_s!r}")
    return bounds[0], bounds[1]


# --- the cache key of a callable -----------------------------------------------------------


class Unkeyable(Exception):
    """A value that has no text stable across processes (its repr holds a memory address)."""


def _code_key(code: types.CodeType) -> list[Any]:
    """What a code object computes: its bytecode, constants (nested code recursed), names."""
    consts = [_code_key(c) if isinstance(c, types.CodeType) else stable_key(c) for c in code.co_consts]
    return ["code", code.co_code.hex(), consts, list(code.co_names), list(code.co_varnames), code.co_argcount]


def _function_key(fn: types.FunctionType, depth: int) -> list[Any]:
    cells = []
    for cell in fn.__closure__ or ():
        try:
            cells.append(stable_key(cell.cell_contents, depth + 1))
        except ValueError:  # an empty cell (a name bound later)
            cells.append("<empty>")
    return [
        "function",
        f"{fn.__module__}.{fn.__qualname__}",
        _code_key(fn.__code__),
        stable_key(fn.__defaults__, depth + 1),
        stable_key(fn.__kwdefaults__, depth + 1),
        cells,
        _module_data_key(fn, depth),
    ]


def _is_data(value: Any) -> bool:
    """Module-level data, as opposed to code: anything but a module and a callable (functions,
    classes, ufuncs, callable instances: helpers, keyed by the name the caller's code holds)."""
    return not isinstance(value, types.ModuleType) and not callable(value)


def _names(code: types.CodeType) -> list[str]:
    """The global and attribute names ``code`` and the code nested in it (lambdas,
    comprehensions, inner functions) use, each once, in order."""
    names = dict.fromkeys(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names.update(dict.fromkeys(_names(const)))
    return list(names)


def _module_data_key(fn: types.FunctionType, depth: int) -> dict[str, Any]:
    """The keys of the module-level data ``fn`` reads: every global of its module it names
    (``LIMITS``), and every attribute of a module it names that the code also names
    (``settings.TABLE``: ``settings`` is a global, ``TABLE`` an attribute name in the code).
    Lists, dicts, sets and arrays are keyed by value like scalars. A global of its own module
    that cannot be keyed raises :class:`Unkeyable`, so the callable is refused rather than
    keyed without it; a module attribute that cannot be keyed (process state such as
    ``os.environ``, ``sys.stdout``) is left out."""
    names = _names(fn.__code__)
    used: dict[str, Any] = {}
    modules = []
    for name in names:
        if name not in fn.__globals__:
            continue  # an attribute name or a builtin
        value = fn.__globals__[name]
        if isinstance(value, types.ModuleType):
            modules.append((name, value))
        elif _is_data(value):
            try:
                used[name] = stable_key(value, depth + 1)
            except Unkeyable as err:
                raise Unkeyable(f"module-level {name!r}, {err}") from None
    for module_name, module in modules:
        for name in names:
            with warnings.catch_warnings():  # a deprecated module attribute warns when read
                warnings.simplefilter("ignore")
                try:
                    value = getattr(module, name, None)
                except Exception:  # a module's __getattr__ may raise anything
                    value = None
            if name != module_name and value is not None and _is_data(value):
                # process state such as os.environ or sys.stdout has no key: left out
                with contextlib.suppress(Unkeyable):
                    used[f"{module_name}.{name}"] = stable_key(value, depth + 1)
    return used


def stable_key(value: Any, depth: int = 0) -> Any:
    """A JSON-able description of ``value`` that is equal in every process exactly when the
    value computes the same: plain data by value, NumPy arrays by dtype, shape and bytes,
    functions by code, defaults, closure values and the module-level data they read,
    ``functools.partial`` by function and arguments, bound methods by function and instance,
    callable instances by class and attributes. Raises :class:`Unkeyable` for anything else
    whose repr is not stable (one holding a memory address)."""
    if depth > 20:
        raise Unkeyable(f"{type(value).__name__} nested more than 20 levels deep")
    if value is None or isinstance(value, bool | int | str):
        return [type(value).__name__, value]
    if isinstance(value, float):
        return ["float", repr(value)]
    if isinstance(value, bytes):
        return ["bytes", hashlib.sha256(value).hexdigest()]
    if isinstance(value, np.ndarray):
        if value.dtype == object:
            return ["ndarray", [stable_key(v, depth + 1) for v in value.ravel().tolist()], list(value.shape)]
        return ["ndarray", str(value.dtype), list(value.shape), hashlib.sha256(value.tobytes()).hexdigest()]
    if isinstance(value, np.generic):
        return stable_key(value.item(), depth + 1)
    if isinstance(value, list | tuple):
        return [type(value).__name__, [stable_key(v, depth + 1) for v in value]]
    if isinstance(value, set | frozenset):
        items = [stable_key(v, depth + 1) for v in value]
        return [type(value).__name__, sorted(items, key=repr)]
    if isinstance(value, dict):
        items = [[stable_key(k, depth + 1), stable_key(v, depth + 1)] for k, v in value.items()]
        return ["dict", sorted(items, key=repr)]
    if isinstance(value, functools.partial):
        return [
            "partial",
            stable_key(value.func, depth + 1),
            stable_key(value.args, depth + 1),
            stable_key(value.keywords, depth + 1),
        ]
    if isinstance(value, types.FunctionType):
        return _function_key(value, depth)
    if isinstance(value, types.MethodType):
        return ["method", stable_key(value.__func__, depth + 1), stable_key(value.__self__, depth + 1)]
    if isinstance(value, type | types.ModuleType | types.BuiltinFunctionType):
        return [
            type(value).__name__,
            f"{getattr(value, '__module__', '')}.{getattr(value, '__qualname__', value.__name__)}",
        ]
    if isinstance(value, enum.Enum):
        return ["enum", f"{type(value).__module__}.{type(value).__qualname__}", value.name]
    text = repr(value)
    if dataclasses.is_dataclass(value) and " at 0x" not in text:
        return ["dataclass", f"{type(value).__module__}.{type(value).__qualname__}", text]
    if callable(value) and hasattr(value, "__dict__"):  # an instance with __call__
        cls = type(value)
        return [
            "callable",
            stable_key(cls, depth + 1),
            stable_key(cls.__call__, depth + 1),
            stable_key(dict(vars(value)), depth + 1),
        ]
    raise Unkeyable(f"{text[:80]} ({type(value).__name__})")


class MetricSpec:
    """A normalised metric spec: the named metrics and the callables, in order.

    Picklable when its callables are (module-level functions; the ``dask`` executor also
    sends lambdas and closures). :meth:`key` identifies it in the cache: the names, the
    window and each callable's :func:`stable_key` (its code, defaults, closure values, the
    module-level data it reads, a ``functools.partial``'s arguments), hashed, so that two
    closures over different values never share a cached number and a partial resumes in a
    new process. ``reserved`` are the table's other columns (grid names, ``seed``,
    ``status`` …), which no metric may write.
    """

    def __init__(self, spec: Any = None, window_s: Window = None, reserved: Iterable[str] = ()) -> None:
        self.window_s: Window = check_window(window_s)
        self.reserved: frozenset[str] = frozenset(reserved)
        if spec is None:
            items: Sequence[Any] = list(METRICS)
        elif callable(spec) or isinstance(spec, str):
            items = [spec]
        elif isinstance(spec, Iterable):
            items = list(spec)
        else:
            raise ConfigError(f"metrics must be None, a metric name, a callable or a list of them, got {spec!r}")
        self.names: list[str] = []
        self.functions: list[MetricFunction] = []
        for item in items:
            if isinstance(item, str):
                if item not in METRICS:
                    raise ConfigError(f"unknown metric {item!r}; named metrics: {', '.join(METRICS)}")
                if item not in self.names:
                    self.names.append(item)
            elif callable(item):
                self.functions.append(item)
            else:
                raise ConfigError(f"metrics must be names of {METRICS} or callables(result) -> dict, got {item!r}")
        if not self.names and not self.functions:
            raise ConfigError("metrics is empty")
        clash = sorted(set(self.names) & self.reserved)
        if clash:
            raise ConfigError(f"metric(s) {clash} would overwrite the table's column(s) of the same name")

    def key(self) -> str:
        """Text that changes when what the spec computes can change; a
        :class:`~cacc_mpc.ConfigError` naming the callable when one cannot be keyed (so its
        runs are not cached under a key that may serve another callable's numbers)."""
        parts = [f"names={self.names}", f"window_s={self.window_s}"]
        for fn in self.functions:
            name = _name(fn, qualified=True)
            try:
                described = json.dumps(stable_key(fn), sort_keys=True)
            except Unkeyable as err:
                raise ConfigError(
                    f"metric callable {name} cannot be keyed for the run cache: it holds {err}; pass "
                    "cache_dir=None, or use a module-level function or a functools.partial of plain values"
                ) from None
            parts.append(f"{name}:{hashlib.sha256(described.encode()).hexdigest()[:24]}")
        return "; ".join(parts)

    def fits(self, status: str, values: dict[str, Any]) -> bool:
        """Whether a cached record's ``values`` (of a run of ``status``) are what this spec
        computes: none for an ``"error"`` run (its metrics are NaN); else every named metric,
        each of its type (``collided`` a bool, ``n_collisions`` and ``min_gap_vehicle``
        integers, the others numbers; never text), no column of the table's others and,
        without callables, no column beyond the named metrics. The columns a callable returns
        cannot be known before it runs, so a spec with callables accepts other columns."""
        if status == "error":
            return not values
        if any(name in self.reserved for name in values):
            return False
        if not self.functions and not values.keys() <= set(self.names):
            return False
        for name in self.names:
            expected, value = NAMED_TYPES.get(name, (int, float)), values.get(name, "missing")
            if not isinstance(value, expected) or (isinstance(value, bool) and expected is not bool):
                return False
        return True

    def _check_values(self, fn: Any, values: Any, out: dict[str, Any]) -> dict[str, Any]:
        if not isinstance(values, dict):
            raise MetricContractError(
                f"metric callable {_name(fn)} must return a dict of scalars, got {type(values).__name__}"
            )
        checked: dict[str, Any] = {}
        for k, v in values.items():
            column, value = str(k), _plain(v)
            if column in self.reserved or column in out or column in checked:
                what = "a column of the table" if column in self.reserved else "a metric already computed"
                raise MetricContractError(f"metric callable {_name(fn)} returned {column!r}, {what}; rename it")
            if not isinstance(value, SCALAR_TYPES):
                raise MetricContractError(
                    f"metric callable {_name(fn)} returned {column!r} = {type(v).__name__} "
                    f"{repr(v)[:60]}; a metric value must be a scalar (None, bool, int, float or str)"
                )
            checked[column] = value
        return checked

    def compute(self, result: Result) -> dict[str, Any]:
        """The metrics of one run, named ones first, then each callable's dict in order.

        Raises :class:`MetricContractError` when a callable returns something other than a
        dict of scalars, or a name already taken."""
        out: dict[str, Any] = {}
        if self.names:
            every = default_metrics(result, self.window_s)
            out.update({n: _plain(every[n]) for n in self.names})
        for fn in self.functions:
            out.update(self._check_values(fn, fn(result), out))
        return out


def _name(fn: Any, qualified: bool = False) -> str:
    """The name of a metric callable: a function's (module-)qualified name, ``partial(…)`` of
    its function, an instance's class."""
    if isinstance(fn, functools.partial):
        return f"partial({_name(fn.func, qualified)})"
    qualname = getattr(fn, "__qualname__", None) or type(fn).__qualname__
    module = getattr(fn, "__module__", None) or type(fn).__module__
    return f"{module}.{qualname}" if qualified else str(qualname)
