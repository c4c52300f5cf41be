"""``cacc-mpc cosim-study``: the mixed-traffic study of :mod:`cacc_mpc.cosim.study` from the
command line (outside :mod:`cacc_mpc.cosim`, whose import loads the co-simulation: building
the parser for ``--help`` imports none of it).

    cacc-mpc cosim-study --out DIR [--seeds N] [--rates 0,25,50,75,100] [--laws mpc,cacc,ploeg,acc]
        [--duration-s S] [--workers N] [--figure-rate P --figure-law LAW] [--force] [--quiet]

writes into ``DIR``: ``cosim_study.csv`` (one row per rate × law × seed, the sweep's table),
``cosim_study_summary.csv`` (per rate and law over seeds), ``cosim_study.png`` (the measures
against the penetration rate) and ``space_time.png`` (one run's space–time diagram), staged
and moved in together (:func:`cacc_mpc.cli_support.staged_outputs`). The sweep's progress bar
(rate, ETA) is on stderr unless ``--quiet``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from .cli_support import _fresh_outputs, _writable_dir, staged_outputs
from .errors import ConfigError

STUDY_TABLES = ("cosim_study_summary.csv", "cosim_study.csv")
STUDY_OUTPUTS = ("cosim_study.png", "space_time.png", *STUDY_TABLES)
"""What ``cosim-study`` writes into ``--out`` (the tables last: they say the work is done)."""


def _listed(text: str, option: str, kind: type) -> list[Any]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise ConfigError(f"{option} must list at least one value, got {text!r}")
    try:
        return [kind(item) for item in items]
    except ValueError:
        raise ConfigError(f"{option} must be a comma-separated list of {kind.__name__}s, got {text!r}") from None


def _cosim_study(args: argparse.Namespace) -> int:
    from .cosim.study import DURATION_S, LAWS, RATES_PCT, figure_run, mixed_stream, run_study, summarize
    from .cosim.study_figures import space_time_figure, study_figure

    duration_s = DURATION_S if args.duration_s is None else args.duration_s

    rates = list(RATES_PCT) if args.rates is None else _listed(args.rates, "--rates", float)
    laws = list(LAWS) if args.laws is None else _listed(args.laws, "--laws", str)
    for law in [*laws, args.figure_law]:
        if law not in LAWS:
            raise ConfigError(f"--laws/--figure-law must be among {list(LAWS)}, got {law!r}")
    for rate in [*rates, args.figure_rate]:
        if not 0.0 <= rate <= 100.0:
            raise ConfigError(f"--rates/--figure-rate must lie in [0, 100] %, got {rate!r}")
    if args.seeds < 1:
        raise ConfigError(f"--seeds must be >= 1, got {args.seeds}")
    mixed_stream(args.figure_rate, args.figure_law, duration_s=duration_s)  # bad input before any run
    out = _writable_dir(Path(args.out), "--out")
    _fresh_outputs(out, list(STUDY_OUTPUTS), args.force)
    table = run_study(rates, laws, args.seeds, duration_s=duration_s, workers=args.workers, progress=not args.quiet)
    summary = summarize(table)
    traced = figure_run(args.figure_rate, args.figure_law, seed=0, duration_s=duration_s)
    with staged_outputs(out, order=STUDY_TABLES, replaces=STUDY_OUTPUTS, prefix=".cacc-mpc-cosim-study-") as stage:
        study_figure(summary, stage / "cosim_study.png")
        space_time_figure(
            traced, stage / "space_time.png", f"{args.figure_rate:g} % {args.figure_law}, seed 0: platoon lane"
        )
        table.to_csv(stage / "cosim_study.csv", index=False)
        summary.to_csv(stage / "cosim_study_summary.csv", index=False)
    shown = ["rate_pct", "law", "runs", "errors", "stream_flow_veh_h", "road_throughput_veh_h", "min_ttc_s"]
    print(
        summary[[*shown, "runs_with_collision", "wave_amplification"]].to_string(
            index=False, float_format="{:.4g}".format
        )
    )
    print(f"wrote {out}/{', '.join(STUDY_OUTPUTS)}")
    return 0


def add_cosim_study_command(sub: Any) -> None:
    """The ``cosim-study`` subcommand on the parser's subparsers ``sub``."""
    p = sub.add_parser(
        "cosim-study", help="the mixed-traffic study in SUMO: penetration rate × law over seeds, table and figures"
    )
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--seeds", type=int, default=5, help="seeds 0 … N−1 per rate and law (default 5)")
    p.add_argument(
        "--rates", default=None, help="penetration rates [%%], comma-separated (default: cosim.study.RATES_PCT)"
    )
    p.add_argument("--laws", default=None, help="laws, comma-separated (default: every one, cosim.study.LAWS)")
    p.add_argument("--duration-s", type=float, default=None, help="run length [s] (default cosim.study.DURATION_S)")
    p.add_argument("--workers", type=int, default=2, help="processes for the runs (default 2)")
    p.add_argument("--figure-rate", type=float, default=50.0, help="penetration rate of the space–time run [%%]")
    p.add_argument("--figure-law", default="cacc", help="law of the space–time run (default cacc)")
    p.add_argument("--force", action="store_true", help="overwrite the files of an earlier study in --out")
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=_cosim_study)
