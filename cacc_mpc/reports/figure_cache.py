"""The main job's figures, drawn once per set of cached results and code, copied thereafter.

``cacc-mpc reproduce`` with nothing changed reads every cached result again to draw the same
nine figures: profiled on the paper's 41 runs, reading 84 results (zlib) and drawing took
about 15 s of the 20 s of CPU of such a rerun. A figure is a function of the results it
shows, the package's code and matplotlib; so the figures drawn from a set of
:class:`~cacc_mpc.studies.paper_runs.StoredRun` runs are kept in the result cache, in the
folder ``figures-<key>``, and a later job of the same runs under the same code copies them.

The key is the SHA-256 of :func:`~cacc_mpc.studies.cache.code_hash`, matplotlib's version and
every run's name, controller, time gap and result file name (which holds the result's own
key: its scenario and the code). The MPC's solve-time figure shows step times measured once
per run and kept beside its result (:func:`cacc_mpc.reports.main_job.mpc_cpu_step_times`),
with the load of that measurement, so a copy shows what drawing it again would show. A job
with any run held in memory (a result that could not be written to the cache) has no key and
is drawn every time.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path

from ..studies.cache import code_hash
from ..studies.paper_runs import Run, StoredRun

PREFIX = "figures-"
"""Name prefix of a folder of kept figures in the result cache."""


def figure_key(runs: Sequence[Run]) -> tuple[str, Path] | None:
    """(key, cache folder) of the figures of ``runs``, or None when some run is not stored in
    one result cache (nothing to key the figures by)."""
    if not runs or not all(isinstance(r, StoredRun) for r in runs):
        return None
    folders = {r.path.parent for r in runs if isinstance(r, StoredRun)}
    if len(folders) != 1:
        return None
    import matplotlib

    digest = hashlib.sha256()
    for part in (code_hash(), matplotlib.__version__, *(f"{r.run}|{r.controller}|{r.time_gap_s!r}" for r in runs)):
        digest.update(f"{len(part)}:{part}".encode())
    for r in runs:
        name = r.path.name if isinstance(r, StoredRun) else ""
        digest.update(f"{len(name)}:{name}".encode())
    return digest.hexdigest(), folders.pop()


def restore(key: tuple[str, Path] | None, out: Path) -> list[Path] | None:
    """Copy the figures kept under ``key`` into ``out``; their paths there in the order they
    were drawn, or None when none are kept (or a file of them cannot be read)."""
    if key is None:
        return None
    folder = key[1] / f"{PREFIX}{key[0]}"
    order = folder / "order.txt"
    if not order.is_file():
        return None
    try:
        names = order.read_text(encoding="utf-8").split()
        out.mkdir(parents=True, exist_ok=True)
        return [Path(shutil.copyfile(folder / name, out / name)) for name in names]
    except OSError:
        return None


def keep(key: tuple[str, Path] | None, paths: Sequence[Path]) -> None:
    """Keep copies of the figures ``paths`` under ``key`` (written whole into a temporary
    folder, then renamed into place); a cache that cannot be written only means drawing them
    again next time."""
    if key is None:
        return
    target = key[1] / f"{PREFIX}{key[0]}"
    if target.exists():
        return
    try:
        staging = Path(tempfile.mkdtemp(prefix=f".{PREFIX}", dir=key[1]))
    except OSError:
        return
    try:
        for path in paths:
            shutil.copyfile(path, staging / path.name)
        (staging / "order.txt").write_text("\n".join(p.name for p in paths) + "\n", encoding="utf-8")
        os.replace(staging, target)
    except OSError:
        shutil.rmtree(staging, ignore_errors=True)
    else:
        return
    with contextlib.suppress(OSError):
        shutil.rmtree(staging)
