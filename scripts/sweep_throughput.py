"""Runs per second of one sweep on each executor (:mod:`cacc_mpc.reports.studies_throughput`),
written into docs/studies.md between its throughput markers.

    python scripts/sweep_throughput.py [--duration-s 200] [--workers 2] [--max-others 0.1] [--tries 6]
                                       [--doc docs/studies.md]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cacc_mpc.reports.studies_throughput import measure, section, splice


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=200.0, help="length of every run [s] (default: 200)")
    parser.add_argument("--workers", type=int, default=2, help="processes / Dask workers (default: 2)")
    parser.add_argument("--doc", default="docs/studies.md", help="document to update (default: docs/studies.md)")
    parser.add_argument(
        "--max-others", type=float, default=0.1, help="retime a block when others took more CPU share (default 0.1)"
    )
    parser.add_argument("--tries", type=int, default=6, help="timings of a block at most (default: 6)")
    args = parser.parse_args(argv)
    table, _, startup = measure(args.duration_s, args.workers, args.max_others, args.tries)
    command = "python scripts/sweep_throughput.py " + " ".join(sys.argv[1:] if argv is None else argv)
    text = section(table, startup, args.duration_s, args.workers, command.strip(), args.max_others, args.tries)
    print(text)
    splice(Path(args.doc), text)
    print(f"wrote {args.doc}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
