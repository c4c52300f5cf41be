"""The run cache of a study: one small JSON file per finished run.

A run's key is the SHA-256 of ``cacc_mpc.__version__``, the ``repr`` of the whole resolved
:class:`~cacc_mpc.scenario.Scenario` (its seed included) and the metric spec's key, so two
grid points that build the same scenario share one entry, and a new version of the package
or a changed metric recomputes. The file ``run-<key>.json`` holds the record (metrics,
status, error text, wall time) and, for a reader, the scenario's repr.

Files are written whole: to a temporary file in the same folder, then :func:`os.replace`,
which is atomic on POSIX and Windows. A sweep stopped at any instant (Ctrl-C, a killed
worker, a power cut after the rename) therefore leaves only complete records; a temporary
file left behind is ignored. JSON keeps floats exactly (shortest repr round trip) and writes
NaN and ±inf as ``NaN`` and ``Infinity``, which Python's json reads back.

A record is data, never code: it is read with :func:`json.load` only, and one that does not
have the shape :meth:`RunCache.store` writes (a ``metrics`` object of scalars, a known
``status``, an ``error`` text or null, a number of seconds), that is larger than
:data:`MAX_RECORD_BYTES` or nested too deep to parse counts as missing, so the run is
computed again and the record rewritten.

Whole results (the main job's runs, whose figures need every signal) are cached the same
way by :class:`ResultCache`: one checked ``.npz`` per run (:meth:`Result.save
<cacc_mpc.result.Result.save>`, read back by :meth:`Result.load <cacc_mpc.result.Result.load>`),
keyed by the scenario's repr (its controller settings and seed included) and
:func:`code_hash`, a hash of every source file of the package rather than its version: a
result is reused only by the very code that computed it, so an edit of any module, a
release or not, recomputes the runs. A file that cannot be read as a result counts as
missing and is computed again.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import os
import stat
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, ConfigTypeError, ResultFileError

if TYPE_CHECKING:
    from ..result import Result
    from ..scenario import Scenario

PREFIX = "run-"
SUFFIX = ".json"
STATUSES = ("ok", "collision", "error")
"""The status of a run (see :mod:`cacc_mpc.studies.runner`)."""
MAX_RECORD_BYTES = 64 * 1024 * 1024
"""Largest record file read [bytes]. A record is the metrics and the scenario's repr, which
grows with the number of followers; the bound leaves room for very long platoons and keeps a
planted giant file from being read into memory."""
_SCALARS = (type(None), bool, int, float, str)


def valid_record(record: Any, key: str) -> bool:
    """Whether ``record`` has the shape of a record of ``key`` as :meth:`RunCache.store` writes it."""
    if not isinstance(record, dict) or record.get("key") != key:
        return False
    metrics, error, wall = record.get("metrics"), record.get("error", 0), record.get("wall_time_s")
    return (
        isinstance(metrics, dict)
        and all(isinstance(v, _SCALARS) for v in metrics.values())
        and record.get("status") in STATUSES
        and (error is None or isinstance(error, str))
        and isinstance(wall, int | float)
        and not isinstance(wall, bool)
    )


def run_key(scenario_repr: str, metric_key: str, version: str) -> str:
    """Hex SHA-256 of the version, the scenario's repr and the metric spec's key."""
    text = json.dumps({"version": version, "scenario": scenario_repr, "metrics": metric_key}, sort_keys=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


class CacheWarning(UserWarning):
    """Records of the run cache that cannot be used (computed again, not cached)."""


class RunCache:
    """The folder ``path`` of one-file-per-run records (created if needed).

    ``unusable`` lists the record paths found taken by something that is not a regular file
    (a folder, a FIFO, a device): such a run is computed again and its record is not written,
    since writing it would need the folder removed, which is not the cache's to do.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        if not isinstance(path, str | os.PathLike):
            raise ConfigTypeError(f"cache_dir must be a folder path (str or os.PathLike) or None, got {path!r}")
        if isinstance(path, str) and not path:
            raise ConfigError('cache_dir is empty (""), which would be the current folder; give a folder or None')
        self.unusable: list[Path] = []
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise ConfigError(f"cache_dir {str(self.path)!r} cannot be created: {err.strerror or err}") from None

    def file(self, key: str) -> Path:
        return self.path / f"{PREFIX}{key}{SUFFIX}"

    def load(self, key: str) -> dict[str, Any] | None:
        """The record of ``key``, None when there is none, it cannot be read or it does not
        have a record's shape (:func:`valid_record`)."""
        path = self.file(key)
        try:
            if not stat.S_ISREG(path.stat().st_mode):  # a FIFO or a device would block or never end
                self._unusable(path)
                return None
            with path.open("rb") as fh:
                data = fh.read(MAX_RECORD_BYTES + 1)
            if len(data) > MAX_RECORD_BYTES:
                return None
            record = json.loads(data.decode("utf-8"))
        except (OSError, ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
            return None
        return record if valid_record(record, key) else None

    def _unusable(self, path: Path) -> None:
        if path not in self.unusable:
            self.unusable.append(path)

    def store(self, key: str, record: dict[str, Any]) -> Path | None:
        """Write ``record`` (with its key) atomically; returns the file, or None when its name
        is taken by something other than a regular file (listed in ``unusable``)."""
        target = self.file(key)
        try:
            taken = not stat.S_ISREG(target.stat().st_mode)
        except FileNotFoundError:
            taken = False
        except OSError:  # cannot be looked at: os.replace will say why
            taken = False
        if taken:
            self._unusable(target)
            return None
        fd, tmp = tempfile.mkstemp(prefix=f".{PREFIX}{key[:12]}-", suffix=".tmp", dir=self.path)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as fh:
                json.dump({**record, "key": key}, fh)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, target)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return target

    def keys(self) -> set[str]:
        """Keys of every complete record in the folder."""
        return {p.name[len(PREFIX) : -len(SUFFIX)] for p in self.path.glob(f"{PREFIX}*{SUFFIX}")}


PACKAGE_DIR = Path(__file__).resolve().parents[1]
"""The folder of the ``cacc_mpc`` package whose files :func:`code_hash` reads."""
CACHE_DIR_ENV = "CACC_MPC_CACHE_DIR"
"""Environment variable naming the default folder of the result cache (:func:`default_cache_dir`)."""
CACHE_COMPRESSLEVEL = 1
"""zlib level of the cached result files: the fastest, 0.28 s against 0.64 s at the default
level for an 8-car, 300 s MPC run (40 MB in memory), 8.2 MB against 8.0 MB on disk."""
RESULT_PREFIX = "result-"
RESULT_SUFFIX = ".npz"
STEP_TIMES_PREFIX = "mpc-step-cpu-"
"""File name prefix of a run's measured per-step MPC QP CPU times beside its result file."""


def code_hash(package_dir: str | os.PathLike[str] | None = None) -> str:
    """Hex SHA-256 of the package's source: every file under ``package_dir`` (the installed
    ``cacc_mpc`` by default) but compiled bytecode, by path relative to it and content, in
    sorted order. Any edit of a module, a template or the packaged data changes it, whatever
    the version says; the same files give the same hash on any machine. The default is
    computed once per process (about 1 MB of files)."""
    if package_dir is None:
        return _own_code_hash()
    return _hash_tree(Path(package_dir))


@functools.cache
def _own_code_hash() -> str:
    return _hash_tree(PACKAGE_DIR)


def _hash_tree(root: Path) -> str:
    digest = hashlib.sha256()
    files = sorted(
        p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts and p.suffix not in (".pyc", ".pyo")
    )
    for path in files:
        rel = path.relative_to(root).as_posix().encode("utf-8")
        data = path.read_bytes()
        digest.update(b"%d:%s%d:" % (len(rel), rel, len(data)))  # lengths first: no two trees hash alike
        digest.update(data)
    return digest.hexdigest()


def result_key(scenario: Scenario) -> str:
    """The key of ``scenario``'s whole result: :func:`run_key` of its repr under
    :func:`code_hash` (``"result"`` in place of a metric spec)."""
    return run_key(repr(scenario), "result", code_hash())


def default_cache_dir() -> Path:
    """Where the main job caches its results unless told otherwise: ``$CACC_MPC_CACHE_DIR``,
    else ``$XDG_CACHE_HOME/cacc_mpc/results``, else ``~/.cache/cacc_mpc/results`` (the XDG
    base directory convention; a user's cache, never the output folder, so ``docs/`` and
    ``--out`` hold only what they publish)."""
    named = os.environ.get(CACHE_DIR_ENV)
    if named:
        return Path(named)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cacc_mpc" / "results"


class ResultCache:
    """The folder ``path`` of one ``result-<key>.npz`` per run (created if needed); the
    key is :func:`result_key`."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self._folder = RunCache(path)  # the same checks of the folder
        self.path = self._folder.path

    def file(self, key: str) -> Path:
        return self.path / f"{RESULT_PREFIX}{key}{RESULT_SUFFIX}"

    def has(self, key: str) -> bool:
        """Whether a result file of ``key`` is there (it is checked when loaded)."""
        path = self.file(key)
        return path.is_file() and stat.S_ISREG(path.stat().st_mode)

    def load(self, key: str) -> Result | None:
        """The result of ``key``, None when there is none or its file is not a readable result."""
        from ..result import Result

        if not self.has(key):
            return None
        try:
            return Result.load(self.file(key))
        except ResultFileError:
            return None

    def store(self, key: str, result: Result) -> Path:
        """Save ``result`` as the file of ``key`` (written whole, renamed into place); returns it."""
        return result.save(self.file(key), compresslevel=CACHE_COMPRESSLEVEL)


def step_times_file(result_file: str | os.PathLike[str]) -> Path | None:
    """Where the MPC step times of the result file ``result_file`` are kept:
    ``mpc-step-cpu-<key>.npz`` beside ``result-<key>.npz`` (the same key: the scenario and the
    package's code); None for a file not named as a cached result."""
    path = Path(result_file)
    if not path.name.startswith(RESULT_PREFIX):
        return None
    return path.with_name(STEP_TIMES_PREFIX + path.name[len(RESULT_PREFIX) :])


def store_step_times(path: Path | None, cpu_s: Any, load: str) -> None:
    """Write per-step CPU times [s] and the load text of their measurement to ``path`` (whole:
    a temporary file renamed into place); a file that cannot be written only means measuring
    again next time."""
    import numpy as np

    if path is None:
        return
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as fh:
            np.savez(fh, cpu_s=np.asarray(cpu_s, dtype=float), load=np.array(load))
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            tmp.unlink()


def load_step_times(path: Path | None) -> tuple[Any, str] | None:
    """(per-step CPU times [s], load text when measured) from ``path`` (no pickles); None if
    absent or unreadable."""
    import numpy as np

    if path is None or not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return np.array(data["cpu_s"], dtype=float), str(data["load"])
    except (OSError, ValueError, KeyError):
        return None
