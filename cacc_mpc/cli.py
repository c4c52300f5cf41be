"""Command line of cacc_mpc.

- ``cacc-mpc run SCENARIO --controller NAME [--time-gap-s H] [--mu MU] [--seed N]
  [--period-s T] [--n-vehicles N] [--latency-s S] [--loss-probability P] [--loss-model M]
  [--window-s START END] [--format npz|parquet|csv|mat ...] --out DIR`` (or ``run --scenario
  FILE.toml``) writes ``result.npz`` (:meth:`Result.save <cacc_mpc.result.Result.save>`) and,
  with pyarrow, ``result.parquet`` (one row per vehicle and sample, the controllers'
  diagnostics included; ``--format`` chooses, ``csv`` and ``mat`` on request), ``metrics.csv``
  (one row per vehicle, :func:`cacc_mpc.metrics.summarize` over the window, plus the string
  gains), ``overview.png`` and ``scenario.toml`` (the run's exact setup).
- ``cacc-mpc reproduce --out DIR [--doc FILE] [--cache-dir DIR | --no-cache]`` runs the
  paper's four runs for the paper's controllers, the MPC and the CTG law
  (:mod:`cacc_mpc.reports.main_job`; each result cached by scenario and code hash,
  :class:`cacc_mpc.studies.cache.ResultCache`, so a rerun of unchanged code simulates nothing) and writes
  ``reproduction.csv`` (one row per run), ``followers.csv`` (one row per run and follower),
  ``metrics.csv``/``metrics.md`` (safety over every follower, comfort of the last car, the
  paper's values) and the figures (and, with ``--doc``, the Markdown report of the paper's
  controllers).
- ``cacc-mpc cosim SCENARIO [--controller NAME] [--network straight|on_ramp] [--lanes N]
  [--traffic-veh-h F] [--ramp-veh-h F] [--reference MODEL] --out DIR`` runs the scenario's
  platoon inside SUMO (:mod:`cacc_mpc.cosim`, the ``sumo`` extra) with SUMO traffic around
  it, or with a SUMO/Plexe model as the followers' law, and writes the result files as ``run``
  does (``--format``), ``metrics.csv``, ``scenario.toml`` and SUMO's ``fcd.xml``; a SUMO that stops early leaves
  the partial result and ``incomplete.txt``.
- ``cacc-mpc cosim-study --out DIR [--seeds N] [--rates 0,25,50,75,100] [--laws mpc,cacc,ploeg,acc]``
  runs the mixed-traffic study in SUMO (:mod:`cacc_mpc.cosim.study`) and writes its per-run
  and summary tables and its figures (:mod:`cacc_mpc.cli_cosim`).
- ``cacc-mpc controllers`` lists the controller names ``--controller`` accepts.

Every input is checked before anything runs: output folders and files (writable, UTF-8
names, a file name where a file is expected), the report template's placeholders, the
``bench`` rows asked for; files already in an output folder are not overwritten without
``--force``, and ``run``, ``reproduce`` and ``sweep`` write their files into a staging
folder inside ``--out`` and move them in only when all are written
(:func:`cacc_mpc.cli_support.staged_outputs`), so a failed output (a full disk, a file-size
limit) never leaves a truncated file or a folder mixing two runs.
A second command on an ``--out`` a running one holds is refused (``OUT/.cacc-mpc.lock``,
:func:`cacc_mpc.cli_support._lock_out`). Messages are printed with their control characters
escaped, and characters the terminal's encoding lacks as backslash escapes.
Exit status: 0 done; 2 bad input, an output that cannot be written, or files that would be
overwritten (one line on stderr); 3 ``run`` finished but a vehicle collided (the files are
written); 130 interrupted by Ctrl-C (one line on stderr).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from . import __version__
from .cli_support import (
    _controller_name,
    _fresh_outputs,
    _printable_path,
    _release_locks,
    _say,
    _writable_dir,
    _writable_file,
    _write_whole,
    staged_outputs,
)
from .controllers import available_controllers
from .errors import CaccError, ConfigError, printable

if TYPE_CHECKING:
    from .scenario import Scenario

EXIT_COLLISION = 3
"""Exit status of ``cacc-mpc run`` when a vehicle collided."""
EXIT_INTERRUPTED = 130
"""Exit status after Ctrl-C (128 + SIGINT, as shells report a command stopped by it)."""
RUN_TABLES = ("metrics.csv", "overview.png", "scenario.toml")
"""What ``run`` writes into ``--out`` beside the result files; ``scenario.toml`` is the run's
exact setup (:meth:`Scenario.to_toml <cacc_mpc.scenario.Scenario.to_toml>`: ``run --scenario``
repeats it)."""
RESULT_FORMATS = ("npz", "parquet", "csv", "mat")
"""The result files ``run --format`` writes (:data:`cacc_mpc.result.RESULT_FORMATS`, spelled out
here so that ``--help`` does not import pandas)."""
RUN_OUTPUTS = tuple(f"result.{fmt}" for fmt in RESULT_FORMATS) + RUN_TABLES
"""Every file ``run`` may write into ``--out``: ``result.npz`` (:meth:`Result.save
<cacc_mpc.result.Result.save>`, loads back with ``Result.load``), ``result.parquet``,
``result.csv``, ``result.mat`` (``--format``) and :data:`RUN_TABLES`."""


def run_formats(asked: list[str] | None) -> list[str]:
    """The result files ``run`` writes: those ``--format`` asked for, in the order of
    :data:`~cacc_mpc.result.RESULT_FORMATS`; by default ``npz`` and, where pyarrow is installed,
    ``parquet``. ``parquet`` asked for without pyarrow is refused before the run."""
    from .result import parquet_available

    if not asked:
        return ["npz", "parquet"] if parquet_available() else ["npz"]
    if "parquet" in asked and not parquet_available():
        raise ConfigError("--format parquet needs pyarrow, which is not installed (pip install 'cacc-mpc[studies]')")
    return [fmt for fmt in RESULT_FORMATS if fmt in asked]


def _run_scenario(args: argparse.Namespace) -> Scenario:
    """The scenario of ``run``: a factory with the options, or a scenario file (``--scenario``)
    that fixes everything but the seed; checked before any work."""
    from dataclasses import replace

    from .channel import ChannelConfig
    from .scenario import Scenario
    from .scenarios import make_scenario

    channel_options = {
        "--latency-s": args.latency_s, "--loss-probability": args.loss_probability, "--loss-model": args.loss_model,
    }  # fmt: skip
    factory_options = {
        "--controller": args.controller, "--time-gap-s": args.time_gap_s, "--mu": args.mu,
        "--period-s": args.period_s, "--plant": args.plant, "--n-vehicles": args.n_vehicles,
        "--leader-lag-s": args.leader_lag_s, **channel_options,
    }  # fmt: skip
    if (args.scenario is None) == (args.scenario_file is None):
        raise ConfigError("run needs a SCENARIO name or --scenario FILE.toml, not both and not neither")
    if args.scenario_file is not None:
        given = [name for name, value in factory_options.items() if value is not None]
        if given:
            raise ConfigError(f"--scenario {args.scenario_file!r} fixes the whole setup: drop {', '.join(given)}")
        scenario = Scenario.from_toml(Path(args.scenario_file))
        return scenario if args.seed is None else replace(scenario, seed=args.seed)
    kwargs: dict[str, object] = {
        "controller": _controller_name(args.controller or "acc"),
        "time_gap_s": args.time_gap_s,
    }
    if args.mu is not None:
        kwargs["mu"] = args.mu
    if args.seed is not None:
        kwargs["seed"] = args.seed
    if args.period_s is not None:
        if args.scenario != "paper_oscillation":
            raise ConfigError(f"--period-s applies to paper_oscillation only, not to {args.scenario}")
        kwargs["period_s"] = args.period_s
    if args.plant is not None:
        kwargs["plant"] = args.plant
    if args.n_vehicles is not None:
        kwargs["n_vehicles"] = args.n_vehicles
    if args.leader_lag_s is not None:
        kwargs["leader_lag_s"] = _leader_lag(args.leader_lag_s)
    if any(value is not None for value in channel_options.values()):
        channel = ChannelConfig() if args.latency_s is None else ChannelConfig().with_latency(args.latency_s)
        if args.loss_probability is not None:
            channel = replace(channel, loss_probability=args.loss_probability)
        if args.loss_model is not None:
            channel = replace(channel, loss_model=args.loss_model)
        kwargs["channel"] = channel
    return make_scenario(args.scenario, **kwargs)


LEADER_LAG_HELP = (
    "the leader's lag [s], declared over V2V; none: it follows its profile exactly and declares nothing "
    "(default: none in the paper's runs, the followers' plant lag in the others)"
)


def _leader_lag(text: str) -> float | str | None:
    """``--leader-lag-s``: ``none`` (a lag-free leader), ``plant`` (the followers' plant lag) or seconds."""
    from .scenarios import PLANT_LAG

    if text.lower() == "none":
        return None
    if text.lower() == PLANT_LAG:
        return PLANT_LAG
    try:
        return float(text)
    except ValueError:
        raise ConfigError(f"--leader-lag-s must be none, plant or a lag in seconds, got {text!r}") from None


def _run(args: argparse.Namespace) -> int:
    from .scenarios import OSCILLATION_WINDOW_S

    scenario = _run_scenario(args)
    seeds = _run_seeds(args)
    window: tuple[float, float] | None = OSCILLATION_WINDOW_S if scenario.name == "paper_oscillation" else None
    if args.window_s:
        window = (float(args.window_s[0]), float(args.window_s[1]))
    if window is not None and not (0.0 <= window[0] < window[1] <= scenario.duration_s):
        raise ConfigError(
            f"--window-s {window[0]:g} {window[1]:g} must lie within the run's 0 … {scenario.duration_s:g} s"
        )
    formats = run_formats(args.format)
    out = _writable_dir(Path(args.out), "--out")
    earlier = _seed_files(out)  # an earlier run --seeds: overwritten or removed, so --force
    if seeds is None:
        _fresh_outputs(out, [*RUN_OUTPUTS, *earlier], args.force)
        return _run_one(scenario, window, formats, out, args.progress, earlier)
    names = [seed_result_name(seed, fmt) for seed in seeds for fmt in formats]
    _fresh_outputs(out, sorted({*names, *RUN_OUTPUTS, *earlier}), args.force)
    return _run_seeds_of(scenario, seeds, window, formats, out, args.progress, earlier)


def _seed_files(out: Path) -> list[str]:
    """The result files of an earlier ``run --seeds`` in ``out`` (:func:`seed_result_name`)."""
    pattern = re.compile(rf"result_seed\d+\.({'|'.join(RESULT_FORMATS)})")
    return sorted(p.name for p in out.iterdir() if pattern.fullmatch(p.name) and p.is_file()) if out.is_dir() else []


def _run_seeds(args: argparse.Namespace) -> list[int] | None:
    """The seeds of ``run --seeds START:STOP[:STEP]`` (or a list, as ``sweep --seeds``), None without it."""
    if args.seeds is None:
        return None
    if args.seed is not None:
        raise ConfigError(f"run takes --seed {args.seed} or --seeds {args.seeds!r}, not both")
    from .studies.cli import _seeds

    seeds = _seeds(args.seeds)
    twice = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if twice:
        raise ConfigError(f"--seeds {args.seeds!r}: seed {twice[0]} is given more than once")
    return seeds


def seed_stem(seed: int) -> str:
    """The result files' stem of one seed of ``run --seeds``: ``result_seed<k>``."""
    return f"result_seed{seed}"


def seed_result_name(seed: int, fmt: str) -> str:
    """The result file of one seed of ``run --seeds``: ``result_seed<k>.<format>``."""
    return f"{seed_stem(seed)}.{fmt}"


def _run_one(
    scenario: Scenario,
    window: tuple[float, float] | None,
    formats: list[str],
    out: Path,
    progress: bool,
    earlier: list[str],
) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import metrics
    from .plotting import plot_overview
    from .simulation import simulate

    result = simulate(scenario, progress=progress)
    table = _run_table(result, window)
    with staged_outputs(out, order=RUN_TABLES, replaces=[*RUN_OUTPUTS, *earlier], prefix=".cacc-mpc-run-") as stage:
        written = write_result_files(result, stage, formats)
        table.to_csv(stage / "metrics.csv", index=False)
        (stage / "scenario.toml").write_text(scenario.to_toml(), encoding="utf-8")
        fig = plot_overview(result)
        fig.savefig(stage / "overview.png", dpi=110)
        plt.close(fig)
    span = "the whole run" if window is None else f"{window[0]:g}–{window[1]:g} s"
    print(f"{scenario.name}: {scenario.description} (metrics over {span}; seed {scenario.seed})")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"wall time {result.wall_time_s:.2f} s ({load_text()}); wrote {out}/{', '.join((*written, *RUN_TABLES))}")
    if result.collisions:
        hits = metrics.collision_table(result)
        print(
            "collisions (the figures above end there): "
            + ", ".join(
                f"vehicle {int(c.follower)} at {c.time_s:.2f} s at {c.impact_speed_mps:.2f} m/s"
                for c in hits.itertuples()
            )
        )
        return EXIT_COLLISION
    return 0


def _run_table(result: Any, window: tuple[float, float] | None) -> Any:
    """``metrics.summarize`` of ``result`` in ``window`` with each follower's L2 string gain."""
    from . import metrics

    table = metrics.summarize(result, window_s=window)
    gains = metrics.string_gain(result, window_s=window)
    table["string_gain_accel_l2"] = [float("nan"), *gains.tolist()]
    return table


def _run_seeds_of(
    scenario: Scenario,
    seeds: list[int],
    window: tuple[float, float] | None,
    formats: list[str],
    out: Path,
    progress: bool,
    earlier: list[str],
) -> int:
    """``run --seeds``: the scenario once per seed, a result file per seed
    (:func:`seed_result_name`), one ``metrics.csv`` with a ``seed`` column, the scenario file
    and overview of the first seed; printed: per seed the worst follower's smallest gap and
    largest RMS acceleration, and their mean ± 95 % interval over the seeds
    (:func:`cacc_mpc.plotting.mean_interval`)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    from .plotting import mean_interval, plot_overview
    from .simulation import simulate

    tables, lines, collided, wall = [], [], [], 0.0
    with staged_outputs(out, order=RUN_TABLES, replaces=[*RUN_OUTPUTS, *earlier], prefix=".cacc-mpc-run-") as stage:
        for k, seed in enumerate(seeds):
            seeded = scenario.replace(seed=seed)
            result = simulate(seeded, progress=progress)
            wall += result.wall_time_s
            write_result_files(result, stage, formats, stem=seed_stem(seed))
            table = _run_table(result, window)
            table.insert(0, "seed", seed)
            tables.append(table)
            followers = table[table["vehicle"] > 0]
            worst_gap = followers.loc[followers["min_gap_m"].idxmin()] if followers["min_gap_m"].notna().any() else None
            hits = sorted({int(c.follower) for c in result.collisions})
            collided.append(bool(hits))
            lines.append(
                f"seed {seed}: smallest gap "
                + (
                    f"{worst_gap['min_gap_m']:.2f} m (vehicle {int(worst_gap['vehicle'])})"
                    if worst_gap is not None
                    else "–"
                )
                + f", largest RMS acceleration {followers['rms_accel_mps2'].max():.4g} m/s²"
                + (f", collision of vehicle(s) {', '.join(map(str, hits))}" if hits else "")
            )
            if k == 0:
                (stage / "scenario.toml").write_text(seeded.to_toml(), encoding="utf-8")
                fig = plot_overview(result)
                fig.savefig(stage / "overview.png", dpi=110)
                plt.close(fig)
        everything = pd.concat(tables, ignore_index=True)
        everything.to_csv(stage / "metrics.csv", index=False)
    span = "the whole run" if window is None else f"{window[0]:g}–{window[1]:g} s"
    print(f"{scenario.name}: {scenario.description} (metrics over {span}; {len(seeds)} seeds)")
    print("\n".join(lines))
    followers = everything[everything["vehicle"] > 0]
    per_seed = followers.groupby("seed")
    for column, what in (
        ("min_gap_m", "smallest gap of any follower [m]"),
        ("rms_accel_mps2", "largest RMS acceleration of any follower [m/s²]"),
    ):
        values = (per_seed[column].min() if column == "min_gap_m" else per_seed[column].max()).to_numpy(dtype=float)
        mean, half = mean_interval(values)
        print(f"{what}: mean {mean:.4g} ± {half:.2g} (95 % interval of the mean over {len(values)} seeds)")
    print(f"collisions in {sum(collided)} of {len(seeds)} seeds")
    files = f"result_seed<k> ({', '.join(formats)}), {', '.join(RUN_TABLES)}"
    print(f"wall time {wall:.2f} s ({load_text()}); wrote {out}/ {files}")
    return EXIT_COLLISION if any(collided) else 0


def write_result_files(result: Any, folder: Path, formats: list[str], stem: str = "result") -> list[str]:
    """Write ``result`` into ``folder`` as ``<stem>.<format>`` for each of ``formats``
    (:func:`run_formats`); returns the file names."""
    writers = {"npz": result.save, "parquet": result.to_parquet, "csv": result.to_csv, "mat": result.to_mat}
    names = [f"{stem}.{fmt}" for fmt in formats]
    for fmt, name in zip(formats, names, strict=True):
        writers[fmt](folder / name)
    return names


def load_text() -> str:
    """The machine's load for a timing line: ``"load average 1.3 on 2 CPUs"`` (the 1-minute
    average of :func:`os.getloadavg`; ``"load unknown"`` where the system has none)."""
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        return "load unknown"
    return f"load average {load:.1f} on {os.cpu_count() or 1} CPUs"


COSIM_TABLES = ("metrics.csv", "scenario.toml", "fcd.xml", "incomplete.txt")
COSIM_OUTPUTS = tuple(f"result.{fmt}" for fmt in RESULT_FORMATS) + COSIM_TABLES
"""What ``cosim`` may write into ``--out``: the result files as ``run`` writes them
(``--format``), ``fcd.xml`` (SUMO's floating-car data, for sumo-gui) and ``incomplete.txt``
(only when SUMO stopped early, the reason; the result is then partial)."""


def _cosim(args: argparse.Namespace) -> int:
    import shutil

    from . import metrics
    from .cosim import HumanTraffic, OnRamp, StraightRoad, cosimulate
    from .cosim.loop import CosimError
    from .cosim.reference import REFERENCE_MODELS, run_reference

    scenario = _run_scenario(args)
    if args.reference is not None and args.reference not in REFERENCE_MODELS:
        raise ConfigError(f"--reference must be one of {sorted(REFERENCE_MODELS)}, got {args.reference!r}")
    flows = {"main": args.traffic_veh_h}
    if args.network == "on_ramp":
        network: StraightRoad | OnRamp = OnRamp(n_lanes=args.lanes, length_m=args.length_m)
        flows["ramp"] = args.ramp_veh_h
    else:
        if args.ramp_veh_h:
            raise ConfigError("--ramp-veh-h needs --network on_ramp")
        network = StraightRoad(n_lanes=args.lanes)
    traffic = HumanTraffic(flows) if any(flows.values()) else None
    formats = run_formats(args.format)
    out = _writable_dir(Path(args.out), "--out")
    _fresh_outputs(out, list(COSIM_OUTPUTS), args.force)
    failure: CosimError | None = None
    fcd = None
    if args.reference is not None:
        if traffic is not None:
            raise ConfigError("--reference runs the platoon alone (the reference models in SUMO): drop the traffic")
        result = run_reference(scenario, args.reference)
    else:
        work = out / ".cacc-mpc-cosim-sumo"
        try:
            co = cosimulate(scenario, network, traffic=traffic, workdir=work, progress=args.progress)
            result, fcd = co.result, co.fcd_path
        except CosimError as err:
            if err.partial is None:
                raise
            failure, result, fcd = err, err.partial, work / "fcd.xml"
    table = metrics.summarize(result)
    table["string_gain_accel_l2"] = [float("nan"), *metrics.string_gain(result).tolist()]
    with staged_outputs(out, order=COSIM_TABLES, replaces=COSIM_OUTPUTS, prefix=".cacc-mpc-cosim-") as stage:
        written = write_result_files(result, stage, formats)
        table.to_csv(stage / "metrics.csv", index=False)
        (stage / "scenario.toml").write_text(scenario.to_toml(), encoding="utf-8")
        if fcd is not None and fcd.exists():
            shutil.move(str(fcd), stage / "fcd.xml")
        if failure is not None:
            (stage / "incomplete.txt").write_text(str(failure) + "\n", encoding="utf-8")
    shutil.rmtree(out / ".cacc-mpc-cosim-sumo", ignore_errors=True)
    if failure is not None:
        raise CosimError(f"{failure} (the partial result is in {out}, marked by incomplete.txt)")
    print(f"{scenario.name}: {scenario.description} in SUMO ({args.reference or type(network).__name__})")
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    files = [*written, "metrics.csv", "scenario.toml", *(["fcd.xml"] if fcd is not None else [])]
    print(f"wrote {out}/{', '.join(files)}")
    return EXIT_COLLISION if result.collisions else 0


def _cpu_s() -> float:
    """CPU time [s] of this process and of its ended child processes (the run workers; this
    process only where the ``resource`` module is missing, on Windows)."""
    try:
        import resource
    except ImportError:
        return time.process_time()
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return time.process_time() + children.ru_utime + children.ru_stime


def _cache_choice(args: argparse.Namespace) -> Path | bool | None:
    """What ``--cache-dir`` / ``--no-cache`` ask for, as :func:`cacc_mpc.studies.paper_runs.cache_folder` takes it."""
    if args.no_cache:
        if args.cache_dir is not None:
            raise ConfigError(f"--no-cache and --cache-dir {args.cache_dir!r} contradict each other: give one")
        return False
    return None if args.cache_dir is None else _printable_path(Path(args.cache_dir), "--cache-dir")


def _reproduce(args: argparse.Namespace) -> int:
    from .reports import main_job, paper_reproduction
    from .studies.paper_runs import cache_folder

    if args.workers < 1:
        raise ConfigError(f"--workers must be an integer >= 1 (1 runs everything in this process), got {args.workers}")
    out = _writable_dir(Path(args.out), "--out")
    _fresh_outputs(out, list(main_job.OUTPUTS), args.force)
    doc = _writable_file(args.doc, "--doc") if args.doc else None
    template = (
        _printable_path(Path(args.template), "--template") if args.template else paper_reproduction.REPORT_TEMPLATE
    )
    if doc is not None and not template.exists():
        raise ConfigError(
            f"--doc needs the report template {str(template)!r}, which is not there "
            "(the package ships it in cacc_mpc/reports/templates/; pass --template PATH)"
        )
    if doc is not None or args.template:
        paper_reproduction.check_template(template)  # before the runs, which take minutes

    import matplotlib

    matplotlib.use("Agg")

    cache_choice = _cache_choice(args)
    start, cpu = time.perf_counter(), _cpu_s()
    say = _say if not args.quiet else (lambda line: None)
    with cache_folder(cache_choice) as cache:  # a temporary folder with --no-cache, removed at the end
        job = main_job.run_main_job(progress=say, workers=args.workers, cache_dir=cache)
        say("tables and figures")
        # every file into a staging folder first, moved in whole: a failed write changes nothing in --out
        with staged_outputs(
            out, order=main_job.TABLES, replaces=main_job.OUTPUTS, prefix=".cacc-mpc-reproduce-"
        ) as stage:
            table, figures = main_job.write_outputs(job, stage)
        print(main_job.metrics_markdown(table))
        print(f"wrote {out}/reproduction.csv, followers.csv, metrics.csv, metrics.md and {len(figures)} figures")
        if doc is not None:
            paper_reproduction.write_report(
                paper_reproduction.reproduction_table(job.runs), doc, job.runs, template_path=template, progress=say
            )
            print(f"wrote {doc}")
    say(
        f"done in {time.perf_counter() - start:.0f} s wall, {_cpu_s() - cpu:.0f} s CPU (worker processes included; "
        f"{load_text()})"
    )
    return 0


BENCH_COLUMNS = [
    "row", "steps", "median_us", "p90_us", "p99_us", "max_us", "median_active_us", "median_inactive_us",
    "iterations_median", "active_share", "failed", "max_first_input_error_mps2", "within_1e-4", "ratio_to_fastest",
    "ratio_to_floor", "p99_share_of_period", "p99_per_1ms_slice",
]  # fmt: skip


def _bench(args: argparse.Namespace) -> int:
    import warnings

    from . import bench
    from .reports.markdown import markdown_table

    for n in args.horizon:
        if n < 2:
            raise ConfigError(f"--horizon must be an integer >= 2, got {n}")
    if args.solver is not None:
        bench.check_solvers(args.solver)
    json_path = _writable_file(args.json, "--json") if args.json is not None else None
    markdown_path = _writable_file(args.markdown, "--markdown") if args.markdown is not None else None
    say = _say if not args.quiet else (lambda line: None)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # solver back ends warn about matrix conversions
        table = bench.bench_table(args.horizon, args.solver, progress=say)
    parts = [
        f"Measured on {bench.machine_description()} with `cacc-mpc {' '.join(sys.argv[1:]) or 'bench'}`; "
        f"{bench.load_text()}. Clock: wall time (time.perf_counter), recorded steps replayed on a warm cache."
    ]
    for horizon, block in table.groupby("horizon"):
        parts += [f"N = {horizon}", markdown_table(block[BENCH_COLUMNS].round(4))]
    parts.append(bench.ratio_text(table))
    if args.controllers:
        say("controller step times in the paper runs")
        parts += [
            "Controller step times (wall clock)",
            markdown_table(bench.controller_table().round(2)),
        ]
    text = "\n\n".join(parts)
    print(text)
    if markdown_path is not None:
        _write_whole(markdown_path, text + "\n")
        print(f"wrote {markdown_path}")
    if json_path is not None:
        _write_whole(json_path, bench.json_text(table))
        print(f"wrote {json_path}")
    say(f"done in {time.perf_counter() - start:.0f} s")
    return 0


def _docs(args: argparse.Namespace) -> int:
    from .reports.documents import DOCUMENTS
    from .studies.paper_runs import cache_folder

    names = list(DOCUMENTS) if "all" in args.name else list(dict.fromkeys(args.name))
    out = _writable_dir(Path(args.out), "--out")  # before the runs, which take minutes
    cache_choice = _cache_choice(args)
    say = _say if not args.quiet else (lambda line: None)

    import matplotlib

    matplotlib.use("Agg")  # figures go to files; no display needed
    with cache_folder(cache_choice) as cache:
        for name in names:
            start = time.perf_counter()
            say(f"{name}: about {DOCUMENTS[name].minutes:g} min on two cores")
            path = DOCUMENTS[name].write(out, progress=say, cache_dir=cache)
            print(f"wrote {path} ({time.perf_counter() - start:.0f} s)")
    return 0


def _controllers(args: argparse.Namespace) -> int:
    """One line per registered controller: its name, its default time gap h, the bumper gap
    over speed it settles at in steady following at 90 km/h (d₀ + h·v, or the law's own
    equilibrium: the MPC's planning gap, the IDM's s_e at a 100 km/h set speed) and the first
    line of its config's docstring; ``--names``: names only."""
    from .controllers import controller_config
    from .scenarios import PAPER_SET_SPEED_MPS, TRAFFIC_SPEED_MPS, equilibrium_gap_m

    names = available_controllers()
    if args.names:
        print("\n".join(names))
        return 0
    width = max(len(n) for n in names)
    for name in names:
        config = controller_config(name)
        doc = " ".join((type(config).__doc__ or "").strip().split("\n\n")[0].split())
        doc = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc).replace("`", "")  # the docstring's markup, as text
        doc = re.sub(r" \((registered as|\"\w+\")[^)]*\)", "", doc)  # its own name again
        steady = equilibrium_gap_m(config, TRAFFIC_SPEED_MPS, PAPER_SET_SPEED_MPS) / TRAFFIC_SPEED_MPS
        print(f"{name:<{width}}  h = {config.time_gap_s:<4g} s  steady gap/v at 90 km/h {steady:.2f} s  {doc}")
    return 0


def _cache_options(parser: argparse.ArgumentParser) -> None:
    """``--cache-dir`` and ``--no-cache`` of ``reproduce`` and ``docs`` (the result cache of the paper's runs)."""
    from .studies.cache import CACHE_DIR_ENV

    parser.add_argument(
        "--cache-dir", default=None, metavar="DIR",
        help="keep each run's whole result here and reuse it while the scenario and the package's code "
        f"(a hash of its source files) are unchanged (default: ${CACHE_DIR_ENV}, else "
        "$XDG_CACHE_HOME/cacc_mpc/results, else ~/.cache/cacc_mpc/results; about 8 MB a run)",
    )  # fmt: skip
    parser.add_argument(
        "--no-cache", action="store_true", help="compute every run (results go through a temporary folder)"
    )


def build_parser() -> argparse.ArgumentParser:
    from .scenarios import SCENARIOS

    parser = argparse.ArgumentParser(
        prog="cacc-mpc",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "cacc_mpc: connected adaptive cruise control on one vehicle plant and scenario harness.\n"
            "Simulates the commercial ACC and the CACC with Add-Ons of the reference paper, Ploeg's\n"
            "CACC, the constant-time-gap law and a model predictive CACC in a platoon, under 5G\n"
            "latency, packet loss and road friction, and measures safety (gaps, TTC), comfort\n"
            "(RMS acceleration, jerk), string stability and the MPC's solve time."
        ),
        epilog=(
            "examples:\n"
            "  cacc-mpc reproduce --out out/          the paper's four runs: metrics table and figures\n"
            "  cacc-mpc run paper_braking --controller mpc --mu 0.5 --out out/run\n"
            "  cacc-mpc sweep paper_oscillation --controller cacc --grid controller.time_gap_s=0.4:1.2:0.2 \\\n"
            "      --grid channel.latency_s=0.02,0.1 --out out/sweep\n"
            "  cacc-mpc study min_stable_time_gap_vs_latency --quick --out out/study\n"
            "  cacc-mpc COMMAND --help                 the options of one command\n"
            "exit status: 0 done, 2 bad input (one line on stderr), 3 run finished with a collision,\n"
            "130 interrupted."
        ),
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario and write its result, metrics and plot")
    run.add_argument("scenario", nargs="?", choices=sorted(SCENARIOS), help="a built-in scenario (or --scenario)")
    run.add_argument(
        "--scenario", dest="scenario_file", default=None, metavar="FILE.toml",
        help="a scenario file (what a run writes as scenario.toml); it fixes everything but --seed",
    )  # fmt: skip
    run.add_argument("--controller", default=None, help=f"one of {', '.join(available_controllers())} (default: acc)")
    run.add_argument("--time-gap-s", type=float, default=None, help="time gap h [s] (default: the controller's)")
    run.add_argument("--mu", type=float, default=None, help="road friction coefficient (uniform road)")
    run.add_argument("--seed", type=int, default=None, help="random seed of the channel and sensors")
    run.add_argument(
        "--seeds", default=None, metavar="START:STOP[:STEP]",
        help="run once per seed of this range (or a list a,b,c; stop included, as sweep --seeds): "
        "result_seed<k>.<format> each, metrics.csv with a seed column, the spread over seeds printed",
    )  # fmt: skip
    run.add_argument(
        "--period-s", type=float, default=None, help="period of the leader's oscillation [s] (paper_oscillation)"
    )
    run.add_argument("--plant", default=None, help="vehicle plant: lag (default) or detailed")
    run.add_argument("--n-vehicles", type=int, default=None, help="cars in all, leader included")
    run.add_argument("--leader-lag-s", default=None, metavar="S|none|plant", help=LEADER_LAG_HELP)
    run.add_argument(
        "--latency-s", type=float, default=None,
        help="mean V2V latency [s], its spread scaled with it (ChannelConfig.with_latency; default 0.02)",
    )  # fmt: skip
    run.add_argument(
        "--loss-probability", type=float, default=None, help="V2V packet loss probability PL (default 0.01)"
    )
    run.add_argument(
        "--loss-model", default=None, choices=("none", "delay", "bernoulli", "gilbert_elliott"),
        help="delay (the paper's: a lost message arrives one period late, none is dropped), bernoulli "
        "(dropped), gilbert_elliott (dropped in bursts), none (default: delay)",
    )  # fmt: skip
    run.add_argument(
        "--window-s", type=float, nargs=2, metavar=("START", "END"), default=None,
        help="metrics window [s] (default: the paper's 130-210 s for paper_oscillation, else the whole run)",
    )  # fmt: skip
    run.add_argument(
        "--format", action="append", choices=RESULT_FORMATS, default=None,
        help="result file(s) to write, repeatable: npz (loads back with Result.load), parquet (needs pyarrow), "
        "csv (large: ~5 MB per car-minute), mat (MATLAB); default: npz and, with pyarrow, parquet",
    )  # fmt: skip
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--force", action="store_true", help="overwrite the files of an earlier run in --out")
    run.add_argument("--progress", action="store_true", help="show a progress bar")
    run.set_defaults(func=_run)
    cos = sub.add_parser("cosim", help="run one scenario's platoon inside SUMO, with SUMO traffic around it")
    cos.add_argument("scenario", nargs="?", choices=sorted(SCENARIOS), help="a built-in scenario (or --scenario)")
    cos.add_argument("--scenario", dest="scenario_file", default=None, metavar="FILE.toml", help="a scenario file")
    cos.add_argument("--controller", default=None, help="our controller of the followers (default: acc)")
    cos.add_argument("--time-gap-s", type=float, default=None, help="time gap h [s] (default: the controller's)")
    cos.add_argument("--seed", type=int, default=None, help="random seed (SUMO's seed is drawn from it)")
    cos.add_argument("--n-vehicles", type=int, default=None, help="cars of the platoon, leader included")
    cos.add_argument("--period-s", type=float, default=None, help="period of the leader's oscillation [s]")
    cos.add_argument("--leader-lag-s", default=None, metavar="S|none|plant", help=LEADER_LAG_HELP)
    cos.add_argument(
        "--network", choices=("straight", "on_ramp"), default="straight", help="the road (default straight)"
    )
    cos.add_argument("--lanes", type=int, default=1, help="lanes of the road (default 1)")
    cos.add_argument("--length-m", type=float, default=5000.0, help="length of the on-ramp road [m]")
    cos.add_argument("--traffic-veh-h", type=float, default=0.0, help="SUMO traffic entering the main road [veh/h]")
    cos.add_argument("--ramp-veh-h", type=float, default=0.0, help="SUMO traffic entering from the ramp [veh/h]")
    cos.add_argument(
        "--reference", default=None,
        help="run the platoon with a SUMO/Plexe model instead of ours: plexe_ploeg, plexe_path, sumo_cacc, sumo_acc",
    )  # fmt: skip
    cos.add_argument(
        "--format", action="append", choices=RESULT_FORMATS, default=None,
        help="result file(s), repeatable, as for run (default: npz and, with pyarrow, parquet)",
    )  # fmt: skip
    cos.add_argument("--out", required=True, help="output folder")
    cos.add_argument("--force", action="store_true", help="overwrite the files of an earlier run in --out")
    cos.add_argument("--progress", action="store_true", help="show a progress bar")
    cos.set_defaults(func=_cosim, mu=None, plant=None, latency_s=None, loss_probability=None, loss_model=None)
    rep = sub.add_parser("reproduce", help="the paper's runs with the MPC and CTG: figures, tables")
    rep.add_argument("--out", required=True, help="output folder for the tables and figures")
    rep.add_argument("--doc", default=None, help="also write the Markdown report to this file")
    rep.add_argument("--template", default=None, help="report template (default: the one the package ships)")
    rep.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    rep.add_argument("--force", action="store_true", help="overwrite the tables of an earlier run in --out")
    rep.add_argument("--workers", type=int, default=2, help="processes for the runs (default: 2; 1 runs them here)")
    _cache_options(rep)
    rep.set_defaults(func=_reproduce)
    ben = sub.add_parser("bench", help="per-step solve-time table of the MPC against the alternatives")
    ben.add_argument("--horizon", type=int, nargs="+", default=[50], help="horizon(s) N (default: 50)")
    ben.add_argument(
        "--solver", nargs="+", default=None, help="only these rows, e.g. daqp osqp do-mpc (default: all installed)"
    )
    ben.add_argument("--json", default=None, help="also write the table to this JSON file")
    ben.add_argument("--markdown", default=None, help="also write the printed tables to this Markdown file")
    ben.add_argument(
        "--controllers", action="store_true", help="also time every controller's step in the paper runs (+1 min)"
    )
    ben.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    ben.set_defaults(func=_bench)
    from .reports.documents import DOCUMENTS

    doc = sub.add_parser("docs", help="write the documents of docs/ from their templates and runs")
    doc.add_argument("name", nargs="+", choices=["all", *DOCUMENTS], help="document(s) to write, or all (slow)")
    doc.add_argument("--out", required=True, help="output folder (docs/ rewrites the shipped documents)")
    doc.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    _cache_options(doc)
    doc.set_defaults(func=_docs)
    ctl = sub.add_parser(
        "controllers", help="list the controllers --controller accepts: name, default time gap, what it is"
    )
    ctl.add_argument("--names", action="store_true", help="the names only, one a line")
    ctl.set_defaults(func=_controllers)
    from .studies.cli import add_study_commands

    add_study_commands(sub)  # sweep, study: cacc_mpc/studies/cli.py
    from .cli_cosim import add_cosim_study_command

    add_cosim_study_command(sub)  # cosim-study: cacc_mpc/cli_cosim.py
    return parser


PATH_OPTIONS = ("out", "doc", "template", "json", "markdown", "cache", "cache_dir")
"""``args`` attributes that name a file or folder: an empty one is refused (:func:`_no_empty_paths`)."""


def _no_empty_paths(args: argparse.Namespace) -> None:
    """Refuse a path option given as the empty string. ``Path("")`` is ``Path(".")``, so
    ``--out ""`` (an unset shell variable, ``--out "$OUT"``) would write into the current
    folder without a word; ``.`` says that on purpose."""
    for name in PATH_OPTIONS:
        if getattr(args, name, None) == "":
            option = "--" + name.replace("_", "-")
            raise ConfigError(f'{option} is empty (""); give a name (. for the current folder)')


def _tolerant_streams() -> list[tuple[io.TextIOWrapper, str]]:
    """Let stdout and stderr write any text: characters their encoding lacks become
    backslash escapes (``\\xe9``) instead of a ``UnicodeEncodeError`` after the work is done.

    Under ``LANG=C``, ``PYTHONIOENCODING=ascii`` or a latin-1 terminal, Python's stdout is
    strict, while the names the commands print (``--out``, metric tables with μ) need not fit.
    Returns what :func:`_restore_streams` needs to undo it (``main`` may be called in a
    process that keeps running, a test or a notebook).
    """
    changed: list[tuple[io.TextIOWrapper, str]] = []
    for stream in (sys.stdout, sys.stderr):
        if isinstance(stream, io.TextIOWrapper) and stream.errors == "strict":
            try:
                stream.reconfigure(errors="backslashreplace")
            except (OSError, ValueError):  # a closed or detached stream: leave it
                continue
            changed.append((stream, "strict"))
    return changed


def _restore_streams(changed: list[tuple[io.TextIOWrapper, str]]) -> None:
    for stream, errors in changed:
        with contextlib.suppress(OSError, ValueError):
            stream.reconfigure(errors=errors)


def _stderr(line: str) -> None:
    """``line`` on stderr, its control characters escaped; nothing when stderr itself cannot be written."""
    if sys.stderr is None:  # started with stderr closed: print(file=None) would write to stdout
        return
    with contextlib.suppress(OSError, ValueError):
        print(printable(line), file=sys.stderr, flush=True)


def _show_warning(
    message: Warning | str, category: type[Warning], filename: str, lineno: int, file: Any = None, line: Any = None
) -> None:
    """A warning as one ``cacc-mpc: warning:`` line (no source line); the category named
    when it is not the package's own (a library's ``RuntimeWarning``, say)."""
    own = category.__module__.startswith("cacc_mpc")
    _stderr(f"cacc-mpc: warning: {message}" if own else f"cacc-mpc: warning: {category.__name__}: {message}")


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cacc-mpc`` command.

    Ctrl-C ends it with status 130 and one line on stderr (a traceback of the solver or
    plotting code it happened to interrupt says nothing to the user); files are written
    through temporary names, so an interrupted command leaves no half file behind. Every
    message is printed with its control characters escaped
    (:func:`~cacc_mpc.errors.printable`): error texts may quote files. Characters the
    terminal's encoding lacks are printed as escapes, not raised.
    """
    import warnings

    streams = _tolerant_streams()
    try:
        with warnings.catch_warnings():
            warnings.showwarning = _show_warning
            return _main(argv)
    finally:
        _release_locks()
        _restore_streams(streams)


def _main(argv: list[str] | None) -> int:
    try:
        parser = build_parser()
        args = parser.parse_args(argv)
        _no_empty_paths(args)
        status = int(args.func(args))
        if sys.stdout is not None:  # None: started with stdout closed (>&-), print() writes nothing
            sys.stdout.flush()  # a full or broken stdout fails here, inside this try, not at exit
        return status
    except KeyboardInterrupt:
        _stderr("cacc-mpc: interrupted")
        return EXIT_INTERRUPTED
    except CaccError as err:
        _stderr(f"cacc-mpc: error: {err}")
        return 2
    except Warning as err:  # a warning made an error (PYTHONWARNINGS=error, -W error): one line too
        _stderr(f"cacc-mpc: error: {type(err).__name__}: {err}")
        return 2
    except BrokenPipeError:  # the reader of our output went away (``| head``): nothing to say
        _quiet_stdout()
        return 0
    except OSError as err:  # a file that could not be written after all (disk full, removed folder)
        if err.filename is not None:
            where = err.filename
        else:  # every file the commands write names itself (cli_support._write_whole); the rest is stdout
            where = "the standard output"
            _quiet_stdout()
        _stderr(f"cacc-mpc: error: cannot write {where}: {err.strerror or err}")
        return 2


def _quiet_stdout() -> None:
    """Point stdout's file descriptor at the null device, so that the flush of what it still
    buffers at exit does not fail a second time (an ``Exception ignored`` message and status
    120); the Python documentation's advice for ``SIGPIPE``."""
    with contextlib.suppress(OSError, ValueError, AttributeError):
        null = os.open(os.devnull, os.O_WRONLY)
        os.dup2(null, sys.stdout.fileno())
        os.close(null)


if __name__ == "__main__":
    sys.exit(main())
