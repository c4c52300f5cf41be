"""The result of a run: named arrays (vehicle × step), row 0 the leader.

Every array has shape (n_vehicles, n_steps); column k belongs to t_k = k·Δt and holds the
state at t_k and the command computed at t_k (held over [t_k, t_{k+1})). NaN marks what does
not apply (the leader's gap, a follower without messages) and the samples after a collision.
"""

from __future__ import annotations

import contextlib
import json
import math
import operator
import os
import tempfile
import zipfile
import zlib
from array import array
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .channel import Plan
from .controllers.base import Command, Mode, SolverStatus, spacing_policy  # noqa: F401 (re-exported)
from .errors import ConfigError, ConfigTypeError, ResultFileError, check_finite
from .signals import INTEGER_SIGNALS, SIGNALS

if TYPE_CHECKING:
    import pandas as pd  # imported by to_dataframe, the one method that needs it

MODE_NAMES = tuple(m.name.lower() for m in Mode)
"""The names of the :class:`~cacc_mpc.controllers.base.Mode` codes, code k at index k
(``mode_name`` in the tables and exports)."""
SOLVER_STATUS_NAMES = tuple(s.name.lower() for s in SolverStatus)
"""The names of the :class:`~cacc_mpc.controllers.base.SolverStatus` codes, code k at index k
(``solver_status_name`` in the tables and exports)."""
RESULT_FORMATS = ("npz", "parquet", "csv", "mat")
"""The files a result can be written as: ``npz`` (:meth:`Result.save`, lossless, loads back),
``parquet`` (:meth:`Result.to_parquet`, the long table, needs pyarrow), ``csv``
(:meth:`Result.to_csv`) and ``mat`` (:meth:`Result.to_mat`, for MATLAB)."""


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

    ``time_gap_s`` and ``standstill_gap_m`` are each vehicle's spacing policy d = d₀ + h·v
    (h and d₀ of its controller config), one value per vehicle: NaN for the leader and for a
    controller whose config has no such setting (:func:`spacing_policy`). The same values
    are kept as lists in ``metadata["time_gap_s"]`` / ``metadata["standstill_gap_m"]`` for
    code written against earlier releases.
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
    """:class:`~cacc_mpc.controllers.Mode` code per vehicle and step (int8): 0 imposed (the
    leader), 1 speed (cruise), 2 linear and 3 parabolic transitional manoeuvre, 4 spacing,
    5 spacing on degraded inputs, 6 MPC; :data:`MODE_NAMES` names them (``mode_name`` in the
    long tables)."""
    msg_age_s: np.ndarray
    solve_time_s: np.ndarray
    """Wall-clock time of the controller's computation at its instants [s] (NaN between
    them and for closed-form laws)."""
    solver_status: np.ndarray
    """:class:`~cacc_mpc.controllers.SolverStatus` code per vehicle and step (int8): 0 none
    (a closed-form law, nothing solved), 1 optimal, 2 fallback (the solver failed or was
    infeasible and the controller's fallback command was applied); :data:`SOLVER_STATUS_NAMES`
    names them (``solver_status_name`` in the long tables)."""
    mu: np.ndarray
    mu_estimate: np.ndarray
    vehicle_length_m: np.ndarray
    controller_names: tuple[str, ...]
    """Registered name of each vehicle's controller (``"imposed"`` for the leader)."""
    collisions: tuple[Collision, ...] = ()
    wall_time_s: float = float("nan")
    metadata: dict[str, Any] = field(default_factory=dict)
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    iterations: np.ndarray = field(default_factory=lambda: _UNSET.copy())
    """Solver iterations at each controller instant (zeros when not given)."""
    plant_signals: dict[str, np.ndarray] = field(default_factory=dict)
    """The extra signals the plants declare (``PlantConfig.recorded_signals``, e.g. the
    detailed plant's ``gas_pedal``, ``brake_pedal`` and ``gear``), vehicle × step, the values
    applied over [t_k, t_{k+1}); NaN for vehicles whose plant does not report them."""

    time_gap_s: np.ndarray = field(default_factory=lambda: _UNSET_ROW.copy())
    """Time gap h [s] of each vehicle's controller (NaN for the leader and for configs without one)."""
    standstill_gap_m: np.ndarray = field(default_factory=lambda: _UNSET_ROW.copy())
    """Standstill gap d₀ [m] of each vehicle's controller (NaN for the leader and for configs without one)."""
    plans: dict[int, tuple[Plan, ...]] = field(default_factory=dict)
    """Vehicle row → every new plan its controller returned, in time order (each a
    :class:`~cacc_mpc.channel.Plan` stamped with the time it was computed, the one broadcast
    over V2V): kept only by ``simulate(..., record_plans=True)``, and not written to result
    files."""

    def __post_init__(self) -> None:
        n = self.position_m.shape[0]
        if self.iterations.shape == _UNSET.shape:
            self.iterations = np.zeros(self.position_m.shape, dtype=np.int32)
        for name in ("time_gap_s", "standstill_gap_m"):
            given = getattr(self, name)
            if isinstance(given, np.ndarray) and given.shape == _UNSET_ROW.shape:
                values = self.metadata.get(name)  # results built by earlier code carry them here
                given = np.full(n, math.nan) if values is None else values
            try:
                values = np.array(given, dtype=float).reshape(-1)
            except (TypeError, ValueError):
                raise ConfigError(f"Result.{name} must be {n} numbers (one per vehicle), got {_short(given)}") from None
            if values.shape != (n,):
                raise ConfigError(f"Result.{name} must be {n} numbers (one per vehicle), got {values.size}")
            setattr(self, name, values)

    def __setstate__(self, state: dict[str, Any]) -> None:
        """Unpickling: a result pickled by an earlier release lacks the per-vehicle settings
        (and may lack ``iterations``); they are filled as :meth:`__post_init__` does."""
        self.__dict__.update(state)
        for name, unset in (("iterations", _UNSET), ("time_gap_s", _UNSET_ROW), ("standstill_gap_m", _UNSET_ROW)):
            if name not in state:
                setattr(self, name, unset.copy())
        if "plans" not in state:
            self.plans = {}
        self.__post_init__()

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

    def __repr__(self) -> str:
        """A line, not the arrays: the run, its size, its controllers and its collisions."""
        n, steps = self.position_m.shape
        span = float(self.time_s[-1] - self.time_s[0]) if steps else 0.0
        hits = ", ".join(f"{c.follower} into {c.leader_index} at {c.time_s:g} s" for c in self.collisions) or "none"
        return (
            f"Result({self.scenario_name!r}: {n} vehicles × {steps} samples ({span:g} s at {1000 * self.step_s:g} ms), "
            f"controllers {', '.join(self.controller_names)}; collisions: {hits})"
        )

    def in_lane(self) -> np.ndarray:
        """Boolean (vehicle × step): the vehicle is in the lane at t_k, from its entry
        (``Scenario.in_lane_from_s``) until it leaves (``in_lane_until_s``) as the run
        recorded them (``metadata["in_lane_s"]``, [from, until or None] per vehicle, kept for
        runs where cars enter or leave); every sample without that record."""
        spans = self.metadata.get("in_lane_s")
        shape = self.position_m.shape
        if not spans:
            return np.ones(shape, dtype=bool)
        t = self.time_s[None, :]
        start = np.array([a for a, _ in spans], dtype=float)[:, None]
        end = np.array([math.inf if b is None else b for _, b in spans], dtype=float)[:, None]
        return (t >= start - 1e-9) & (t < end - 1e-9)

    def lane_predecessors(self, window_s: tuple[float, float] | None = None) -> list[int]:
        """Row of the vehicle ahead of each vehicle in the lane over the whole window, as the
        run's lane recorded it (``metadata["lane_segments"]``: [first step, end step, ahead]
        of each stretch of constant order, kept for runs where cars enter or leave the lane);
        −1 where there is none or it changed within the window. Without that record the lane
        kept the rows' order: −1 for the leader, i − 1 for vehicle i."""
        n = self.position_m.shape[0]
        segments = self.metadata.get("lane_segments")
        if not segments:
            return [-1, *range(n - 1)]
        steps = np.flatnonzero(self.window_mask(window_s))
        first, last = (int(steps[0]), int(steps[-1])) if steps.size else (0, -1)
        seen = [list(ahead) for start, end, ahead in segments if start <= last and end > first]
        return [seen[0][i] if seen and all(a[i] == seen[0][i] for a in seen) else -1 for i in range(n)]

    def to_dataframe(self) -> pd.DataFrame:
        """Long table: one row per (vehicle, sample) with ``vehicle``, ``time_s`` and every signal."""
        import pandas as pd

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
        frame["mode_name"] = pd.Categorical.from_codes(frame["mode"].to_numpy(), categories=MODE_NAMES)
        frame["solver_status_name"] = pd.Categorical.from_codes(
            frame["solver_status"].to_numpy(), categories=SOLVER_STATUS_NAMES
        )
        return frame

    def to_csv(self, path: str | Path) -> Path:
        """Write :meth:`to_dataframe` as CSV (the largest of the formats: ~5 MB per car-minute);
        returns the path."""
        path = _export_path(path, ".csv", "Result.to_csv")
        _write_atomically(path, lambda stream: self.to_dataframe().to_csv(stream, index=False))
        return path

    def to_parquet(self, path: str | Path) -> Path:
        """Write :meth:`to_dataframe` as Parquet (pyarrow, zstd-compressed; ``mode_name`` and
        ``solver_status_name`` as dictionary-encoded text); returns the path. Needs pyarrow
        (``pip install "cacc-mpc[studies]"``), refused with a one-line
        :class:`~cacc_mpc.errors.ConfigError` before anything is written otherwise. The table
        holds the signals only: the file that loads back into a :class:`Result` is :meth:`save`'s."""
        if not parquet_available():
            raise ConfigError(
                "Result.to_parquet needs pyarrow, which is not installed (pip install 'cacc-mpc[studies]'); "
                "Result.save writes a compressed .npz without it"
            )
        path = _export_path(path, ".parquet", "Result.to_parquet")
        frame = self.to_dataframe()
        _write_atomically(path, lambda stream: frame.to_parquet(stream, index=False, compression="zstd"))
        return path

    def to_mat(self, path: str | Path) -> Path:
        """Write a MATLAB ``.mat`` file (level 5, compressed, :func:`scipy.io.savemat`): every
        signal as a vehicle × step matrix under its own name (``time_s`` a row), the
        controllers' diagnostics and the plant's signals in the structs ``diagnostics`` and
        ``plant``, the integer codes' names in the cell arrays ``mode_names`` and
        ``solver_status_names`` (MATLAB indexes them as ``mode_names{mode + 1}``), and
        ``scenario_name``, ``controller_names``, ``collisions`` (rows of time [s], follower,
        the row it hit). Returns the path."""
        from scipy.io import savemat

        path = _export_path(path, ".mat", "Result.to_mat")
        contents: dict[str, Any] = {"time_s": self.time_s, "vehicle_length_m": self.vehicle_length_m}
        contents.update({name: getattr(self, name) for name in (*SIGNALS, *VEHICLE_SETTINGS)})
        contents["diagnostics"] = dict(self.diagnostics)
        contents["plant"] = dict(self.plant_signals)
        contents["mode_names"] = np.array(MODE_NAMES, dtype=object)
        contents["solver_status_names"] = np.array(SOLVER_STATUS_NAMES, dtype=object)
        contents["scenario_name"] = self.scenario_name
        contents["controller_names"] = np.array(list(self.controller_names), dtype=object)
        contents["collisions"] = np.array(
            [[c.time_s, c.follower, c.leader_index] for c in self.collisions], dtype=float
        ).reshape(-1, 3)
        _write_atomically(
            path, lambda stream: savemat(stream, contents, do_compression=True, long_field_names=True, oned_as="row")
        )
        return path

    def save(self, path: str | Path, *, compresslevel: int | None = None) -> Path:
        """Save to a compressed ``.npz`` (arrays plus JSON metadata, no pickle); returns the
        path written (``.npz`` is appended when missing, as numpy does). See :meth:`load`.
        ``compresslevel``: the zlib level 1 (fastest) … 9 of the archive's members; None
        writes it with :func:`numpy.savez_compressed` (zlib's default, 6). Level 1 takes about
        half the time of 6 for a file 2 % larger (recorded signals compress 5:1 either way);
        the file is read the same way.

        The file is written to a temporary file created in the target's folder by
        :func:`tempfile.mkstemp` (a random name opened with ``O_CREAT | O_EXCL``, so a
        symlink planted there is never followed and two writers never share one), flushed
        to disk and renamed over the target with :func:`os.replace`: a crash or a failed
        write leaves the old file, and concurrent saves leave one of the complete files. The
        file gets the mode a newly created file would (``0o666`` less the umask), not
        ``mkstemp``'s ``0o600``. A target that is itself a symlink is replaced, not followed."""
        path = _save_path(path)
        if compresslevel is not None and (
            isinstance(compresslevel, bool) or not isinstance(compresslevel, int) or not 1 <= compresslevel <= 9
        ):
            raise ConfigError(f"compresslevel must be an integer 1 … 9 or None, got {compresslevel!r}")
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
        arrays = {name: getattr(self, name) for name in (*SIGNALS, *VEHICLE_SETTINGS)}
        arrays.update({f"diagnostic__{name}": values for name, values in self.diagnostics.items()})
        arrays.update({f"plant__{name}": values for name, values in self.plant_signals.items()})
        meta_json = json.dumps(meta, default=_json_scalar)
        members = {"time_s": self.time_s, "vehicle_length_m": self.vehicle_length_m, "meta": meta_json, **arrays}

        def write(stream: Any) -> None:
            if compresslevel is None:
                np.savez_compressed(stream, **members)
            else:
                _write_npz(stream, members, compresslevel)

        _write_atomically(path, write)
        return path

    @classmethod
    def load(cls, path: str | Path, *, max_bytes: int | None = None) -> Result:
        """Load a result written by :meth:`save`; anything else raises
        :class:`~cacc_mpc.errors.ResultFileError` naming the file and what is wrong.

        A result file is data, never code, and its size is bounded before it is read: the
        archive's directory and each array's ``.npy`` header are read first, and the file is
        refused if a declared shape does not fit the time axis and the vehicles named in the
        metadata, if a member's stored size differs from what its header declares (a zip
        bomb or a forged header), if the arrays together exceed ``max_bytes`` (default
        :data:`MAX_LOAD_BYTES`) or the metadata :data:`MAX_META_BYTES`, or if an array holds
        objects (never unpickled). Then the values: a time axis of finite, equally spaced
        instants, mode and solver status codes of :class:`~cacc_mpc.controllers.Mode` and
        :class:`~cacc_mpc.controllers.base.SolverStatus`, iteration counts >= 0, positive
        vehicle lengths, and metadata of the types :meth:`save` writes, nested at most
        :data:`MAX_META_DEPTH` deep."""
        raw = os.fspath(path) if isinstance(path, str | os.PathLike) else path
        if not isinstance(raw, str) or not raw:
            raise ResultFileError(f"Result.load needs the path of a result file, got {path!r}")
        path = Path(raw)
        limit = MAX_LOAD_BYTES if max_bytes is None else max_bytes
        if isinstance(limit, bool) or not isinstance(limit, int | np.integer) or limit <= 0:
            raise ConfigError(f"max_bytes must be a positive integer, got {max_bytes!r}")
        if not path.is_file():
            raise ResultFileError(f"no result file at {str(path)!r}")
        with open(path, "rb") as stream:
            magic = stream.read(4)
        if magic != b"PK\x03\x04":
            raise ResultFileError(f"{str(path)!r} is not a result file: not a .npz (zip) archive")
        try:
            with zipfile.ZipFile(path) as archive:
                return _result_from_zip(cls, _Archive(archive, path, int(limit)), path)
        except ResultFileError:
            raise
        except MemoryError:
            raise ResultFileError(f"{str(path)!r} holds more data than this machine's free memory") from None
        except (
            OSError,
            ValueError,
            TypeError,
            OverflowError,  # an integer of thousands of digits where a float belongs
            KeyError,
            EOFError,
            NotImplementedError,  # a zip compression method Python does not read
            zipfile.BadZipFile,
            zlib.error,
        ) as err:
            raise ResultFileError(f"{str(path)!r} is not a readable cacc_mpc result file ({err})") from None


def _write_npz(stream: Any, members: dict[str, Any], compresslevel: int) -> None:
    """The ``.npz`` layout :func:`numpy.savez_compressed` writes (one ``NAME.npy`` member per
    array, deflated), at zlib level ``compresslevel``."""
    with zipfile.ZipFile(stream, "w", zipfile.ZIP_DEFLATED, allowZip64=True, compresslevel=compresslevel) as archive:
        for name, value in members.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, np.asanyarray(value), allow_pickle=False)


FILE_FORMAT = "cacc_mpc.result"
FILE_FORMAT_VERSION = 2
"""Version of the ``.npz`` layout written by :meth:`Result.save`. Version 2 adds the arrays
:data:`VEHICLE_SETTINGS` (one value per vehicle); versions 1 and 0 (files without a version,
from earlier releases: same arrays, no marker) are read with those taken from the metadata's
lists of the same names, or NaN where the metadata has none."""
VEHICLE_SETTINGS = ("time_gap_s", "standstill_gap_m")
"""The per-vehicle (not per-step) settings a :class:`Result` holds as arrays of shape (n_vehicles,)."""

_UNSET: np.ndarray = np.zeros((0, 0), dtype=np.int32)
_UNSET_ROW: np.ndarray = np.zeros(0)
"""Markers of a field not given to :class:`Result` (filled in ``__post_init__``)."""


MAX_LOAD_BYTES = 8 * 2**30
"""Largest total size of the arrays :meth:`Result.load` reads by default (8 GiB; an hour of a
50-car platoon at 100 Hz is about 1.7 GB). A file declaring more is refused before anything
is decompressed; pass ``max_bytes`` to read larger ones."""
MAX_META_BYTES = 64 * 2**20
"""Largest stored size of a result file's JSON metadata (64 MiB, 16 M characters; a run's
metadata is a few kB)."""
MAX_META_DEPTH = 32
"""Deepest nesting of lists and objects accepted in the metadata (the configs it holds
nest three or four levels)."""
_NPY_HEADER_MAX = 10_000
"""Longest ``.npy`` header read (numpy's own default limit)."""


def _save_path(path: Any) -> Path:
    """The file :meth:`Result.save` writes for ``path``, or a :class:`ConfigError` naming it."""
    if not isinstance(path, str | os.PathLike):
        raise ConfigTypeError(f"Result.save path must be a str or os.PathLike, got {path!r} ({type(path).__name__})")
    raw = os.fspath(path)
    name = Path(raw).name if isinstance(raw, str) else ""
    if not raw or name in ("", ".", "..") or (isinstance(raw, str) and raw.endswith(("/", os.sep))):
        raise ConfigError(f"Result.save path must name a file (e.g. 'run.npz'), got {raw!r}")
    file = Path(raw)
    for candidate in (file, file.with_name(file.name + ".npz")):
        if candidate.exists() and not candidate.is_file() and not candidate.is_dir():
            raise ConfigError(  # /dev/null would otherwise become /dev/null.npz, a FIFO would be replaced
                f"Result.save path {str(candidate)!r} is not a regular file (a device, FIFO or socket); "
                "give the name of a file"
            )
    if file.suffix != ".npz":
        file = file.with_name(file.name + ".npz")
    if file.is_dir():
        raise ConfigError(f"Result.save path {str(file)!r} is a folder; give the name of a file")
    return file


def _export_path(path: Any, suffix: str, owner: str) -> Path:
    """The file an export writes for ``path`` (``suffix`` appended when missing), or a
    :class:`ConfigError` naming the owner and the path."""
    if not isinstance(path, str | os.PathLike):
        raise ConfigTypeError(f"{owner} path must be a str or os.PathLike, got {path!r} ({type(path).__name__})")
    raw = os.fspath(path)
    if not isinstance(raw, str) or not raw or Path(raw).name in ("", ".", "..") or raw.endswith(("/", os.sep)):
        raise ConfigError(f"{owner} path must name a file (e.g. 'run{suffix}'), got {raw!r}")
    file = Path(raw)
    if file.suffix != suffix:
        file = file.with_name(file.name + suffix)
    if file.exists() and not file.is_file():
        raise ConfigError(f"{owner} path {str(file)!r} is not a regular file; give the name of a file")
    return file


def _write_atomically(path: Path, write: Any) -> None:
    """Call ``write(stream)`` on a temporary file created in ``path``'s folder by
    :func:`tempfile.mkstemp` (a random name opened with ``O_CREAT | O_EXCL``, so a symlink
    planted there is never followed and two writers never share one), flush it to disk and
    rename it over ``path`` with :func:`os.replace`: a crash or a failed write leaves the old
    file. The file gets the mode a newly created file would (``0o666`` less the umask)."""
    fd, partial = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.chmod(partial, 0o666 & ~_umask())
        os.replace(partial, path)
    except BaseException:
        Path(partial).unlink(missing_ok=True)
        raise


def parquet_available() -> bool:
    """Whether pyarrow, which :meth:`Result.to_parquet` needs, is importable (not imported)."""
    import importlib.util

    return importlib.util.find_spec("pyarrow") is not None


def _umask() -> int:
    """The process's umask, read without changing it where Linux reports it (changing it,
    even for an instant, would apply to files other threads create meanwhile)."""
    with contextlib.suppress(OSError, ValueError):  # not Linux: set and restore it below
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


class _Archive:
    """The members of a result file's zip archive, each checked before it is decompressed."""

    def __init__(self, archive: zipfile.ZipFile, path: Path, limit: int) -> None:
        self.archive, self.path = archive, path
        self.members: dict[str, zipfile.ZipInfo] = {}
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            if name in self.members:
                raise self.bad(f"it holds {info.filename!r} twice")
            self.members[name] = info
        self.limit = limit

    def bad(self, why: str) -> ResultFileError:
        return ResultFileError(f"{str(self.path)!r} is not a valid cacc_mpc result file: {why}")

    def header(self, name: str) -> tuple[tuple[int, ...], np.dtype, bool]:
        """The shape, dtype and Fortran order declared by member ``name``'s ``.npy`` header,
        checked against the member's stored size (the data are not read)."""
        info = self.members[name]
        with self.archive.open(info) as stream:
            version = np.lib.format.read_magic(stream)
            readers = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
            if version not in readers:
                raise self.bad(f"{name} has .npy format version {version}, expected 1.0 or 2.0")
            shape, fortran, dtype = readers[version](stream, max_header_size=_NPY_HEADER_MAX)
            offset = stream.tell()
        if dtype.hasobject or dtype.fields is not None:
            raise self.bad(f"{name} holds object or structured data (dtype {dtype}), which is never unpickled")
        declared = math.prod(shape) * dtype.itemsize
        if info.file_size != offset + declared:
            raise self.bad(
                f"{name} declares shape {shape} of {dtype} ({declared} bytes) but stores "
                f"{info.file_size - offset} bytes"
            )
        return shape, dtype, fortran

    def check_total(self, names: list[str]) -> None:
        """Refuse the file if members ``names`` together store more than the limit."""
        total = sum(self.members[name].file_size for name in names)
        if total > self.limit:
            raise self.bad(
                f"its arrays hold {total} bytes, more than max_bytes = {self.limit} bytes; "
                "pass a larger max_bytes to Result.load if the file is trusted"
            )

    def read(self, name: str, shape: tuple[int, ...], what: str) -> np.ndarray:
        """Member ``name`` as an array, if its header declares ``shape`` and a dtype of kind in
        ``what`` ("f", "iu", "U")."""
        found, dtype, _ = self.header(name)
        kinds = {"f": "floats", "iu": "integers", "U": "text"}
        if found != shape or dtype.kind not in what:
            raise self.bad(f"{name} has shape {found} and dtype {dtype}, expected {shape} of {kinds[what]}")
        with self.archive.open(self.members[name]) as stream:
            return np.lib.format.read_array(stream, allow_pickle=False, max_header_size=_NPY_HEADER_MAX)


def _json_depth(value: Any) -> int:
    """Nesting depth of lists and objects in ``value`` (iteratively: no recursion limit)."""
    deepest, todo = 0, [(value, 1)]
    while todo:
        item, depth = todo.pop()
        if isinstance(item, dict | list):
            deepest = max(deepest, depth)
            if depth > MAX_META_DEPTH:
                return depth
            todo.extend((v, depth + 1) for v in (item.values() if isinstance(item, dict) else item))
    return deepest


def _json_scalar(value: Any) -> Any:
    """NumPy scalars (a config may hold them) as Python numbers in the metadata."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{value!r} ({type(value).__name__}) cannot be stored in a result file's metadata")


def _package_version() -> str:
    from ._version import __version__

    return __version__


def _result_from_zip(cls: type[Result], data: _Archive, path: Path) -> Result:
    """The checks of :meth:`Result.load` and the object."""
    bad = data.bad
    meta = _read_meta(data)
    n_vehicles = len(meta["controller_names"])
    diagnostics_names, plant_names = meta["diagnostics"], meta["plant_signals"]
    needed = ["time_s", "vehicle_length_m", *SIGNALS]
    needed += [f"diagnostic__{n}" for n in diagnostics_names] + [f"plant__{n}" for n in plant_names]
    missing = [name for name in needed if name not in data.members]
    if missing:
        raise bad(f"arrays missing: {', '.join(missing)}")
    time_shape, _, _ = data.header("time_s")
    if len(time_shape) != 1 or time_shape[0] < 2:
        raise bad(f"time_s has shape {time_shape}, expected (n_steps >= 2,)")
    shape = (n_vehicles, time_shape[0])
    for name in needed[2:]:  # every shape against the time axis before any data is read
        found, dtype, _ = data.header(name)
        kinds = "iu" if name in INTEGER_SIGNALS else "f"
        if found != shape or dtype.kind not in kinds:
            raise bad(
                f"{name} has shape {found} and dtype {dtype}, expected {shape} "
                f"of {'integers' if kinds == 'iu' else 'floats'}"
            )
    settings = [name for name in VEHICLE_SETTINGS if meta["format_version"] >= 2]
    missing = [name for name in settings if name not in data.members]
    if missing:
        raise bad(f"arrays missing: {', '.join(missing)}")
    data.check_total(needed + settings)
    time_s = data.read("time_s", time_shape, "f")
    _check_time_axis(bad, time_s)
    lengths = data.read("vehicle_length_m", (n_vehicles,), "f")
    if not (np.isfinite(lengths).all() and (lengths > 0).all()):
        raise bad(f"vehicle_length_m must be finite and > 0, got {lengths.tolist()}")
    arrays = {name: data.read(name, shape, "iu" if name in INTEGER_SIGNALS else "f") for name in needed[2:]}
    for name, enum in (("mode", Mode), ("solver_status", SolverStatus)):
        low, high = min(enum), max(enum)
        outside = (arrays[name] < low) | (arrays[name] > high)
        if outside.any():
            vehicle, step = (int(k[0]) for k in np.nonzero(outside))
            raise bad(
                f"{name} code {int(arrays[name][vehicle, step])} of vehicle {vehicle} at step {step} is not a "
                f"{enum.__name__} (codes {int(low)}..{int(high)})"
            )
    if (arrays["iterations"] < 0).any():
        raise bad(f"iterations must be >= 0, got {int(arrays['iterations'].min())}")
    per_vehicle: dict[str, Any] = {name: data.read(name, (n_vehicles,), "f") for name in settings}
    for name in VEHICLE_SETTINGS:
        if name in per_vehicle:
            continue
        old = meta["metadata"].get(name)  # versions 0 and 1 kept them as metadata lists
        ok = isinstance(old, list) and len(old) == n_vehicles
        ok = ok and all(v is None or (isinstance(v, int | float) and not isinstance(v, bool)) for v in old)
        if old is not None and not ok:
            raise bad(f"its metadata's {name!r} must be {n_vehicles} numbers (one per vehicle), got {_short(old)}")
        per_vehicle[name] = np.array([math.nan if v is None else v for v in old or [math.nan] * n_vehicles], float)
    lane_segments = _read_lane_segments(bad, meta["metadata"].get("lane_segments"), *arrays["gap_m"].shape)
    collisions = _read_collisions(bad, meta["collisions"], time_s, arrays["gap_m"], lane_segments)
    signals: dict[str, Any] = {name: arrays[name] for name in SIGNALS}
    return cls(
        scenario_name=meta["scenario_name"],
        time_s=time_s,
        vehicle_length_m=lengths,
        controller_names=tuple(meta["controller_names"]),
        collisions=tuple(collisions),
        wall_time_s=float("nan") if meta["wall_time_s"] is None else float(meta["wall_time_s"]),
        metadata=meta["metadata"],
        diagnostics={n: arrays[f"diagnostic__{n}"] for n in diagnostics_names},
        plant_signals={n: arrays[f"plant__{n}"] for n in plant_names},
        **signals,
        **per_vehicle,
    )


def _wall_time_ok(seconds: float) -> bool:
    """A wall time: NaN (not measured) or a finite number of seconds >= 0."""
    return math.isnan(seconds) or 0.0 <= seconds < math.inf


def _read_lane_segments(bad: Any, segments: Any, n_vehicles: int, n_steps: int) -> Any:
    """``metadata["lane_segments"]`` as :func:`~cacc_mpc.simulation.simulate` writes it (None
    when absent): [first step, end step, ahead] stretches in order within the run, ``ahead``
    one vehicle index (or −1) per vehicle, none its own."""
    if segments is None:
        return None
    ok = isinstance(segments, list) and bool(segments)
    end = 0
    for seg in segments if ok else ():
        ok = (
            isinstance(seg, list)
            and len(seg) == 3
            and all(type(v) is int for v in seg[:2])
            and seg[0] == end < seg[1] <= n_steps
            and isinstance(seg[2], list)
            and len(seg[2]) == n_vehicles
            and all(type(a) is int and -1 <= a < n_vehicles and a != i for i, a in enumerate(seg[2]))
        )
        if not ok:
            break
        end = seg[1]
    if not ok:
        raise bad(
            f"its metadata's 'lane_segments' must be [first step, end step, ahead] stretches from step 0 on, "
            f"ahead one index in -1..{n_vehicles - 1} per vehicle, got {_short(segments)}"
        )
    return segments


def _read_collisions(
    bad: Any, entries: list[list[Any]], time_s: np.ndarray, gap_m: np.ndarray, lane_segments: Any = None
) -> list[Collision]:
    """The collisions of a result file as :func:`~cacc_mpc.simulation.simulate` records them:
    each vehicle hit the vehicle ahead of it in the lane at that step (``leader_index =
    follower − 1`` where nobody entered or left; else the ``ahead`` of the file's
    ``metadata["lane_segments"]``, the imposed leader included, which can hit a car that
    entered ahead of it), at most once, all at one instant t_k of the time axis (a run stops
    at its first collision and records every hit of that step), with a recorded gap ≤ 0 at t_k."""
    n_vehicles = gap_m.shape[0]
    first, step = float(time_s[0]), (float(time_s[-1]) - float(time_s[0])) / max(time_s.size - 1, 1)
    collisions = []
    for entry in entries:
        t, follower, leader = entry
        lowest = 0 if lane_segments else 1
        if not (lowest <= follower < n_vehicles and 0 <= leader < n_vehicles and math.isfinite(t)):
            raise bad(
                f"collision {entry!r} must be [time_s, follower {lowest}..{n_vehicles - 1}, leader 0..{n_vehicles - 1}]"
            )
        ahead = follower - 1
        if lane_segments:
            k = round((float(t) - first) / step)
            ahead = next((seg[2][follower] for seg in lane_segments if seg[0] <= k < seg[1]), -1)
        if leader != ahead:
            raise bad(f"collision {entry!r}: vehicle {follower} can only hit the vehicle ahead of it, {ahead}")
        collisions.append(Collision(float(t), follower, leader))
    if len({c.follower for c in collisions}) < len(collisions):
        raise bad(f"collisions {_short(entries)} name one follower twice")
    if collisions:
        times = {c.time_s for c in collisions}
        instant = (collisions[0].time_s - first) / step
        if len(times) > 1 or not (0.0 <= instant <= time_s.size - 1 + 1e-6 and abs(instant - round(instant)) < 1e-6):
            raise bad(
                f"collisions {_short(entries)} must all lie at one instant of the time axis "
                f"[{first}, {float(time_s[-1])}] s (a run stops at its first collision)"
            )
        column = round(instant)
        for c in collisions:
            if not gap_m[c.follower, column] <= 0.0:
                raise bad(
                    f"collision {[c.time_s, c.follower, c.leader_index]}: the recorded gap of vehicle {c.follower} "
                    f"at that instant is {float(gap_m[c.follower, column])!r} m, not <= 0"
                )
    return collisions


def _read_meta(data: _Archive) -> dict[str, Any]:
    """The metadata of a result file, of the types :meth:`Result.save` writes."""
    bad = data.bad
    if "meta" not in data.members:
        raise bad("it has no 'meta' entry (not written by Result.save)")
    if data.members["meta"].file_size > MAX_META_BYTES:
        raise bad(f"its metadata takes {data.members['meta'].file_size} bytes, more than {MAX_META_BYTES}")
    text = data.read("meta", (), "U")
    try:
        meta = json.loads(str(text))
    except json.JSONDecodeError as err:
        raise bad(f"its metadata is not JSON ({err})") from None
    except RecursionError:
        raise bad(f"its metadata nests deeper than {MAX_META_DEPTH} levels") from None
    if not isinstance(meta, dict):
        raise bad("its metadata is not a JSON object")
    if _json_depth(meta) > MAX_META_DEPTH:
        raise bad(f"its metadata nests deeper than {MAX_META_DEPTH} levels")
    version = meta.get("format_version", 0)
    if (
        meta.get("format", FILE_FORMAT) != FILE_FORMAT
        or isinstance(version, bool)
        or not isinstance(version, int)
        or version < 0
    ):
        raise bad(
            f"format {meta.get('format')!r} version {version!r}, expected {FILE_FORMAT!r} version 0 to "
            f"{FILE_FORMAT_VERSION}"
        )
    if version > FILE_FORMAT_VERSION:
        raise bad(
            f"format version {version} is newer than this release reads ({FILE_FORMAT_VERSION}); "
            f"written by cacc_mpc {meta.get('package_version')}"
        )
    for key in ("scenario_name", "controller_names", "collisions", "wall_time_s", "metadata"):
        if key not in meta:
            raise bad(f"its metadata has no {key!r}")
    meta.setdefault("diagnostics", [])
    meta.setdefault("plant_signals", [])
    meta["format_version"] = version

    def is_number(value: Any) -> bool:
        return isinstance(value, int | float) and not isinstance(value, bool)

    def names(value: Any) -> bool:
        return isinstance(value, list) and all(isinstance(v, str) for v in value) and len(set(value)) == len(value)

    checks = {
        "scenario_name": (isinstance(meta["scenario_name"], str), "a string"),
        "controller_names": (_str_list(meta["controller_names"]), "a list of names"),
        "collisions": (
            isinstance(meta["collisions"], list)
            and all(
                isinstance(c, list) and len(c) == 3 and is_number(c[0]) and all(type(k) is int for k in c[1:])
                for c in meta["collisions"]
            ),
            "a list of [time_s, follower, leader]",
        ),
        "wall_time_s": (
            meta["wall_time_s"] is None
            or (is_number(meta["wall_time_s"]) and _wall_time_ok(float(meta["wall_time_s"]))),
            "a number of seconds >= 0 (or NaN)",
        ),
        "metadata": (isinstance(meta["metadata"], dict), "a JSON object"),
        "diagnostics": (names(meta["diagnostics"]), "a list of distinct names"),
        "plant_signals": (names(meta["plant_signals"]), "a list of distinct names"),
    }
    for key, (ok, expected) in checks.items():
        if not ok:
            raise bad(f"its metadata's {key!r} must be {expected}, got {_short(meta[key])}")
    if not meta["controller_names"]:
        raise bad("its metadata's 'controller_names' is empty (a run has at least the leader)")
    reserved = {"time_s", *SIGNALS}
    clash = [n for n in (*meta["diagnostics"], *meta["plant_signals"]) if n in reserved]
    if clash or set(meta["diagnostics"]) & set(meta["plant_signals"]):
        raise bad(
            f"its extra signals {clash or sorted(set(meta['diagnostics']) & set(meta['plant_signals']))} "
            "clash with other signals"
        )
    return meta


def _str_list(value: Any) -> bool:
    """A list of strings (controller names may repeat: every follower may run the same law)."""
    return isinstance(value, list) and all(isinstance(v, str) for v in value)


def _short(value: Any) -> str:
    """``repr(value)`` cut to a message's length."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _check_time_axis(bad: Any, time_s: np.ndarray) -> None:
    """A time axis t_k = t_0 + k·Δt: finite, Δt > 0 and every step Δt within 1e-6·Δt plus
    rounding (``np.arange(n) * dt`` is off by a few ulp of t at most)."""
    if not np.isfinite(time_s).all():
        raise bad("time_s holds NaN or infinite values")
    steps = np.diff(time_s)
    step = (time_s[-1] - time_s[0]) / (time_s.size - 1)
    tolerance = 1e-6 * abs(step) + 8 * np.finfo(float).eps * float(np.abs(time_s).max())
    worst = int(np.argmax(np.abs(steps - step)))
    if not step > 0 or abs(steps[worst] - step) > tolerance:
        raise bad(
            f"time_s must be equally spaced and increasing: step {worst} is {float(steps[worst])!r} s, "
            f"the mean step {float(step)!r} s"
        )


class Recorder:
    """Collects one run's samples into the arrays of a :class:`Result`.

    Column k holds the state at t_k and the command computed at t_k. The loop hands over
    whole vectors once per step (:meth:`sample`: contiguous rows of step-major buffers, no
    per-vehicle work); the gap, the range rate and TTC⁻¹ follow after the run from the
    recorded positions and speeds, and each message age from the recorded send time
    (:meth:`arrays`), by the same floating-point operations a per-step computation would
    do, so the values are the same to the last bit. ``controller_sample`` logs what a
    controller returned at its sample instant (solve time, iterations, its declared
    diagnostics, held until its next sample); ``plant_sample`` logs the signals a plant
    declares for the step [t_k, t_{k+1}).
    """

    def __init__(
        self,
        n_vehicles: int,
        n_steps: int,
        diagnostic_signals: list[tuple[str, ...]],
        plant_signals: tuple[str, ...],
    ) -> None:
        shape = (n_vehicles, n_steps)
        self.state = np.full((n_steps, 4, n_vehicles), np.nan)
        """Position, speed, acceleration and command of every vehicle, one (4, n) block per step."""
        self.mu_rows = np.full((n_steps, n_vehicles), np.nan)
        self.mu_estimate_rows = np.full((n_steps, n_vehicles), np.nan)
        self.send_time_rows = np.full((n_steps, n_vehicles), np.nan)
        self.mode_rows = np.zeros((n_steps, n_vehicles), dtype=np.int8)
        self.status_rows = np.zeros((n_steps, n_vehicles), dtype=np.int8)
        self._mode_bytes = self.mode_rows.reshape(-1).data  # views: the rows' own memory
        self._status_bytes = self.status_rows.reshape(-1).data
        """Flat byte views of the code rows: :meth:`sample` copies an ``array('b', codes)``
        into them, which refuses a float (``TypeError``) or a code beyond int8
        (``OverflowError``) where NumPy's assignment would truncate 2.999 to 2 silently, at
        the cost of NumPy's own list conversion."""
        self._n_vehicles = n_vehicles
        self.solve_time_s = np.full(shape, np.nan)
        self.iterations = np.zeros(shape, dtype=np.int32)
        self.plant = {name: np.full(shape, np.nan) for name in plant_signals}
        self._diag_names = diagnostic_signals
        names = dict.fromkeys(name for names in diagnostic_signals for name in names)
        self._diag = {name: np.full(shape, np.nan) for name in names}
        self._diag_rows = [[self._diag[name][j + 1] for name in names] for j, names in enumerate(diagnostic_signals)]
        self._diag_sampled = np.zeros(shape if names else (0, 0), dtype=bool)
        self.last_step = -1
        self._stop_step = -1
        self.constant_grip: tuple[np.ndarray, np.ndarray] | None = None
        """(μ, μ̂) when they stay the same all run: then :meth:`sample` ignores its ``mu`` and
        ``mu_estimate`` and every sampled column gets these."""

    @property
    def mode(self) -> np.ndarray:
        """vehicle × step mode codes recorded so far."""
        return self.mode_rows.T

    @property
    def solver_status(self) -> np.ndarray:
        """vehicle × step solver status codes recorded so far."""
        return self.status_rows.T

    def controller_sample(self, follower: int, step: int, command: Command) -> None:
        """Log ``command`` of follower ``follower`` (0-based) computed at ``step``: its
        diagnostics as a mapping with exactly the declared names, a sequence of the declared
        length in that order, or empty (NaN)."""
        vehicle = follower + 1
        self.solve_time_s[vehicle, step] = command.solve_time_s
        self.iterations[vehicle, step] = operator.index(command.iterations)  # 2.5 or -0.5: TypeError, not 2 or 0
        rows = self._diag_rows[follower]
        if rows:
            self._diag_sampled[vehicle, step] = True
            values: Any = command.diagnostics
            if not isinstance(values, tuple):
                values = named_diagnostics(self._diag_names[follower], values)
            for row, value in zip(rows, values or (np.nan,) * len(rows), strict=True):
                row[step] = value

    def sample(
        self,
        step: int,
        state: np.ndarray,
        mu: np.ndarray,
        mu_estimate: np.ndarray,
        send_time_s: np.ndarray,
        mode: list[int],
        status: list[int],
    ) -> None:
        """Record column ``step``: ``state`` = rows (position, speed, acceleration, command),
        the road μ and the estimate μ̂ under each vehicle, the send time of the newest message
        each holds from the vehicle ahead (NaN: none), the mode and status codes (integers:
        anything else, a float such as 2.999 included, raises ``TypeError`` or
        ``OverflowError`` and nothing of the column's codes is kept)."""
        self.state[step] = state
        if self.constant_grip is None:
            self.mu_rows[step] = mu
            self.mu_estimate_rows[step] = mu_estimate
        self.send_time_rows[step] = send_time_s
        start = step * self._n_vehicles
        end = start + self._n_vehicles
        self._mode_bytes[start:end] = array("b", mode)
        self._status_bytes[start:end] = array("b", status)
        self.last_step = step

    def plant_sample(self, step: int, signals: dict[str, np.ndarray]) -> None:
        """Log the plants' signals of the step starting at ``step`` (followers' rows)."""
        for name, values in signals.items():
            self.plant[name][1:, step] = values

    def final_state(self, step: int, state: np.ndarray) -> None:
        """The position, speed and acceleration at the instant a run stopped (a collision),
        in column ``step`` (no command, no measurement: those stay NaN)."""
        self.state[step, :3] = state[:3]
        self.last_step = self._stop_step = step

    def arrays(self, length_m: np.ndarray, segments: list[tuple[int, int, list[int]]]) -> dict[str, np.ndarray]:
        """The float signals of :data:`SIGNALS` but the message age, vehicle × step. Vehicle
        i's gap, range rate and TTC⁻¹ are to the vehicle ahead of it in the lane, which is
        ``ahead[i]`` over each of the ``segments`` (first step, end step, ahead) of
        :meth:`cacc_mpc.lane.Lane.segments`; NaN where it has none (not in the lane, nobody
        ahead) and outside the segments."""
        state = self.state
        x, v = state[:, 0, :], state[:, 1, :]
        n_steps, n = state.shape[0], state.shape[2]
        out: dict[str, np.ndarray] = {}
        gap = np.full((n, n_steps), np.nan)
        rate = np.full((n, n_steps), np.nan)
        for start, end, ahead in segments:
            rows = [i for i, a in enumerate(ahead) if a >= 0]
            if not rows:
                continue
            front = [ahead[i] for i in rows]
            behind_of: list[int] | slice = rows
            ahead_of: list[int] | slice = front
            if front == [i - 1 for i in rows] and rows == list(range(rows[0], rows[-1] + 1)):
                # each behind the row before it (a platoon in order): slices, the same values without copies
                behind_of, ahead_of = slice(rows[0], rows[-1] + 1), slice(rows[0] - 1, rows[-1])
            gap[behind_of, start:end] = (x[start:end, ahead_of] - length_m[ahead_of] - x[start:end, behind_of]).T
            rate[behind_of, start:end] = (v[start:end, ahead_of] - v[start:end, behind_of]).T
        if self._stop_step >= 0:
            rate[:, self._stop_step] = np.nan
        out["gap_m"], out["range_rate_mps"], out["ttc_inv_1ps"] = gap, rate, -rate / gap
        # one transposing copy of the four rows (each signal a vehicle × step block of it)
        # reads the step-major buffer in order, where four copies would each stride through it
        rows_of_state = np.ascontiguousarray(state.transpose(1, 2, 0))
        for k, name in enumerate(("position_m", "speed_mps", "accel_mps2", "accel_cmd_mps2")):
            out[name] = rows_of_state[k]
        if self.constant_grip is None:
            out["mu"] = np.ascontiguousarray(self.mu_rows.T)
            out["mu_estimate"] = np.ascontiguousarray(self.mu_estimate_rows.T)
        else:  # the same values in every sampled column, NaN after
            sampled = self.last_step + 1 if self._stop_step < 0 else self._stop_step
            for name, values in zip(("mu", "mu_estimate"), self.constant_grip, strict=True):
                out[name] = np.full((n, n_steps), np.nan)
                out[name][:, :sampled] = values[:, None]
        out["solve_time_s"] = self.solve_time_s
        return out

    def message_ages_s(self, time_s: np.ndarray) -> np.ndarray:
        """vehicle × step age of the newest message held from the vehicle ahead (NaN: none)."""
        return np.ascontiguousarray((time_s[:, None] - self.send_time_rows).T)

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
        if not self._diag:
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


def named_diagnostics(names: tuple[str, ...], values: Any) -> list[Any]:
    """The values of ``names`` from ``values``, a mapping that must hold exactly these names,
    or a sequence in that order (the positional form of earlier releases); a
    :class:`ValueError` names what is missing or unexpected."""
    if not isinstance(values, Mapping):
        return list(values)
    if not values:
        return []
    if values.keys() != set(names):
        missing = [n for n in names if n not in values]
        unknown = [k for k in values if k not in names]
        raise ValueError(f"diagnostics {dict(values)!r}: missing {missing}, not declared {unknown}")
    return [values[n] for n in names]
