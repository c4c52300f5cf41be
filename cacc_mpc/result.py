"""The result of a run: named arrays (vehicle × step), row 0 the leader.

Every array has shape (n_vehicles, n_steps); column k belongs to t_k = k·Δt and holds the
state at t_k and the command computed at t_k (held over [t_k, t_{k+1})). NaN marks what does
not apply (the leader's gap, a follower without messages) and the samples after a collision.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .controllers.base import Mode

SIGNALS = (
    "position_m",
    "speed_mps",
    "accel_mps2",
    "accel_cmd_mps2",
    "gap_m",
    "range_rate_mps",
    "ttc_inv_1ps",
    "mode",
    "msg_age_s",
    "solve_time_s",
    "iterations",
    "solver_status",
    "mu",
    "mu_estimate",
)
"""The per-vehicle arrays of a :class:`Result` (besides ``time_s``)."""
INTEGER_SIGNALS = ("mode", "iterations", "solver_status")
"""The integer-coded ones among :data:`SIGNALS` (the others are float, NaN where not applicable)."""


@dataclass(frozen=True)
class Collision:
    """A collision: ``follower`` hit the rear of ``leader_index`` at ``time_s``."""

    time_s: float
    follower: int
    leader_index: int


@dataclass
class Result:
    """Time series of one run.

    ``gap_m`` is the true bumper gap to the vehicle ahead, ``range_rate_mps`` the true
    v_ahead − v, ``ttc_inv_1ps`` = (v − v_ahead)/gap (positive when closing), ``mode`` the
    :class:`~cacc_mpc.controllers.Mode` code, ``msg_age_s`` the age of the newest V2V
    message held from the vehicle ahead, ``mu`` the road friction under the vehicle and
    ``mu_estimate`` the grip estimate the controller saw. ``solve_time_s`` and
    ``iterations`` belong to the instants a controller ran (NaN and 0 in between and for
    closed-form laws); mode, status and command are held between them.

    ``diagnostics`` holds the extra signals that controllers declare
    (``ControllerConfig.diagnostic_signals``), each vehicle × step, held between a
    controller's samples and NaN for vehicles whose controller does not report it;
    ``result[name]`` reads them like the built-in signals.
    """

    scenario_name: str
    time_s: np.ndarray
    position_m: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    accel_cmd_mps2: np.ndarray
    gap_m: np.ndarray
    range_rate_mps: np.ndarray
    ttc_inv_1ps: np.ndarray
    mode: np.ndarray
    msg_age_s: np.ndarray
    solve_time_s: np.ndarray
    solver_status: np.ndarray
    mu: np.ndarray
    mu_estimate: np.ndarray
    vehicle_length_m: np.ndarray
    controller_names: tuple[str, ...]
    """Registered name of each vehicle's controller (``"imposed"`` for the leader)."""
    collisions: tuple[Collision, ...] = ()
    wall_time_s: float = float("nan")
    metadata: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    iterations: np.ndarray = None  # type: ignore[assignment]
    """Solver iterations at each controller instant (zeros when not given)."""

    def __post_init__(self) -> None:
        if self.iterations is None:
            self.iterations = np.zeros(self.position_m.shape, dtype=np.int32)

    @property
    def n_vehicles(self) -> int:
        return int(self.position_m.shape[0])

    @property
    def step_s(self) -> float:
        return float(self.time_s[1] - self.time_s[0])

    @property
    def collided(self) -> bool:
        return bool(self.collisions)

    def __getitem__(self, signal: str) -> np.ndarray:
        if signal == "time_s":
            return self.time_s
        if signal in self.diagnostics:
            return self.diagnostics[signal]
        if signal not in SIGNALS:
            known = ", ".join((*SIGNALS, *self.diagnostics))
            raise KeyError(f"unknown signal {signal!r}; known: time_s, {known}")
        return getattr(self, signal)

    def window_mask(self, window_s: tuple[float, float] | None) -> np.ndarray:
        """Boolean mask of the samples with t in [start, end] (all samples for None)."""
        if window_s is None:
            return np.ones(self.time_s.shape, dtype=bool)
        from .errors import ConfigError

        start, end = (float(w) for w in window_s)
        t0, t1 = float(self.time_s[0]), float(self.time_s[-1])
        if not (start < end and t0 - 1e-9 <= start and end <= t1 + 1e-9):
            raise ConfigError(f"window_s must satisfy {t0} <= start < end <= {t1}, got {window_s!r}")
        return (self.time_s >= start - 1e-9) & (self.time_s <= end + 1e-9)

    def to_dataframe(self) -> pd.DataFrame:
        """Long table: one row per (vehicle, sample) with ``vehicle``, ``time_s`` and every signal."""
        n, m = self.position_m.shape
        data: dict[str, Any] = {
            "vehicle": np.repeat(np.arange(n), m),
            "time_s": np.tile(self.time_s, n),
        }
        for name in SIGNALS:
            data[name] = getattr(self, name).reshape(-1)
        for name, values in self.diagnostics.items():
            data[name] = values.reshape(-1)
        frame = pd.DataFrame(data)
        frame["mode_name"] = pd.Categorical.from_codes(
            frame["mode"].to_numpy(), categories=[m.name.lower() for m in Mode]
        )
        return frame

    def to_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_dataframe` as CSV; returns the path."""
        path = Path(path)
        self.to_dataframe().to_csv(path, index=False)
        return path

    def save(self, path: str | Path) -> Path:
        """Save to a compressed ``.npz`` (arrays plus JSON metadata); see :meth:`load`."""
        path = Path(path)
        meta = {
            "scenario_name": self.scenario_name,
            "controller_names": list(self.controller_names),
            "collisions": [[c.time_s, c.follower, c.leader_index] for c in self.collisions],
            "wall_time_s": self.wall_time_s,
            "metadata": self.metadata,
            "diagnostics": list(self.diagnostics),
        }
        arrays = {name: getattr(self, name) for name in SIGNALS}
        arrays.update({f"diagnostic__{name}": values for name, values in self.diagnostics.items()})
        np.savez_compressed(
            path, time_s=self.time_s, vehicle_length_m=self.vehicle_length_m, meta=json.dumps(meta), **arrays
        )
        return path

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Load a result written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            arrays = {name: data[name] for name in SIGNALS}
            diagnostics = {name: data[f"diagnostic__{name}"] for name in meta.get("diagnostics", [])}
            return cls(
                scenario_name=meta["scenario_name"],
                time_s=data["time_s"],
                vehicle_length_m=data["vehicle_length_m"],
                controller_names=tuple(meta["controller_names"]),
                collisions=tuple(Collision(float(t), int(f), int(lead)) for t, f, lead in meta["collisions"]),
                wall_time_s=float(meta["wall_time_s"]),
                metadata=meta["metadata"],
                diagnostics=diagnostics,
                **arrays,
            )
