"""How much the harness costs over a bare NumPy loop of the same cars
(:mod:`cacc_mpc.reports.loop_speed`), written into docs/loop_speed.md.

    python scripts/loop_speed.py [--duration-s 300] [--rounds 9] [--doc docs/loop_speed.md] [--no-doc]
"""

from __future__ import annotations

import argparse
from pathlib import Path

from cacc_mpc.reports.loop_speed import document, measure

ROOT = Path(__file__).resolve().parent.parent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration-s", type=float, default=300.0)
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--doc", type=Path, default=ROOT / "docs" / "loop_speed.md")
    parser.add_argument("--no-doc", action="store_true", help="print the numbers only")
    args = parser.parse_args(argv)
    if args.rounds < 1 or not args.duration_s > 0:
        parser.error("--rounds must be >= 1 and --duration-s > 0")
    numbers = measure(args.duration_s, args.rounds)
    print(
        f"harness {numbers['harness_s']:.3f} s, bare {numbers['bare_s']:.3f} s, ratio {numbers['ratio']:.2f} "
        f"({numbers['ratio_min']:.2f}..{numbers['ratio_max']:.2f})"
    )
    if not args.no_doc:
        args.doc.write_text(document(numbers, args.duration_s, args.rounds), encoding="utf-8")
        print(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
