"""The ``swarm`` console script: thin argparse layers over typed ``main`` functions.

Every user error is a :class:`SwarmError`; it is printed as one clear message
and the process exits with status 2 (never a traceback).
"""

from __future__ import annotations

import argparse
import faulthandler
import json
import os
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from swarm.app.common import DEFAULT_SCENARIO, Progress, claim_out_dir, distributed_scenario
from swarm.domain.errors import ScenarioError, SwarmError
from swarm.domain.plugins import describe, optimizer_names
from swarm.domain.scenario import Scenario, builtin_names, load_scenario

__all__ = ["main", "sim_main", "coverage_main", "certs_main", "generate_main", "parse_positions", "Progress"]


def _scenario_with_overrides(ref: str, algorithm: str | None, iterations: int | None, seed: int | None) -> Scenario:
    return load_scenario(ref).replace(algorithm=algorithm, iterations=iterations, seed=seed)


def sim_main(
    scenario: str = DEFAULT_SCENARIO,
    *,
    algorithm: str | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    out: Path | None = None,
    force: bool = False,
    quiet: bool = False,
    distributed: bool = False,
) -> dict[str, object]:
    """``swarm sim``: run the loop in one process and write ``out/summary.json``.

    ``distributed``: every robot decides for itself, in lockstep (what
    ``swarm run --distributed --lockstep`` does over processes).
    """
    from swarm.app.sim import simulate, simulate_distributed

    sc = _scenario_with_overrides(scenario, algorithm, iterations, seed)
    if distributed:
        sc = distributed_scenario(sc, algorithm)
    out = claim_out_dir(out, sc, force=force)
    how = f"distributed {sc.optimizer.algorithm}" if distributed else sc.optimizer.algorithm
    result = (simulate_distributed if distributed else simulate)(sc, progress=Progress(f"sim {sc.name} ({how}, seed {sc.seed})", enabled=not quiet))
    path = result.write(out)
    if not quiet:
        print(f"J: first {result.J[0]:.4f}  best {max(result.J):.4f}  last {result.J[-1]:.4f}  ({result.loop_s:.2f} s loop)")
    print(f"wrote {path}")  # also with --quiet: where the output went
    return result.summary()


def parse_positions(text: str, m: int) -> np.ndarray:
    """``"x,y;x,y;..."`` as an (m, 2) array; raises ScenarioError naming the bad part."""
    parts = [p for p in text.split(";") if p.strip()]
    if len(parts) != m:
        raise ScenarioError("--positions", [f"expected {m} positions (one per robot), got {len(parts)}"])
    pts = []
    for i, part in enumerate(parts):
        xy = part.split(",")
        try:
            if len(xy) != 2:
                raise ValueError
            x, y = float(xy[0]), float(xy[1])
        except ValueError:
            raise ScenarioError("--positions", [f"position {i + 1}: expected 'x,y', got {part.strip()!r}"]) from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise ScenarioError("--positions", [f"position {i + 1}: not finite: {part.strip()!r}"])
        pts.append((x, y))
    return np.array(pts)


def coverage_main(scenario: str, *, positions: str | None = None) -> dict[str, float]:
    """``swarm coverage``: noiseless J of a configuration (default: the starts)."""
    from swarm.app.sim import true_coverage

    sc = load_scenario(scenario)
    world = sc.world()
    x = parse_positions(positions, len(sc.robots)) if positions else sc.starts
    problems = [
        f"position {i + 1} ({p[0]:g}, {p[1]:g}) of robot {rid} is not in free space (outside the boundary or inside an obstacle)"
        for i, (p, rid, ok) in enumerate(zip(x, sc.ids, world.contains(x)))
        if not ok
    ]
    if problems:
        raise ScenarioError("--positions", problems)
    return {"J": true_coverage(world, x, sc.ranges), "free_area": world.area}


def certs_main(cert_dir: Path, *, robots: str, hosts: Sequence[str] = (), days: int = 365, force: bool = False) -> list[Path]:
    """``swarm certs``: a CA (reused if DIR has one) and a certificate and key per role and robot."""
    from swarm.app.certs import generate, parse_ids

    issued = generate(cert_dir, parse_ids(robots), hosts=hosts, days=days, force=force)
    print(f"{'wrote' if issued.ca_created else 'reused'} CA {issued.ca} (keep {cert_dir / 'ca.key'} off the robots)")
    for name, path in issued.certificates.items():
        print(f"wrote {path} and {path.with_suffix('.key')} (CN {name})")
    if issued.kept:
        print(f"kept the existing certificates of {', '.join(issued.kept)} (--force reissues them)")
    return [issued.ca, *issued.certificates.values()]


def generate_main(family: str, *, seed: int = 0, out: Path | None = None) -> str:
    """``swarm scenarios --generate FAMILY``: the generated scenario's TOML, written to ``out`` if given."""
    from swarm.app.generate import generate_toml

    if seed < 0:
        raise ScenarioError("--seed", [f"must be non-negative, got {seed}"])
    text = generate_toml(family, seed)
    if out is not None:
        try:
            out.write_text(text)
        except OSError as exc:
            raise ScenarioError(str(out), [f"cannot write: {exc}"]) from exc
    return text


def scenarios_main() -> list[dict[str, object]]:
    rows = []
    for name in builtin_names():
        sc = load_scenario(name)
        rows.append(
            {
                "name": name,
                "robots": len(sc.robots),
                "ranges": sorted({r.range for r in sc.robots}),
                "obstacles": len(sc.obstacles),
                "free_area": round(sc.world().area, 2),
            }
        )
    return rows


def _algorithms_line() -> str:
    """The installed optimizers, with where each third-party one comes from."""
    return ", ".join(f"{n} [{where}]" if (where := describe(n)) else n for n in optimizer_names())


# --- argparse ---------------------------------------------------------------------


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"built-in name or TOML path (default: {DEFAULT_SCENARIO})")
    p.add_argument("--algorithm", choices=optimizer_names(), help="override [optimizer].algorithm")
    p.add_argument("--iterations", type=int, help="override [optimizer].iterations")
    p.add_argument("--seed", type=int, help="override the scenario seed")
    p.add_argument("--out", type=Path, help="output directory (default: runs/<scenario>-<time>, made unique); must be new or empty")
    p.add_argument("--force", action="store_true", help="write into a non-empty --out, overwriting its files")
    p.add_argument("--quiet", action="store_true", help="no progress output")


def build_parser() -> argparse.ArgumentParser:
    from swarm.app.generate import FAMILIES

    parser = argparse.ArgumentParser(
        prog="swarm",
        description="Cooperative visual coverage with a robot swarm (CAO / SPSA).",
        epilog=f"installed algorithms (--algorithm): {_algorithms_line()}",
    )
    from swarm.domain import __version__

    parser.add_argument("--version", action="version", version=f"swarm-coverage {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("sim", help="run the whole loop in one process")
    _add_run_options(p)
    p.add_argument("--distributed", action="store_true", help="every robot decides for itself (in lockstep), no coordinator: what 'swarm run --distributed --lockstep' does")

    p = sub.add_parser("scenarios", help="list the built-in scenarios, or generate a random environment")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.add_argument("--generate", metavar="FAMILY", choices=FAMILIES, help=f"write a generated scenario of FAMILY ({', '.join(FAMILIES)}) as TOML")
    p.add_argument("--seed", type=int, default=0, help="seed of the generated scenario (default 0)")
    p.add_argument("-o", "--out", type=Path, help="TOML file to write (default: stdout)")

    p = sub.add_parser("coverage", help="print the noiseless J of a configuration as JSON")
    p.add_argument("scenario", help="built-in name or TOML path")
    p.add_argument("--positions", help='"x,y;x,y;..." one per robot, metres (default: the starts)')

    p = sub.add_parser("certs", help="generate a CA and one certificate per process, for --secure")
    p.add_argument("dir", type=Path, help="directory to write ca.pem, ca.key and <name>.pem/<name>.key into")
    p.add_argument("--robots", required=True, metavar="IDS", help="comma-separated robot ids, e.g. r1,r2,r3,r4")
    p.add_argument("--host", action="append", default=[], metavar="NAME", help="extra DNS name or IP on every certificate, for other hosts (repeatable)")
    p.add_argument("--days", type=int, default=365, help="validity in days (default: 365)")
    p.add_argument("--force", action="store_true", help="reissue certificates that already exist")

    from swarm.app import launcher_cli, log_cli

    launcher_cli.add_parsers(sub)
    log_cli.add_parsers(sub)
    return parser


def _dispatch(args: argparse.Namespace) -> int:
    if args.command == "sim":
        sim_main(args.scenario, algorithm=args.algorithm, iterations=args.iterations, seed=args.seed, out=args.out, force=args.force, quiet=args.quiet, distributed=args.distributed)
        return 0
    if args.command == "scenarios" and args.generate:
        text = generate_main(args.generate, seed=args.seed, out=args.out)
        if args.out is None:
            print(text, end="")
        else:
            print(f"wrote {args.out}", file=sys.stderr)
        return 0
    if args.command == "scenarios":
        rows = scenarios_main()
        if args.json:
            print(json.dumps(rows, indent=1))
        else:
            print(f"{'name':<15}{'robots':>7}  {'ranges (m)':<18}{'obstacles':>10}{'free area (m^2)':>17}")
            for r in rows:
                print(f"{r['name']:<15}{r['robots']:>7}  {str(r['ranges']):<18}{r['obstacles']:>10}{r['free_area']:>17}")
            print(f"\ninstalled algorithms (--algorithm): {_algorithms_line()}")
        return 0
    if args.command == "coverage":
        print(json.dumps(coverage_main(args.scenario, positions=args.positions)))
        return 0
    if args.command == "certs":
        certs_main(args.dir, robots=args.robots, hosts=args.host, days=args.days, force=args.force)
        return 0
    from swarm.app import launcher_cli, log_cli

    if args.command in ("replay", "report"):
        return log_cli.dispatch(args)
    return launcher_cli.dispatch(args)


def main(argv: Sequence[str] | None = None) -> int:
    # A process that dies in native code (the kernels, zenoh, GEOS) says where in its log.
    if not faulthandler.is_enabled():
        faulthandler.enable()
    if hasattr(signal, "SIGUSR1"):
        # A process that seems stuck says where: ``kill -USR1 PID`` prints every thread's stack to stderr.
        try:
            faulthandler.register(signal.SIGUSR1, all_threads=True, chain=False)
        except (AttributeError, OSError, ValueError):  # a stderr with no file descriptor (captured, as in tests)
            pass
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = _dispatch(args)
        sys.stdout.flush()  # here, so a closed pipe is caught below and not at exit
        return code
    except SwarmError as exc:
        print(f"swarm {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"swarm {args.command}: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # The reader went away (``swarm replay --json | head``): stop quietly, like cat does.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
