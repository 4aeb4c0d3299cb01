"""Subcommands of the distributed runtime: run, robot, coordinator, record, router.

Each is a thin argparse layer over a typed ``*_main`` function. Transport flags
(``--listen``, ``--connect``, ``--zenoh-config``) come from one helper so every
process can be pointed at another host the same way.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

from swarm.errors import ScenarioError, SwarmError
from swarm.scenario import ALGORITHMS, Scenario, load_scenario

__all__ = ["add_parsers", "dispatch", "run_main", "robot_main", "coordinator_main", "record_main", "router_main", "transport_options"]


def add_transport_arguments(p: argparse.ArgumentParser, *, listen_default: str = "tcp/127.0.0.1:0") -> None:
    g = p.add_argument_group("transport")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", help=f"Zenoh endpoint to listen on (repeatable; default {listen_default})")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=[], help="Zenoh endpoint to connect to (repeatable)")
    g.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config applied before these options")
    g.add_argument("--run-id", default="default", help="namespace of the run's key expressions (default: 'default')")
    g.add_argument(
        "--secure", type=Path, metavar="DIR", help="mutual TLS and access control with the certificates in DIR (see 'swarm certs'); endpoints become tls/..."
    )
    g.add_argument(
        "--lease-ms", type=int, default=None, metavar="MS",
        help="Zenoh link lease: a hung peer is declared gone after this long (default 2000; swarm run scales it with the team)",
    )  # fmt: skip
    p.set_defaults(_listen_default=listen_default)


# The certificate (common name) each subcommand presents with --secure; a robot presents its --id.
_IDENTITY = {"coordinator": "coordinator", "record": "recorder", "router": "router", "replay": "replay"}


def transport_options(args: argparse.Namespace, *, mode: str = "peer", identity: str | None = None) -> Any:
    """The subcommand's :class:`ZenohOptions`; with ``--secure DIR`` as ``identity`` (default: by subcommand)."""
    from transport.zenoh_bus import ZenohOptions

    if args.zenoh_config is not None and not args.zenoh_config.exists():
        raise SwarmError(f"--zenoh-config {args.zenoh_config}: no such file")
    listen_default = args._listen_default
    secure = None
    if getattr(args, "secure", None) is not None:
        from transport.security import SecureConfig

        command = getattr(args, "command", None)
        name = identity or (args.id if command == "robot" else _IDENTITY.get(command or ""))
        if name is None:
            raise SwarmError(f"--secure: no identity for 'swarm {command}'")
        if args.run_id is None:
            raise SwarmError("--secure: give --run-id, the run whose access rules apply")
        secure = SecureConfig.load(args.secure, name, _check_run_id(args.run_id))
        listen_default = "tls/" + listen_default.removeprefix("tcp/")
    lease = getattr(args, "lease_ms", None)
    if lease is not None and lease < 100:
        raise SwarmError(f"--lease-ms must be at least 100, got {lease}")
    return ZenohOptions(
        listen=args.listen or [listen_default],
        connect=args.connect,
        mode=mode,
        config_file=args.zenoh_config,
        secure=secure,
        **({"lease_ms": lease} if lease is not None else {}),
    )


def _overrides(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default="obstacles5", help="built-in name or TOML path (default: obstacles5)")
    p.add_argument("--algorithm", choices=ALGORITHMS, help="override [optimizer].algorithm")
    p.add_argument("--iterations", type=int, help="override [optimizer].iterations")
    p.add_argument("--seed", type=int, help="override the scenario seed")


def _scenario(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario).replace(algorithm=args.algorithm, iterations=args.iterations, seed=args.seed)


def _check_run_id(run_id: str) -> str:
    from transport import keys

    if not keys.valid_name(run_id):
        raise ScenarioError("--run-id", [f"{run_id!r} must be 1-64 letters, digits, '-' or '_'"])
    return run_id


def _roles(text: str) -> list[str]:
    return [r for r in text.split(",") if r]


# --- typed entry points ---------------------------------------------------------------


def run_main(
    scenario: str = "obstacles5",
    *,
    algorithm: str | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    out: Path | None = None,
    port: int = 0,
    step_timeout: float = 30.0,
    zenoh_config: Path | None = None,
    secure: Path | None = None,
    quiet: bool = False,
) -> dict[str, Any]:
    """``swarm run``: the multi-process swarm; writes ``out/run.mcap`` and ``out/summary.json``.

    secure: a ``swarm certs`` directory; every process then talks mutual TLS
    under access control, each with its own certificate.
    """
    from swarm.cli import Progress, default_out_dir
    from swarm.launcher import Launcher

    sc = load_scenario(scenario).replace(algorithm=algorithm, iterations=iterations, seed=seed)
    if secure is not None:
        from transport.security import SecureConfig, SecurityError

        admitted = SecureConfig.load(secure, "launcher", "default").robots
        missing = [rid for rid in sc.ids if rid not in admitted]
        if missing:
            raise SecurityError(f"--secure {secure}: no certificate for robot {', '.join(missing)} (add it with 'swarm certs {secure} --robots {','.join(missing)}')")
    out = out or default_out_dir(sc)
    label = f"run {sc.name} ({sc.optimizer.algorithm}, seed {sc.seed}, {len(sc.robots)} robots)"
    progress = Progress(label, enabled=not quiet)
    if not quiet:
        print(f"{label}: starting recorder, coordinator and {len(sc.robots)} robot processes ...", file=sys.stderr)
    launcher = Launcher(scenario, sc, out, port=port, step_timeout=step_timeout, zenoh_config=zenoh_config, secure=secure, progress=progress)
    summary = launcher.run()
    if not quiet:
        J = summary["J"]
        print(f"J: first {J[0]:.4f}  best {max(J):.4f}  last {J[-1]:.4f}  ({summary['loop_s']:.2f} s loop)")
        print(f"wrote {launcher.mcap_path} and {out / 'summary.json'}")
    return summary


def robot_main(args: argparse.Namespace) -> int:
    from swarm.launcher import watch_parent

    watch_parent()
    from robot_agent.agent import RobotAgent
    from swarm.sim import make_robot
    from transport.zenoh_bus import ZenohBus

    sc = _scenario(args)
    ids = list(sc.ids)
    if args.id not in ids:
        raise ScenarioError(sc.source, [f"--id {args.id!r} is not in the team ({', '.join(ids)})"])
    core = make_robot(sc, ids.index(args.id), sc.world())
    with ZenohBus(transport_options(args)) as bus:
        agent = RobotAgent(
            core,
            bus,
            run=_check_run_id(args.run_id),
            wait_for=_roles(args.wait_for),
            startup_timeout=args.startup_timeout,
            join=args.join,
            radius=sc.radius,
        )
        steps = agent.run()
    print(f"robot {args.id}: {steps} steps, {core.distance:.3f} m driven, dropped {dict(agent.drops) or 'none'}")
    return 0


def coordinator_main(args: argparse.Namespace) -> int:
    from swarm.launcher import watch_parent

    watch_parent()
    from coordinator.core import CoordinatorCore
    from coordinator.node import CoordinatorNode
    from transport.zenoh_bus import ZenohBus

    sc = _scenario(args)
    mission = sc.mission()  # the team, settings and free area: never the obstacles
    core, start_step = CoordinatorCore(mission), 0
    preload: dict[str, Any] = {}
    last_targets: bytes | None = None
    if args.resume is not None:
        from logs.reader import read_recording
        from logs.replay import rebuild

        core, start_step, preload, last_targets = rebuild(read_recording(args.resume))
        print(f"coordinator: resuming at step {start_step} from {args.resume} ({len(preload)} of its states recorded)", flush=True)
    with ZenohBus(transport_options(args)) as bus:
        node = CoordinatorNode(
            core,
            bus,
            run=_check_run_id(args.run_id),
            wait_for=_roles(args.wait_for),
            startup_timeout=args.startup_timeout,
            step_timeout=args.step_timeout,
            start_step=start_step,
            preload=preload,
            last_targets=last_targets,
        )
        J = node.run()
    print(f"coordinator: {len(J)} steps, J last {J[-1]:.4f}, dropped {dict(node.stats.drops) or 'none'}")
    return 0


def record_main(args: argparse.Namespace) -> int:
    from swarm.launcher import watch_parent

    watch_parent()
    from logs.recorder import Recorder, default_metadata
    from transport.zenoh_bus import ZenohBus

    metadata: dict[str, dict[str, str]] = {}
    if args.scenario:
        sc = _scenario(args)
        metadata = default_metadata(
            sc.text,
            seed=sc.seed,
            command=sys.argv,
            extra={"scenario_ref": args.scenario, "algorithm": sc.optimizer.algorithm, "iterations": str(sc.optimizer.iterations), "run_id": args.run_id},
        )
    with ZenohBus(transport_options(args)) as bus:
        rec = Recorder(bus, args.out, run=_check_run_id(args.run_id), metadata=metadata, until_done=args.until_done)
        n = rec.run()
    print(f"recorder: {n} messages on {len(rec.per_channel)} channels written to {args.out}")
    return 0


def router_main(args: argparse.Namespace) -> int:
    from transport.zenoh_bus import ZenohBus

    opts = transport_options(args, mode="router")
    with ZenohBus(opts):
        print(f"zenoh router listening on {', '.join(opts.listen)} (Ctrl-C to stop)", file=sys.stderr, flush=True)
        try:
            while True:
                time.sleep(3600)
        except KeyboardInterrupt:
            pass
    return 0


# --- argparse ---------------------------------------------------------------------------


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("run", help="run the multi-process swarm over Zenoh, recorded to MCAP")
    _overrides(p)
    p.add_argument("--out", type=Path, help="output directory (default: runs/<scenario>-<time>)")
    p.add_argument("--port", type=int, default=0, help="hub port on 127.0.0.1 (default: a free one)")
    p.add_argument("--step-timeout", type=float, default=30.0, help="seconds the coordinator waits for a step's states")
    p.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config for every process")
    p.add_argument("--secure", type=Path, metavar="DIR", help="mutual TLS and access control for every process, certificates from DIR (see 'swarm certs')")
    p.add_argument("--quiet", action="store_true", help="no progress output")

    p = sub.add_parser("robot", help="one robot agent process (simulated sensor and motion)")
    _overrides(p)
    p.add_argument("--id", required=True, help="which robot of the scenario's team this process is")
    p.add_argument("--join", action="store_true", help="join a run in progress (admitted at the next step)")
    p.add_argument("--wait-for", default="coordinator", help="roles to see before reporting ready (comma-separated)")
    p.add_argument("--startup-timeout", type=float, default=60.0)
    add_transport_arguments(p)

    p = sub.add_parser("coordinator", help="the coordinator process (never reads the obstacles)")
    _overrides(p)
    p.add_argument("--wait-for", default="", help="roles to see before starting, e.g. 'recorder'")
    p.add_argument("--startup-timeout", type=float, default=60.0)
    p.add_argument("--step-timeout", type=float, default=30.0)
    p.add_argument("--resume", type=Path, metavar="RUN.mcap", help="continue a run whose coordinator died, from its recording")
    add_transport_arguments(p)

    p = sub.add_parser("record", help="record a run's whole key space to MCAP")
    p.add_argument("scenario", nargs="?", help="scenario to store in the file's metadata (optional)")
    p.add_argument("--algorithm", choices=ALGORITHMS)
    p.add_argument("--iterations", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--out", type=Path, required=True, help="MCAP file to write")
    p.add_argument("--until-done", type=int, metavar="M", help="stop once the coordinator and M robots report done")
    p.add_argument("--startup-timeout", type=float, default=60.0, help=argparse.SUPPRESS)
    add_transport_arguments(p)

    p = sub.add_parser("router", help="run a Zenoh router (for multi-host set-ups)")
    add_transport_arguments(p, listen_default="tcp/0.0.0.0:7447")


def dispatch(args: argparse.Namespace) -> int:
    if args.command == "run":
        run_main(
            args.scenario,
            algorithm=args.algorithm,
            iterations=args.iterations,
            seed=args.seed,
            out=args.out,
            port=args.port,
            step_timeout=args.step_timeout,
            zenoh_config=args.zenoh_config,
            secure=args.secure,
            quiet=args.quiet,
        )
        return 0
    handlers = {"robot": robot_main, "coordinator": coordinator_main, "record": record_main, "router": router_main}
    return handlers[args.command](args)
