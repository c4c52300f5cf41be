"""Grid names of a parameter study and how they turn into scenarios.

A study's grid maps *names* to lists of values. A name is one of

- a parameter of the scenario factory (``time_gap_s``, ``mu``, ``controller``,
  ``period_s``, ``n_vehicles``, …), passed to the factory, so that what the factory derives
  from it (the initial gaps from the time gap, say) stays consistent;
- a dotted path into the built :class:`~cacc_mpc.scenario.Scenario`: a top-level field
  (``duration_s``, ``step_s``) or a field of a nested config at any depth
  (``channel.latency_mean_s``, ``road.mu``, ``radar.dropout_probability``,
  ``leader.profile.amplitude_mps``), or a nested config as a whole (``channel``);
- ``controller.<field>``, ``plant.<field>`` and ``vehicle.<field>``: a field of every
  follower's controller config, plant config or :class:`~cacc_mpc.scenario.VehicleSpec`;
- a derived name of :data:`DERIVED`: ``channel.latency_s`` sets the scenario channel's mean
  latency with :meth:`~cacc_mpc.channel.ChannelConfig.with_latency`, which scales std, minimum
  and maximum with it (``channel.latency_mean_s`` moves the mean alone, inside the
  distribution's fixed bounds, so 0.1 s fails against the default maximum of 60 ms).

Dotted names are applied in the grid's order with :func:`dataclasses.replace` on the frozen
configs, so every changed config and the scenario validate themselves again
(``__post_init__``). A number given for a float field is stored as a float (and an integral
float for an int field as an int), so that ``1`` and ``1.0`` name the same scenario.

Also here: :func:`parse_values`, the command line's value syntax (``a:b:c`` or a comma list).
"""

from __future__ import annotations

import dataclasses
import inspect
import itertools
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from ..controllers.base import ControllerConfig, controller_config
from ..errors import CaccError, ConfigError, did_you_mean
from ..scenario import Scenario, VehicleSpec

ScenarioSource = Scenario | Callable[..., Scenario]
"""A study's scenario: a built :class:`Scenario` or a factory returning one."""

PER_FOLLOWER = {"controller": "controller", "plant": "plant", "vehicle": None}
"""Prefixes that apply to every follower: the VehicleSpec field they address (None: the
VehicleSpec itself)."""
_EXCLUDED_TOP = {"followers", "seed"}
"""Scenario fields that are not grid names: the followers are addressed through the prefixes
above, the seed through ``seeds``."""


def _scaled_latency(scenario: Scenario, value: Any) -> Scenario:
    return dataclasses.replace(scenario, channel=scenario.channel.with_latency(value))


DERIVED: dict[str, Callable[[Scenario, Any], Scenario]] = {"channel.latency_s": _scaled_latency}
"""Grid names that are not a field but set several at once: name → f(scenario, value). The
per-link overrides (``Scenario.link_channels``) keep their own latency."""


def factory_parameters(factory: Callable[..., Scenario]) -> list[str]:
    """The named parameters of a scenario factory (its ``**kwargs`` left out)."""
    params = inspect.signature(factory).parameters.values()
    return [p.name for p in params if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)]


def _is_config(value: Any) -> bool:
    return dataclasses.is_dataclass(value) and not isinstance(value, type)


def _config_paths(obj: Any, prefix: str, depth: int = 0) -> list[str]:
    """Every field path of the dataclass ``obj`` under ``prefix``, nested configs recursed."""
    out: list[str] = []
    for f in dataclasses.fields(obj):
        path = f"{prefix}.{f.name}" if prefix else f.name
        out.append(path)
        value = getattr(obj, f.name)
        if _is_config(value) and depth < 4:
            out.extend(_config_paths(value, path, depth + 1))
    return out


def scenario_names(scenario: Scenario) -> set[str]:
    """The dotted grid names that apply to the built ``scenario`` (see the module docstring)."""
    names = {p for p in _config_paths(scenario, "") if p.split(".")[0] not in _EXCLUDED_TOP}
    names.discard("name")
    names.update(DERIVED)
    for follower in scenario.followers:
        names.add("controller")
        names.update(_config_paths(follower.controller, "controller"))
        names.add("plant")
        if _is_config(follower.plant):
            names.update(_config_paths(follower.plant, "plant"))
        names.update(
            f"vehicle.{f.name}"
            for f in dataclasses.fields(VehicleSpec)
            if not _is_config(getattr(follower, f.name)) and f.name not in ("controller", "plant")
        )
    return names


def _coerce(current: Any, value: Any) -> Any:
    """``value`` as the type of the field it replaces where both are plain numbers."""
    if isinstance(value, bool) or isinstance(current, bool):
        return value
    if isinstance(current, float) and isinstance(value, int):
        return float(value)
    if isinstance(current, int) and isinstance(value, float) and value.is_integer():
        return int(value)
    return value


def _replace_path(obj: Any, path: Sequence[str], value: Any, full_name: str) -> Any:
    """A copy of the config ``obj`` with the field at ``path`` set to ``value``."""
    head = path[0]
    if not _is_config(obj) or head not in {f.name for f in dataclasses.fields(obj)}:
        known = sorted(f.name for f in dataclasses.fields(obj)) if _is_config(obj) else []
        raise ConfigError(
            f"grid name {full_name!r} does not apply to {type(obj).__name__} (fields: {', '.join(known) or 'none'})"
        )
    current = getattr(obj, head)
    new = _coerce(current, value) if len(path) == 1 else _replace_path(current, path[1:], value, full_name)
    if isinstance(obj, ControllerConfig):
        return obj.replace(**{head: new})
    return dataclasses.replace(obj, **{head: new})


def _named_config(target: str, value: Any) -> Any:
    """A registered controller or plant name as its config; anything else unchanged."""
    if not isinstance(value, str):
        return value
    if target == "controller":
        return controller_config(value)
    from ..plants import plant_config

    return plant_config(value)


def apply_name(scenario: Scenario, name: str, value: Any) -> Scenario:
    """``scenario`` with the grid name ``name`` set to ``value`` (dotted names only)."""
    if name in DERIVED:
        return DERIVED[name](scenario, value)
    parts = name.split(".")
    if parts[0] in PER_FOLLOWER:
        target = PER_FOLLOWER[parts[0]]
        followers: list[VehicleSpec] = []
        for f in scenario.followers:
            changes: dict[str, Any]
            if target is None:
                followers.append(_replace_path(f, parts[1:], value, name))
            elif len(parts) == 1:
                new = _named_config(target, value)
                changes = {target: new}
                followers.append(dataclasses.replace(f, **changes))
            else:
                changes = {target: _replace_path(getattr(f, target), parts[1:], value, name)}
                followers.append(dataclasses.replace(f, **changes))
        return dataclasses.replace(scenario, followers=tuple(followers))
    return _replace_path(scenario, parts, value, name)


def names_summary(names: Iterable[str]) -> str:
    """A short list of grid names: the undotted ones, then each dotted group as
    ``prefix.* (n fields)`` (``controller.* (22 fields)``), so an error stays a line."""
    names = sorted(set(names))
    groups: dict[str, int] = {}
    for name in names:
        if "." in name:
            prefix = name.split(".", 1)[0]
            groups[prefix] = groups.get(prefix, 0) + 1
    plain = [n for n in names if "." not in n]
    return ", ".join(plain) + "; and the fields " + ", ".join(f"{p}.* ({n})" for p, n in groups.items())


class GridSpec:
    """A validated grid over a scenario or a factory.

    ``names`` keep the grid's order; :meth:`points` yields one dict per grid point in
    :func:`itertools.product` order (the first name varies slowest) and :meth:`resolve`
    builds the scenario of a point and seed.
    """

    def __init__(self, scenario: ScenarioSource, grid: Mapping[str, Iterable[Any]]) -> None:
        if not isinstance(grid, Mapping):
            raise ConfigError(f"grid must map names to lists of values, got {type(grid).__name__}")
        self.scenario = scenario
        self.values: dict[str, list[Any]] = {}
        for name, values in grid.items():
            if not isinstance(name, str):
                raise ConfigError(f"grid names must be strings, got {name!r}")
            if isinstance(values, str | bytes) or not isinstance(values, Iterable):
                raise ConfigError(f"grid[{name!r}] must be a list of values, got {values!r}")
            listed = [v.item() if isinstance(v, np.generic) else v for v in values]  # NumPy → Python scalars
            if not listed:
                raise ConfigError(f"grid[{name!r}] is empty")
            self.values[name] = listed
        if isinstance(scenario, Scenario):
            self.factory_names: list[str] = []
        elif callable(scenario):
            self.factory_names = factory_parameters(scenario)
        else:
            raise ConfigError(f"scenario must be a Scenario or a scenario factory, got {scenario!r}")
        if "seed" in self.values:
            raise ConfigError("grid name 'seed' is not allowed: pass seeds=... instead")
        self.valid_names = self._valid_names()
        unknown = [n for n in self.values if n not in self.valid_names]
        if unknown:
            raise ConfigError(
                f"unknown grid name(s) {', '.join(map(repr, unknown))}{did_you_mean(unknown[0], self.valid_names)}; "
                f"valid names ({len(self.valid_names)}): {names_summary(self.valid_names)} "
                "(GridSpec(scenario, {}).valid_names lists every one)"
            )

    @property
    def names(self) -> list[str]:
        return list(self.values)

    def _base_scenarios(self) -> list[Scenario]:
        if isinstance(self.scenario, Scenario):
            return [self.scenario]
        # one base scenario per controller and plant in the grid (they decide their fields)
        deciding = [n for n in ("controller", "plant") if n in self.factory_names and n in self.values]
        kwargs_list = [
            dict(zip(deciding, combo, strict=True)) for combo in itertools.product(*(self.values[n] for n in deciding))
        ]
        return [self.build(kwargs) for kwargs in kwargs_list]

    def build(self, kwargs: Mapping[str, Any]) -> Scenario:
        """The factory's scenario of ``kwargs``; a :class:`ConfigError` naming the factory when
        it raises or returns anything but a :class:`Scenario`."""
        factory = self.scenario
        if isinstance(factory, Scenario):  # a built scenario takes no factory arguments
            return factory
        name = getattr(factory, "__qualname__", None) or getattr(getattr(factory, "func", None), "__qualname__", None)
        what = f"scenario factory {name or repr(factory)[:60]} with {dict(kwargs)}"
        try:
            built = factory(**kwargs)
        except CaccError as err:
            raise ConfigError(f"{what}: {err}") from None
        except Exception as err:  # the factory's own bug or a parameter it cannot take
            raise ConfigError(f"{what} raised {type(err).__name__}: {err}") from None
        if not isinstance(built, Scenario):
            raise ConfigError(
                f"scenario: the {what} returned {type(built).__name__} {repr(built)[:60]}, not a Scenario"
            )
        return built

    def _valid_names(self) -> set[str]:
        names = set(self.factory_names)
        for base in self._base_scenarios():
            names |= scenario_names(base)
        return names

    def points(self) -> list[dict[str, Any]]:
        """Every grid point, first name slowest."""
        keys = list(self.values)
        return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*self.values.values())]

    def resolve(self, point: Mapping[str, Any], seed: int) -> Scenario:
        """The scenario of ``point`` with ``seed``: factory parameters passed to the factory,
        then the dotted names replaced in grid order. Raises :class:`ConfigError` (naming the
        point) when a value is not valid."""
        try:
            if isinstance(self.scenario, Scenario):
                sc = self.scenario
            else:
                sc = self.build({n: v for n, v in point.items() if n in self.factory_names})
            for name, value in point.items():
                if name not in self.factory_names:
                    sc = apply_name(sc, name, value)
            return dataclasses.replace(sc, seed=seed)
        except CaccError as err:
            raise ConfigError(f"grid point {dict(point)} (seed {seed}): {err}") from None


# --- the command line's value syntax ------------------------------------------------------

_INT = re.compile(r"^[+-]?\d+$")


def parse_scalar(text: str) -> Any:
    """``"3"`` → 3, ``"0.5"`` → 0.5, ``"true"``/``"false"`` → bool, ``"none"`` → None,
    anything else the string itself (a controller name, a loss model)."""
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    if low == "none":
        return None
    if _INT.match(t):
        return int(t)
    try:
        return float(t)
    except ValueError:
        return t


def parse_values(text: str, option: str = "--grid") -> list[Any]:
    """Values of one command-line grid entry.

    ``a:b:c`` is start:stop:step with stop included (within 1e-9 of a step), values rounded
    to 10 decimals (``0.3:1.2:0.1`` gives 0.3, 0.4, …, 1.2); ``a:b`` steps by 1; all-integer
    bounds give ints. Otherwise a comma list of scalars (:func:`parse_scalar`). Bad syntax
    raises :class:`ConfigError` naming ``option`` and the text.
    """
    t = text.strip()
    if not t:
        raise ConfigError(f"{option} {text!r}: no values")
    if ":" in t:
        parts = t.split(":")
        if len(parts) not in (2, 3):
            raise ConfigError(f"{option} {text!r}: a range is start:stop or start:stop:step")
        nums = [parse_scalar(p) for p in parts]
        if not all(isinstance(x, int | float) and not isinstance(x, bool) for x in nums):
            raise ConfigError(f"{option} {text!r}: start, stop and step must be numbers")
        start, stop = nums[0], nums[1]
        step = nums[2] if len(nums) == 3 else 1
        if not all(math.isfinite(x) for x in (start, stop, step)):
            raise ConfigError(f"{option} {text!r}: start, stop and step must be finite")
        if step <= 0:
            raise ConfigError(f"{option} {text!r}: step must be > 0, got {step}")
        if stop < start:
            raise ConfigError(f"{option} {text!r}: stop {stop} is below start {start}")
        count = math.floor((stop - start) / step + 1e-9) + 1
        if count > 100_000:
            raise ConfigError(f"{option} {text!r}: {count} values is too many")
        if all(isinstance(x, int) for x in (start, stop, step)):
            return [start + k * step for k in range(count)]
        return [round(start + k * step, 10) for k in range(count)]
    items = t.split(",")
    if any(not s.strip() for s in items):
        raise ConfigError(f"{option} {text!r}: empty item in the comma list")
    return [parse_scalar(s) for s in items]


def parse_grid_option(text: str) -> tuple[str, list[Any]]:
    """``NAME=VALUES`` of ``--grid`` as (name, values)."""
    name, sep, values = text.partition("=")
    if not sep or not name.strip():
        raise ConfigError(f"--grid {text!r}: expected NAME=VALUES, e.g. controller.time_gap_s=0.3:1.2:0.1")
    return name.strip(), parse_values(values, f"--grid {name.strip()}")
