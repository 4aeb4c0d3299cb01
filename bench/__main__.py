"""``python -m bench runtime``, ``quality [--quick] [--environments ...]``, ``model``, ``pieces``, ``memory`` or ``distributed [--quick]``: measure, then write <name>.json and .md.

Results go to bench/results/local (not tracked) unless ``--out`` says otherwise;
``--out bench/results`` refreshes the committed ones.
"""

from __future__ import annotations

import argparse
import signal
import sys
from pathlib import Path
from typing import Any


LOCAL = "bench/results/local"  # untracked: a user's run never overwrites the committed results


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str] | None = None) -> int:
    # SIGTERM unwinds like Ctrl-C, so a worker pool's context manager terminates its workers.
    old = signal.signal(signal.SIGTERM, _interrupt)
    try:
        return _main(argv)
    finally:
        signal.signal(signal.SIGTERM, old)


def _main(argv: list[str] | None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench")
    sub = parser.add_subparsers(dest="which", required=True)
    p = sub.add_parser("runtime", help="swarm run vs swarm sim per-step time, and scaling with robot processes")
    p.add_argument("--robots", default="4,8,16,32,64", help="team sizes for the scaling runs (default 4,8,16,32,64)")
    p.add_argument("--topologies", default="router,mesh", help="swarm run --topology of each scaling run (default router,mesh)")
    p.add_argument("--iterations", type=int, default=100, help="steps per run of the run-vs-sim scenarios (default 100)")
    p.add_argument("--scale-iterations", type=int, default=50, help="steps per scaling run (default 50)")
    p.add_argument("--startup-timeout", type=float, default=90.0, help="seconds from launch to the coordinator's ready (default 90)")
    p.add_argument("--keep", default=None, metavar="DIR", help="keep every run's recording and logs here (default: kept only if a run fails)")
    p.add_argument("--out", default=LOCAL, help=f"output directory (default {LOCAL}; --out bench/results refreshes the committed results)")
    q = sub.add_parser("quality", help="coverage J of explore, CAO, hybrid and SPSA against an offline oracle, on the built-ins and the held-out generated set")
    q.add_argument("--quick", action="store_true", help="2 seeds, 150 steps, convex and office0, explore and CAO, a cheap oracle (default --out bench/results/quick)")
    q.add_argument("--environments", metavar="NAMES", help="comma-separated: built-in names and/or generated FAMILY+SEED, e.g. office101,hall3 (default: built-ins + the test set)")
    q.add_argument("--seeds", metavar="N,N", help="run seeds (default 1,2)")
    q.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 runs everything in this process)")
    q.add_argument("--out", default=None, help=f"output directory (default {LOCAL}, or {LOCAL}/quick; --out bench/results refreshes the committed results)")
    md = sub.add_parser("model", help="how well explore's learned visibility model ranks its own placement against the oracle's, on the tuning environments (about 8 minutes)")
    md.add_argument("--environments", metavar="NAMES", help="comma-separated built-in names and/or generated FAMILY+SEED (default: the built-ins and the tuning set)")
    md.add_argument("--at", type=int, default=300, help="the step at which the placements are compared (default 300)")
    md.add_argument("--workers", type=int, default=2, help="worker processes (default 2; 1 runs everything in this process)")
    md.add_argument("--wall-lines", action="store_true", help="run explore with Explorer.wall_lines on (rays stop in a wall cell only behind its walls)")
    md.add_argument("--out", default=LOCAL, help=f"output directory (default {LOCAL}; --out bench/results refreshes the committed results)")
    pc = sub.add_parser("pieces", help="the visibility polygon, the union, the feasibility check and a CAO step alone, as the map and the team grow (about a minute)")
    pc.add_argument("--out", default=LOCAL, help=f"output directory (default {LOCAL}; --out bench/results refreshes the committed results)")
    m = sub.add_parser("memory", help="peak RSS of the coordinator under a far-future state flood and over a 20,000-step run, and of summary building")
    m.add_argument("--iterations", type=int, default=20_000, help="steps of the long run (default 20000)")
    m.add_argument("--mark", type=int, default=2_000, help="the step at which the long run's first peak is read (default 2000)")
    m.add_argument("--flood", type=int, default=600, help="far-future states in the flood (default 600, about 215 MB)")
    m.add_argument("--flood-iterations", type=int, default=1500, help="steps of the flooded run (default 1500)")
    m.add_argument("--out", default=LOCAL, help=f"output directory (default {LOCAL}; --out bench/results refreshes the committed results)")
    from bench.distributed import make_parser as distributed_parser

    distributed_parser(sub.add_parser)
    args = parser.parse_args(argv)
    command = " ".join(["python -m bench", *(sys.argv[1:] if argv is None else argv)])  # as written into the results
    if args.which == "distributed":
        from bench.distributed import main as distributed

        return distributed(args, local=LOCAL, command=command)
    if args.which == "model":
        from bench import model

        names = _environments(parser, args.environments) if args.environments else model.DEFAULT_ENVIRONMENTS
        if not 0 < args.at <= 500:
            parser.error(f"--at must be a step in 1..500, got {args.at}")
        model.run(Path(args.out), names, at=args.at, workers=args.workers, wall_lines=args.wall_lines, command=command)
    elif args.which == "pieces":
        from bench.pieces import main as pieces

        pieces(out=args.out, command=command)
    elif args.which == "memory":
        from bench.memory import run as memory

        if not 0 < args.mark < args.iterations:
            parser.error(f"--mark must be between 0 and --iterations ({args.iterations}), got {args.mark}")
        memory(
            iterations=args.iterations,
            mark=args.mark,
            flood_states=args.flood,
            flood_iterations=args.flood_iterations,
            out=args.out,
            command=command,
        )
    elif args.which == "runtime":
        from bench.runtime import run

        run(
            robots=[int(m) for m in args.robots.split(",") if m],
            topologies=[t for t in args.topologies.split(",") if t],
            iterations=args.iterations,
            scale_iterations=args.scale_iterations,
            startup_timeout=args.startup_timeout,
            keep=args.keep,
            out=args.out,
            command=command,
        )
    elif args.which == "quality":
        from bench import quality

        chosen: dict[str, Any] = {}
        if args.environments:
            chosen["scenarios"] = _environments(parser, args.environments)
        if args.seeds:
            chosen["seeds"] = [int(s) for s in args.seeds.split(",") if s]
        if args.quick:
            quality.run(**{**quality.QUICK, **chosen}, workers=args.workers, out=args.out or f"{LOCAL}/quick", command=command)
        else:
            try:
                quality.load_known_best(quality.KNOWN_BEST)  # damaged: say so before an hour of runs
            except ValueError as exc:
                parser.error(str(exc))
            quality.run(**chosen, workers=args.workers, out=args.out or LOCAL, command=command, known_best=quality.KNOWN_BEST)
    return 0


def _environments(parser: argparse.ArgumentParser, text: str) -> list[str]:
    """The comma-separated ``--environments``, each a built-in or FAMILY+SEED; a usage error names a bad one."""
    from bench import quality

    names = [e for e in text.split(",") if e]
    for e in names:
        try:
            quality.family_of(e)
        except ValueError as exc:
            parser.error(f"--environments: {exc}")
    return names


if __name__ == "__main__":
    sys.exit(main())
