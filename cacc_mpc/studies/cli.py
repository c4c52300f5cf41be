"""The ``sweep`` and ``study`` subcommands of ``cacc-mpc`` (registered by :mod:`cacc_mpc.cli`).

- ``cacc-mpc sweep SCENARIO [--controller NAME] --grid NAME=VALUES [--grid ...]
  [--seeds SEEDS] [--executor serial|processes|dask] [--dask ADDRESS] [--workers N]
  [--metric NAME ...] [--window-s START END] [--cache DIR | --no-cache] --out DIR`` writes
  ``sweep.csv``, ``sweep.parquet`` and a figure per metric (a heatmap when two grid names
  vary, mean over seeds; a line plot when one does).
- ``cacc-mpc study NAME --out DIR [--quick] [--duration-s S] [...]`` runs a built-in study
  (:data:`cacc_mpc.studies.STUDIES`) and writes its runs, summary and figure.

VALUES is ``start:stop:step`` (stop included within rounding), ``start:stop`` (step 1) or a
comma list (``0.02,0.05,0.1``, ``acc,cacc``); SEEDS has the same syntax (``0:4`` is five
seeds). The run cache defaults to ``OUT/cache``, so a stopped command resumes where it
stopped when run again; the tables of a finished sweep are only overwritten with ``--force``
(as the other commands do). The tables and figures are written into a staging folder and
moved into ``--out`` together once all are written, so a failed write leaves ``--out`` as it
was (:func:`cacc_mpc.cli_support.staged_outputs`).
"""

from __future__ import annotations

import argparse
import functools
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError
from .grid import parse_grid_option, parse_values
from .measures import METRICS
from .runner import EXECUTORS
from .scheduler import DEFAULT_CONNECT_TIMEOUT_S, check_timeout

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is written: `cacc-mpc --help` need not pay it


def _seeds(text: str) -> list[int]:
    seeds = parse_values(text, "--seeds")
    for s in seeds:
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise ConfigError(f"--seeds {text!r}: seeds must be integers >= 0, got {s!r}")
    return seeds


def _executor(args: argparse.Namespace) -> tuple[str, str | None]:
    if args.dask is not None:
        if args.executor not in (None, "dask"):
            raise ConfigError(f"--dask {args.dask!r} needs --executor dask, got --executor {args.executor}")
        from .scheduler import check_address

        try:
            check_address(args.dask)
        except ImportError:
            raise ConfigError("--dask needs dask.distributed: pip install 'cacc-mpc[dask]'") from None
        except ConfigError as err:
            raise ConfigError(f"--dask: {err}") from None
        return "dask", args.dask
    return args.executor or "processes", None


def _timeout(args: argparse.Namespace) -> None:
    try:
        check_timeout(args.connect_timeout_s)
    except ConfigError as err:
        raise ConfigError(f"--{err}".replace("connect_timeout_s", "connect-timeout-s", 1)) from None


def _utf8_path(text: str, option: str) -> Path:
    """``text`` as a path, refused when it is not valid UTF-8 (bytes that the file system
    decoded as surrogates): pyarrow and the printed summary need UTF-8 and would fail only
    after the work."""
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise ConfigError(f"{option} {text!r} is not a valid UTF-8 path; choose a name that is") from None
    return Path(text)


def parquet_ready(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with object columns Parquet can store: booleans with gaps as the nullable
    ``boolean`` dtype, numbers with gaps as float, any other mix as text."""
    import pandas as pd

    out = table.copy()
    for col in out.columns:
        if out[col].dtype != object:
            continue
        present = out[col].dropna()
        kinds = {type(v) for v in present}
        if kinds <= {bool}:
            out[col] = out[col].astype("boolean")
        elif kinds <= {int, float} and kinds:
            out[col] = pd.to_numeric(out[col], errors="coerce")
        elif not kinds <= {str}:
            out[col] = out[col].map(lambda v: None if v is None or (isinstance(v, float) and v != v) else str(v))
    return out


def write_tables(table: pd.DataFrame, out: Path, stem: str) -> tuple[list[Path], list[str]]:
    """``stem.csv`` and, with pyarrow installed, ``stem.parquet``; (files, notes)."""
    files, notes = [out / f"{stem}.csv"], []
    table.to_csv(files[0], index=False)
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        notes.append(f"{stem}.parquet not written: pyarrow is not installed (pip install 'cacc-mpc[studies]')")
        return files, notes
    parquet_ready(table).to_parquet(out / f"{stem}.parquet", index=False)
    files.append(out / f"{stem}.parquet")
    return files, notes


def window_text(window_s: tuple[float, float] | None) -> str:
    """How a table names its metric window: ``"the whole run"`` or ``"130–210 s"``."""
    return "the whole run" if window_s is None else f"{window_s[0]:g}–{window_s[1]:g} s"


def _status_line(table: pd.DataFrame) -> str:
    counts = table["status"].value_counts()
    parts = [f"{int(counts.get(s, 0))} {s}" for s in ("ok", "collision", "error")]
    return (
        f"{len(table)} runs: {', '.join(parts)} "
        f"({table.attrs.get('computed', 0)} computed, {table.attrs.get('cached', 0)} from the cache; "
        f"metrics over {window_text(table.attrs.get('window_s'))})"
    )


def _sweep(args: argparse.Namespace) -> int:
    from ..cli_support import _controller_name, _fresh_outputs, _replaceable, _say, _writable_dir, staged_outputs
    from ..scenarios import SCENARIOS
    from .plots import DEFAULT_PLOTTED, plot_sweep
    from .runner import sweep

    grid: dict[str, list[Any]] = {}
    for text in args.grid:
        name, values = parse_grid_option(text)
        if name in grid:
            raise ConfigError(f"--grid names {name!r} twice")
        grid[name] = values
    factory = SCENARIOS[args.scenario]
    if "controller" in grid:
        if args.controller is not None:
            raise ConfigError("--controller and --grid controller=... both given; use one")
        for name in grid["controller"]:
            _controller_name(str(name))
    else:
        factory = functools.partial(factory, controller=_controller_name(args.controller or "acc"))
    seeds = _seeds(args.seeds)
    executor, address = _executor(args)
    _timeout(args)
    out = _writable_dir(_utf8_path(args.out, "--out"), "--out")
    _fresh_outputs(out, ["sweep.csv", "sweep.parquet"], args.force)
    plotted = args.metric or DEFAULT_PLOTTED
    figures = [f"{kind}_{m}.png" for m in plotted for kind in ("heatmap", "line")]
    _replaceable(out, figures)  # figures are redrawn without --force, but not over a folder
    cache_path = Path(args.cache) if args.cache else out / "cache"  # Python's own file calls: any bytes
    cache = None if args.no_cache else _writable_dir(cache_path, "--cache")
    window = tuple(args.window_s) if args.window_s else None

    import matplotlib

    matplotlib.use("Agg")

    table = sweep(
        factory,
        grid,
        metrics=args.metric or None,
        seeds=seeds,
        executor=executor,
        address=address,
        cache_dir=cache,
        progress=not args.quiet,
        window_s=window,
        workers=args.workers,
        connect_timeout_s=args.connect_timeout_s,
    )
    # the tables and figures into a staging folder first, moved in whole: a failed write (a full
    # disk, a file-size limit) leaves --out as it was, with no truncated file and no table that
    # would refuse the rerun (the runs themselves are in the cache)
    tables = ["sweep.csv", "sweep.parquet"]
    table.insert(len(table.columns), "metric_window", window_text(window))  # the window, in the table itself
    with staged_outputs(out, order=tables, replaces=[*tables, *figures], prefix=".cacc-mpc-sweep-") as stage:
        staged, notes = write_tables(table, stage, "sweep")
        figure_paths, plot_notes = plot_sweep(table, list(grid), args.metric, stage)
    files = [out / p.name for p in staged]
    print(_status_line(table))
    print(f"wrote {', '.join(str(p) for p in files)} and {len(figure_paths)} figure(s)")
    for note in [*notes, *plot_notes]:
        _say(f"note: {note}")
    for row in table[table["status"] == "error"].head(5).itertuples(index=False):
        _say(f"error: {row.error}")
    return 0


def _study(args: argparse.Namespace) -> int:
    from ..cli_support import _fresh_outputs, _writable_dir
    from .builtin import QUICK, STUDIES

    executor, address = _executor(args)
    _timeout(args)
    out = _writable_dir(_utf8_path(args.out, "--out"), "--out")
    files = [f"{args.name}.csv", f"{args.name}_runs.csv", f"{args.name}.png"]
    _fresh_outputs(out, files, args.force)
    cache_path = Path(args.cache) if args.cache else out / "cache"  # Python's own file calls: any bytes
    cache = None if args.no_cache else _writable_dir(cache_path, "--cache")
    kwargs: dict[str, Any] = dict(QUICK[args.name]) if args.quick else {}
    if args.duration_s is not None:
        if not args.duration_s > 0:
            raise ConfigError(f"--duration-s must be > 0, got {args.duration_s}")
        kwargs["duration_s"] = args.duration_s

    import matplotlib

    matplotlib.use("Agg")

    result = STUDIES[args.name](
        **kwargs,
        seeds=_seeds(args.seeds),
        executor=executor,
        address=address,
        cache_dir=cache,
        progress=not args.quiet,
        workers=args.workers,
        connect_timeout_s=args.connect_timeout_s,
        out_dir=out,
    )
    print(result.summary.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(_status_line(result.runs))
    print(f"wrote {', '.join(str(p) for p in result.files)}")
    return 0


def _common(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", default="0", help="seeds: a:b (inclusive) or a comma list (default: 0)")
    parser.add_argument("--executor", choices=EXECUTORS, default=None, help="where runs go (default: processes)")
    parser.add_argument(
        "--dask", default=None, metavar="ADDRESS", help="Dask scheduler address (implies --executor dask)"
    )
    parser.add_argument(
        "--connect-timeout-s",
        type=float,
        default=DEFAULT_CONNECT_TIMEOUT_S,
        metavar="S",
        help=f"give up on a --dask scheduler that does not answer in S seconds (default {DEFAULT_CONNECT_TIMEOUT_S:g})",
    )
    parser.add_argument("--workers", type=int, default=None, help="worker processes (default: one per core)")
    parser.add_argument("--cache", default=None, metavar="DIR", help="run cache folder (default: OUT/cache)")
    parser.add_argument("--no-cache", action="store_true", help="keep no run cache")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    parser.add_argument("--force", action="store_true", help="overwrite the tables of an earlier sweep in --out")


def add_study_commands(sub: Any) -> None:
    """Register ``sweep`` and ``study`` on the subparsers ``sub`` of the main parser."""
    from ..controllers import available_controllers
    from ..scenarios import SCENARIOS
    from .builtin import STUDIES

    swp = sub.add_parser("sweep", help="a parameter sweep: table, Parquet and heatmaps")
    swp.add_argument("scenario", choices=sorted(SCENARIOS))
    swp.add_argument("--controller", default=None, help=f"one of {', '.join(available_controllers())} (default: acc)")
    swp.add_argument(
        "--grid",
        action="append",
        required=True,
        metavar="NAME=VALUES",
        help="grid name and values, e.g. controller.time_gap_s=0.3:1.2:0.1 or channel.latency_mean_s=0.02,0.05",
    )
    swp.add_argument(
        "--metric",
        action="append",
        choices=METRICS,
        default=None,
        metavar="NAME",
        help=f"a metric to record (repeat; default: all): {', '.join(METRICS)}",
    )
    swp.add_argument("--window-s", type=float, nargs=2, default=None, metavar=("START", "END"), help="metric window")
    _common(swp)
    swp.set_defaults(func=_sweep)
    sty = sub.add_parser("study", help="a built-in parameter study with its figure")
    sty.add_argument("name", choices=sorted(STUDIES))
    sty.add_argument("--quick", action="store_true", help="a tiny grid with short runs (seconds)")
    sty.add_argument("--duration-s", type=float, default=None, help="length of every run [s] (default: the scenarios')")
    _common(sty)
    sty.set_defaults(func=_study)
