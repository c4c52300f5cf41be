"""The result of a run: named arrays (vehicle × step), row 0 the leader.

Every array has shape (n_vehicles, n_steps); column k belongs to t_k = k·Δt and holds the
state at t_k and the command computed at t_k (held over [t_k, t_{k+1})). NaN marks what does
not apply (the leader's gap, a follower without messages) and the samples after a collision.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .controllers.base import Command, Mode
from .errors import ConfigError, ResultFileError, check_finite
from .signals import INTEGER_SIGNALS, SIGNALS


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
    plant_signals: dict[str, np.ndarray] = field(default_factory=dict)
    """The extra signals the plants declare (``PlantConfig.recorded_signals``, e.g. the
    detailed plant's ``gas_pedal``, ``brake_pedal`` and ``gear``), vehicle × step, the values
    applied over [t_k, t_{k+1}); NaN for vehicles whose plant does not report them."""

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
        if signal in self.plant_signals:
            return self.plant_signals[signal]
        if signal not in SIGNALS:
            known = ", ".join((*SIGNALS, *self.diagnostics, *self.plant_signals))
            raise KeyError(f"unknown signal {signal!r}; known: time_s, {known}")
        return getattr(self, signal)

    def window_mask(self, window_s: tuple[float, float] | None) -> np.ndarray:
        """Boolean mask of the samples with t in [start, end] (all samples for None)."""
        if window_s is None:
            return np.ones(self.time_s.shape, dtype=bool)
        if not isinstance(window_s, tuple | list) or len(window_s) != 2:
            raise ConfigError(f"window_s must be (start_s, end_s) or None, got {window_s!r}")
        start, end = (check_finite(f"window_s[{k}]", w) for k, w in enumerate(window_s))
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
        for name, values in (*self.diagnostics.items(), *self.plant_signals.items()):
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
        """Save to a compressed ``.npz`` (arrays plus JSON metadata, no pickle); returns the
        path written (``.npz`` is appended when missing, as numpy does). The file is written
        to a temporary name and renamed, so a crash never leaves half a file. See :meth:`load`."""
        path = Path(path)
        if path.suffix != ".npz":
            path = path.with_name(path.name + ".npz")
        meta = {
            "format": FILE_FORMAT,
            "format_version": FILE_FORMAT_VERSION,
            "package_version": _package_version(),
            "scenario_name": self.scenario_name,
            "controller_names": list(self.controller_names),
            "collisions": [[c.time_s, c.follower, c.leader_index] for c in self.collisions],
            "wall_time_s": self.wall_time_s,
            "metadata": self.metadata,
            "diagnostics": list(self.diagnostics),
            "plant_signals": list(self.plant_signals),
        }
        arrays = {name: getattr(self, name) for name in SIGNALS}
        arrays.update({f"diagnostic__{name}": values for name, values in self.diagnostics.items()})
        arrays.update({f"plant__{name}": values for name, values in self.plant_signals.items()})
        meta_json = json.dumps(meta, default=_json_scalar)
        partial = path.with_name(f".{path.name}.{os.getpid()}.partial")
        try:
            with open(partial, "wb") as stream:
                np.savez_compressed(
                    stream, time_s=self.time_s, vehicle_length_m=self.vehicle_length_m, meta=meta_json, **arrays
                )
            os.replace(partial, path)
        finally:
            partial.unlink(missing_ok=True)
        return path

    @classmethod
    def load(cls, path: str | Path) -> Result:
        """Load a result written by :meth:`save`, checking format, version and every array's
        shape; anything else raises :class:`~cacc_mpc.errors.ResultFileError` (never
        unpickles: a file cannot run code)."""
        path = Path(path)
        if not path.is_file():
            raise ResultFileError(f"no result file at {str(path)!r}")
        with open(path, "rb") as stream:
            magic = stream.read(4)
        if magic != b"PK\x03\x04":
            raise ResultFileError(f"{str(path)!r} is not a result file: not a .npz (zip) archive")
        try:
            data = np.load(path, allow_pickle=False)
            if not isinstance(data, np.lib.npyio.NpzFile):
                raise ResultFileError(f"{str(path)!r} is not a valid cacc_mpc result file: it holds a single array")
            with data:
                return _result_from_npz(cls, data, path)
        except ResultFileError:
            raise
        except (
            OSError,
            ValueError,
            TypeError,
            KeyError,
            EOFError,
            zipfile.BadZipFile,
            zlib.error,
            AttributeError,
        ) as err:
            why = "it holds object data, which is never unpickled" if "pickle" in str(err) else f"{err}"
            raise ResultFileError(f"{str(path)!r} is not a readable cacc_mpc result file ({why})") from None


FILE_FORMAT = "cacc_mpc.result"
FILE_FORMAT_VERSION = 1
"""Version of the ``.npz`` layout written by :meth:`Result.save` (files without a version,
from earlier releases, are read as version 0: same arrays, no marker)."""


def _json_scalar(value: Any) -> Any:
    """NumPy scalars (a config may hold them) as Python numbers in the metadata."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{value!r} ({type(value).__name__}) cannot be stored in a result file's metadata")


def _package_version() -> str:
    from ._version import __version__

    return __version__


def _result_from_npz(cls: type[Result], data: Any, path: Path) -> Result:
    """The checks of :meth:`Result.load` and the object."""

    def bad(why: str) -> ResultFileError:
        return ResultFileError(f"{str(path)!r} is not a valid cacc_mpc result file: {why}")

    if "meta" not in data.files:
        raise bad("it has no 'meta' entry (not written by Result.save)")
    try:
        meta = json.loads(str(data["meta"]))
    except json.JSONDecodeError as err:
        raise bad(f"its metadata is not JSON ({err})") from None
    if not isinstance(meta, dict):
        raise bad("its metadata is not a JSON object")
    version = meta.get("format_version", 0)
    if meta.get("format", FILE_FORMAT) != FILE_FORMAT or not isinstance(version, int):
        raise bad(f"format {meta.get('format')!r} version {version!r}, expected {FILE_FORMAT!r}")
    if version > FILE_FORMAT_VERSION:
        raise bad(
            f"format version {version} is newer than this release reads ({FILE_FORMAT_VERSION}); "
            f"written by cacc_mpc {meta.get('package_version')}"
        )
    for key in ("scenario_name", "controller_names", "collisions", "wall_time_s", "metadata"):
        if key not in meta:
            raise bad(f"its metadata has no {key!r}")
    diagnostics_names = list(meta.get("diagnostics", []))
    plant_names = list(meta.get("plant_signals", []))
    needed = ["time_s", "vehicle_length_m", *SIGNALS]
    needed += [f"diagnostic__{n}" for n in diagnostics_names] + [f"plant__{n}" for n in plant_names]
    missing = [name for name in needed if name not in data.files]
    if missing:
        raise bad(f"arrays missing: {', '.join(missing)}")
    arrays = {name: data[name] for name in needed}
    n_vehicles, n_steps = len(meta["controller_names"]), arrays["time_s"].shape[0]
    if arrays["time_s"].ndim != 1 or n_steps < 2:
        raise bad(f"time_s has shape {arrays['time_s'].shape}, expected (n_steps >= 2,)")
    if arrays["vehicle_length_m"].shape != (n_vehicles,):
        raise bad(f"vehicle_length_m has shape {arrays['vehicle_length_m'].shape}, expected ({n_vehicles},)")
    if arrays["time_s"].dtype.kind != "f" or not (np.diff(arrays["time_s"]) > 0).all():
        raise bad(f"time_s must be increasing floats, got dtype {arrays['time_s'].dtype}")
    if arrays["vehicle_length_m"].dtype.kind != "f":
        raise bad(f"vehicle_length_m must be floats, got dtype {arrays['vehicle_length_m'].dtype}")
    for name in needed[2:]:
        values = arrays[name]
        kinds = "iu" if name in INTEGER_SIGNALS else "f"
        if values.shape != (n_vehicles, n_steps) or values.dtype.kind not in kinds:
            raise bad(
                f"{name} has shape {values.shape} and dtype {values.dtype}, expected ({n_vehicles}, {n_steps}) "
                f"of {'integers' if kinds == 'iu' else 'floats'}"
            )
    return cls(
        scenario_name=str(meta["scenario_name"]),
        time_s=arrays["time_s"],
        vehicle_length_m=arrays["vehicle_length_m"],
        controller_names=tuple(meta["controller_names"]),
        collisions=tuple(Collision(float(t), int(f), int(lead)) for t, f, lead in meta["collisions"]),
        wall_time_s=float(meta["wall_time_s"]),
        metadata=meta["metadata"],
        diagnostics={n: arrays[f"diagnostic__{n}"] for n in diagnostics_names},
        plant_signals={n: arrays[f"plant__{n}"] for n in plant_names},
        **{name: arrays[name] for name in SIGNALS},
    )


class Recorder:
    """Collects one run's samples into the arrays of a :class:`Result`.

    Column k holds the state at t_k and the command computed at t_k. ``controller_sample``
    logs what a controller returned at its sample instant (solve time, iterations, its
    declared diagnostics, held until its next sample); ``plant_sample`` logs the signals a
    plant declares for the step [t_k, t_{k+1}).
    """

    def __init__(
        self,
        n_vehicles: int,
        n_steps: int,
        diagnostic_signals: list[tuple[str, ...]],
        plant_signals: tuple[str, ...],
    ) -> None:
        shape = (n_vehicles, n_steps)
        self.arrays = {name: np.full(shape, np.nan) for name in SIGNALS if name not in INTEGER_SIGNALS}
        self.mode = np.zeros(shape, dtype=np.int8)
        self.solver_status = np.zeros(shape, dtype=np.int8)
        self.iterations = np.zeros(shape, dtype=np.int32)
        self.plant = {name: np.full(shape, np.nan) for name in plant_signals}
        self._diag_signals = diagnostic_signals
        names = dict.fromkeys(name for names in diagnostic_signals for name in names)
        self._diag = {name: np.full(shape, np.nan) for name in names}
        self._diag_rows = [[self._diag[name][j + 1] for name in names] for j, names in enumerate(diagnostic_signals)]
        self._diag_sampled = np.zeros(shape, dtype=bool) if names else None
        self.last_step = -1

    def controller_sample(self, follower: int, step: int, command: Command) -> None:
        """Log ``command`` of follower ``follower`` (0-based) computed at ``step``."""
        vehicle = follower + 1
        self.arrays["solve_time_s"][vehicle, step] = command.solve_time_s
        self.iterations[vehicle, step] = command.iterations
        rows = self._diag_rows[follower]
        if rows:
            self._diag_sampled[vehicle, step] = True  # type: ignore[index]
            for row, value in zip(rows, command.diagnostics or (np.nan,) * len(rows), strict=True):
                row[step] = value

    def sample(
        self,
        step: int,
        state: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
        gap_m: np.ndarray,
        range_rate_mps: np.ndarray,
        mu: np.ndarray,
        mu_estimate: np.ndarray,
        msg_age_s: list[float],
        mode: list[int],
        status: list[int],
    ) -> None:
        """Record column ``step``: ``state`` = (position, speed, acceleration, command)."""
        r = self.arrays
        r["position_m"][:, step], r["speed_mps"][:, step], r["accel_mps2"][:, step], r["accel_cmd_mps2"][:, step] = (
            state
        )
        r["gap_m"][1:, step] = gap_m
        r["range_rate_mps"][1:, step] = range_rate_mps
        r["ttc_inv_1ps"][1:, step] = -range_rate_mps / gap_m
        r["mu"][:, step] = mu
        r["mu_estimate"][:, step] = mu_estimate
        r["msg_age_s"][:, step] = msg_age_s
        self.mode[:, step] = mode
        self.solver_status[:, step] = status
        self.last_step = step

    def hide_leader(self, step: int) -> None:
        """Column ``step`` has no vehicle ahead of the first follower (before a cut-in)."""
        r = self.arrays
        r["gap_m"][1, step] = r["range_rate_mps"][1, step] = r["ttc_inv_1ps"][1, step] = np.nan

    def plant_sample(self, step: int, signals: dict[str, np.ndarray]) -> None:
        """Log the plants' signals of the step starting at ``step`` (followers' rows)."""
        for name, values in signals.items():
            self.plant[name][1:, step] = values

    def final_state(
        self, step: int, position_m: np.ndarray, speed_mps: np.ndarray, accel_mps2: np.ndarray, gap_m: np.ndarray
    ) -> None:
        """The state at the instant a run stopped (a collision), in column ``step``."""
        r = self.arrays
        r["position_m"][:, step], r["speed_mps"][:, step], r["accel_mps2"][:, step] = position_m, speed_mps, accel_mps2
        r["gap_m"][1:, step] = gap_m
        self.last_step = step

    def plant_signals(self) -> dict[str, np.ndarray]:
        """The plants' signals, the last recorded column holding the values of the step before."""
        last = self.last_step
        for values in self.plant.values():
            if last >= 1:
                values[:, last] = values[:, last - 1]
        return self.plant

    def diagnostics(self) -> dict[str, np.ndarray]:
        """vehicle × step arrays of the logged diagnostics, each value held until the next
        sample of its controller (NaN before the first, for other vehicles, and after the
        run stopped)."""
        if self._diag_sampled is None:
            return {}
        n_run = self.last_step + 1
        steps = np.arange(self._diag_sampled.shape[1])
        for vehicle in np.flatnonzero(self._diag_sampled.any(axis=1)).tolist():
            # index of the latest sample at or before each step (−1 before the first)
            latest = np.maximum.accumulate(np.where(self._diag_sampled[vehicle], steps, -1))
            seen = latest >= 0
            seen[n_run:] = False
            for values in self._diag.values():
                row = values[vehicle]
                row[seen] = row[latest[seen]]
                row[~seen] = np.nan
        return self._diag
