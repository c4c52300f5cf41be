"""Command line of cacc_mpc.

- ``cacc-mpc run SCENARIO --controller NAME [--time-gap-s H] [--mu MU] --out DIR`` writes
  ``result.csv`` (one row per vehicle and sample), ``metrics.csv`` (one row per vehicle,
  :func:`cacc_mpc.metrics.summarize`, plus the string gains) and ``overview.png``.
- ``cacc-mpc reproduce --out DIR [--doc FILE]`` runs the paper's four runs for the reference
  controllers and writes ``reproduction.csv`` and one figure per run (and, with ``--doc``,
  the Markdown report).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .controllers import available_controllers
from .errors import CaccError


def _run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from . import metrics
    from .plotting import plot_overview
    from .scenarios import OSCILLATION_WINDOW_S, make_scenario
    from .simulation import simulate

    kwargs: dict[str, object] = {"controller": args.controller, "time_gap_s": args.time_gap_s}
    if args.mu is not None:
        kwargs["mu"] = args.mu
    if args.seed is not None:
        kwargs["seed"] = args.seed
    scenario = make_scenario(args.scenario, **kwargs)
    result = simulate(scenario, progress=args.progress)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    result.to_csv(out / "result.csv")
    window = OSCILLATION_WINDOW_S if args.scenario == "paper_oscillation" else None
    table = metrics.summarize(result, window_s=window)
    gains = metrics.string_gain(result, window_s=window)
    table["string_gain_accel_l2"] = [float("nan"), *gains.tolist()]
    table.to_csv(out / "metrics.csv", index=False)
    fig = plot_overview(result)
    fig.savefig(out / "overview.png", dpi=110)
    plt.close(fig)
    print(table.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"wall time {result.wall_time_s:.2f} s; wrote {out}/result.csv, metrics.csv, overview.png")
    if result.collisions:
        print("collisions: " + ", ".join(f"vehicle {c.follower} at {c.time_s:.2f} s" for c in result.collisions))
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    from .reproduction import markdown_table, reproduction_table, run_all, save_figures, write_report

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    runs = run_all()
    table = reproduction_table(runs)
    table.to_csv(out / "reproduction.csv", index=False)
    save_figures(runs, out)
    print(markdown_table(table))
    print(f"wrote {out}/reproduction.csv and {len(set(r.run for r in runs))} figures")
    if args.doc:
        write_report(table, Path(args.doc))
        print(f"wrote {args.doc}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .scenarios import SCENARIOS

    parser = argparse.ArgumentParser(prog="cacc-mpc", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario and write its result, metrics and plot")
    run.add_argument("scenario", choices=sorted(SCENARIOS))
    run.add_argument("--controller", default="acc", help=f"one of {', '.join(available_controllers())}")
    run.add_argument("--time-gap-s", type=float, default=None, help="time gap h [s] (default: the controller's)")
    run.add_argument("--mu", type=float, default=None, help="road friction coefficient (uniform road)")
    run.add_argument("--seed", type=int, default=None, help="random seed of the channel and sensors")
    run.add_argument("--out", required=True, help="output folder")
    run.add_argument("--progress", action="store_true", help="show a progress bar")
    run.set_defaults(func=_run)
    rep = sub.add_parser("reproduce", help="the paper's runs for the reference controllers")
    rep.add_argument("--out", required=True, help="output folder for the table and figures")
    rep.add_argument("--doc", default=None, help="also write the Markdown report to this file")
    rep.set_defaults(func=_reproduce)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``cacc-mpc`` command."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except CaccError as err:
        print(f"cacc-mpc: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
