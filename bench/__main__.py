"""``python -m bench runtime [--quick]``: measure, then write bench/results/<name>.json and .md."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench")
    sub = parser.add_subparsers(dest="which", required=True)
    p = sub.add_parser("runtime", help="swarm run vs swarm sim per-step time, and scaling with robot processes")
    p.add_argument("--robots", default="8,16,32", help="team sizes for the scaling runs (default 8,16,32)")
    p.add_argument("--iterations", type=int, default=100)
    p.add_argument("--out", default="bench/results")
    args = parser.parse_args(argv)
    if args.which == "runtime":
        from bench.runtime import run

        run(robots=[int(m) for m in args.robots.split(",") if m], iterations=args.iterations, out=args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
