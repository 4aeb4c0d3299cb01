"""Subcommands of the distributed runtime: run, robot, coordinator, record, router.

Each is a thin argparse layer over a typed ``*_main`` function. Transport flags
(``--listen``, ``--connect``, ``--zenoh-config``) come from one helper so every
process can be pointed at another host the same way.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time
from pathlib import Path
from typing import Any

from swarm.app.common import (
    VIEW_DEFAULT,
    Progress,
    add_scenario_arguments,
    add_transport_arguments,
    check_port_free,
    check_run_id,
    claim_out_dir,
    distributed_scenario,
    parse_hostport,
    say_if_unlinked,
    roles,
    scenario_from_args,
    transport_options,
)
from swarm.domain.errors import SwarmError, ScenarioError
from swarm.domain.plugins import optimizer_names
from swarm.domain.scenario import Mission, Scenario, load_scenario

__all__ = ["add_parsers", "dispatch", "run_main", "robot_main", "coordinator_main", "record_main", "router_main", "view_main"]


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
    insecure: bool = False,
    force: bool = False,
    run_id: str | None = None,
    quiet: bool = False,
    view: str | None = None,
    topology: str = "router",
    distributed: bool = False,
    lockstep: bool = False,
) -> dict[str, Any]:
    """``swarm run``: the multi-process swarm; writes ``out/run.mcap`` and ``out/summary.json``.

    Secure by default: every process talks mutual TLS under access control,
    each with its own certificate, from ``secure`` (a ``swarm certs``
    directory) or else from a CA and certificates made for this run alone in
    ``out/certs`` (keys owner-only). ``insecure`` runs in the clear instead.
    ``view`` (HOST:PORT) also serves the run live to Foxglove from a viewer process.
    ``distributed``: the robots decide their own moves, a monitor measures J
    (``lockstep``: deterministic, as ``swarm sim --distributed``).
    """
    from swarm.app.launcher import Launcher

    if not 0 <= port <= 65535:
        raise SwarmError(f"--port {port}: out of range (0-65535; 0 picks a free one)")
    if not 0.05 <= step_timeout <= 86400:  # also refuses nan
        raise SwarmError(f"--step-timeout {step_timeout}: must be between 0.05 and 86400 seconds")
    sc = load_scenario(scenario).replace(algorithm=algorithm, iterations=iterations, seed=seed)
    if lockstep and not distributed:
        raise SwarmError("--lockstep: only with --distributed (a centralized run is always in lockstep with its coordinator)")
    if distributed:
        sc = distributed_scenario(sc, algorithm)
    if secure is not None:
        from transport.security import SecureConfig, SecurityError

        admitted = SecureConfig.load(secure, "launcher", "default").robots
        missing = [rid for rid in sc.ids if rid not in admitted]
        if missing:
            raise SecurityError(f"--secure {secure}: no certificate for robot {', '.join(missing)} (add it with 'swarm certs {secure} --robots {','.join(missing)}')")
    if insecure and secure is not None:
        raise SwarmError("--insecure and --secure contradict each other: choose one")
    if view is not None:
        check_port_free(*parse_hostport(view, "--view"), "--view")
        if secure is not None and not (secure / "viewer.pem").is_file():
            raise SwarmError(f"--secure {secure}: no certificate for the viewer (viewer.pem); add it with 'swarm certs {secure} --robots {','.join(sc.ids)}'")
    out = claim_out_dir(out, sc, force=force)
    how_run = f"distributed {sc.optimizer.algorithm}{', lockstep' if lockstep else ''}" if distributed else sc.optimizer.algorithm
    label = f"run {sc.name} ({how_run}, seed {sc.seed}, {len(sc.robots)} robots)"
    if secure is None and not insecure:
        from swarm.app.certs import generate

        secure = generate(out / "certs", list(sc.ids)).ca.parent  # a CA for this run alone
        how = f"mutual TLS, certificates made for this run in {secure}"
    elif secure is not None:
        how = f"mutual TLS, certificates from {secure}"
    else:
        how = "IN THE CLEAR (--insecure): any process that reaches the hub can publish into this run, targets included"
    progress = Progress(label, enabled=not quiet)
    launcher = Launcher(
        scenario, sc, out, port=port, run_id=check_run_id(run_id) if run_id else "", step_timeout=step_timeout, zenoh_config=zenoh_config, secure=secure, progress=progress,
        view=view, topology=topology, distributed=distributed, lockstep=lockstep,
    )  # fmt: skip
    if not quiet:
        # What another process needs to join or record this run, before anything else.
        print(f"{label}: run id {launcher.run_id}  hub {launcher.hub}  output {out}", file=sys.stderr)
        print(f"{label}: {how}", file=sys.stderr)
        extra = ", a viewer" if view is not None else ""
        print(f"{label}: starting recorder{extra}, {'monitor' if distributed else 'coordinator'} and {len(sc.robots)} robot processes ...", file=sys.stderr)
    try:
        summary = launcher.run()
    except KeyboardInterrupt:
        if (out / "summary.json").exists():
            print(f"{label}: interrupted; what was recorded is in {launcher.mcap_path} and {out / 'summary.json'}", file=sys.stderr)
        raise
    if not quiet:
        J = summary["J"]
        print(f"J: first {J[0]:.4f}  best {max(J):.4f}  last {J[-1]:.4f}  ({summary['loop_s']:.2f} s loop)")
    print(f"wrote {launcher.mcap_path} and {out / 'summary.json'}")  # also with --quiet
    return summary


def robot_main(args: argparse.Namespace) -> int:
    from swarm.app.launcher import watch_parent

    watch_parent()
    from robot_agent.agent import RobotAgent
    from swarm.app.sim import make_robot
    from transport.zenoh_bus import ZenohBus

    sc = scenario_from_args(args)
    ids = list(sc.ids)
    if args.id not in ids:
        raise ScenarioError(sc.source, [f"--id {args.id!r} is not in the team ({', '.join(ids)})"])
    if args.lockstep and not args.distributed:
        raise SwarmError("--lockstep: only with --distributed (a centralized run is always in lockstep with its coordinator)")
    if args.distributed:
        return _peer_main(args, distributed_scenario(sc, args.algorithm))
    core = make_robot(sc, ids.index(args.id), sc.world())
    with ZenohBus(transport_options(args)) as bus:
        say_if_unlinked(bus, args.connect, f"robot {args.id}")
        agent = RobotAgent(
            core,
            bus,
            run=check_run_id(args.run_id),
            wait_for=roles(args.wait_for),
            startup_timeout=args.startup_timeout,
            join=args.join,
            radius=sc.radius,
        )
        steps = agent.run()
    print(f"robot {args.id}: {steps} steps, {core.distance:.3f} m driven, dropped {dict(agent.drops) or 'none'}")
    return 0


def _peer_main(args: argparse.Namespace, sc: Scenario) -> int:
    """``swarm robot --distributed``: a robot that decides its own moves (robot_agent.peer)."""
    from robot_agent.distributed import DistributedPlanner
    from robot_agent.peer import MAX_AGE, PeerAgent
    from swarm.app.sim import make_robot
    from transport.zenoh_bus import ZenohBus

    max_age = args.max_age if args.max_age is not None else (10 * MAX_AGE if args.lockstep else MAX_AGE)
    if not 0.01 <= max_age <= 3600:  # also refuses nan
        raise SwarmError(f"--max-age {max_age}: must be between 0.01 and 3600 seconds")
    core = make_robot(sc, list(sc.ids).index(args.id), sc.world())
    planner = DistributedPlanner(sc.mission(), args.id, lag=0 if args.lockstep else 1)
    with ZenohBus(transport_options(args)) as bus:
        say_if_unlinked(bus, args.connect, f"robot {args.id}")
        agent = PeerAgent(
            core, planner, bus, run=check_run_id(args.run_id), team=sc.ids, iterations=sc.optimizer.iterations, lockstep=args.lockstep,
            comm_radius=sc.comm_radius, max_age=max_age, wait_for=roles(args.wait_for), startup_timeout=args.startup_timeout, join=args.join,
        )  # fmt: skip
        steps = agent.run()
    print(f"robot {args.id}: {steps} steps (distributed), {core.distance:.3f} m driven, dropped {dict(agent.drops) or 'none'}")
    return 0


def coordinator_main(args: argparse.Namespace) -> int:
    from swarm.app.launcher import watch_parent

    watch_parent()
    from coordinator.core import CoordinatorCore
    from coordinator.node import CoordinatorNode
    from transport.zenoh_bus import ZenohBus

    if not 0.05 <= args.step_timeout <= 86400:  # also refuses nan
        raise SwarmError(f"--step-timeout {args.step_timeout}: must be between 0.05 and 86400 seconds")
    sc = scenario_from_args(args)
    mission = sc.mission()  # the team, settings and free area: never the obstacles
    if args.monitor:
        if args.resume is not None:
            raise SwarmError("--resume and --monitor: a monitor has nothing to resume (it decides nothing); start a new one")
        return _monitor_main(args, mission)
    core, start_step = CoordinatorCore(mission), 0
    preload: dict[str, Any] = {}
    last_targets: bytes | None = None
    if args.resume is not None:
        from logs.reader import read_recording
        from swarm.app.verify import rebuild

        core, start_step, preload, last_targets = rebuild(read_recording(args.resume))
        print(f"coordinator: resuming at step {start_step} from {args.resume} ({len(preload)} of its states recorded)", flush=True)
    with ZenohBus(transport_options(args)) as bus:
        say_if_unlinked(bus, args.connect, "coordinator")
        node = CoordinatorNode(
            core,
            bus,
            run=check_run_id(args.run_id),
            wait_for=roles(args.wait_for),
            startup_timeout=args.startup_timeout,
            step_timeout=args.step_timeout,
            start_step=start_step,
            preload=preload,
            last_targets=last_targets,
            say=lambda line: print(line, file=sys.stderr, flush=True),
        )
        J = node.run()
    print(f"coordinator: {len(J)} steps, J last {J[-1]:.4f}, dropped {dict(node.stats.drops) or 'none'}")
    return 0


def _monitor_main(args: argparse.Namespace, mission: Mission) -> int:
    """``swarm coordinator --monitor``: the team's J of a distributed run, for the log (coordinator.monitor)."""
    from coordinator.monitor import MonitorNode
    from transport.zenoh_bus import ZenohBus

    with ZenohBus(transport_options(args)) as bus:
        say_if_unlinked(bus, args.connect, "monitor")
        node = MonitorNode(
            mission, bus, run=check_run_id(args.run_id), wait_for=roles(args.wait_for), startup_timeout=args.startup_timeout,
            say=lambda line: print(line, file=sys.stderr, flush=True),
        )  # fmt: skip
        J = node.run()
    last = f"J last {J[-1]:.4f}" if J else "no step complete"
    print(f"monitor: {len(J)} steps, {last}, dropped {dict(node.drops) or 'none'}")
    return 0


def record_main(args: argparse.Namespace) -> int:
    from swarm.app.launcher import watch_parent

    watch_parent()
    from logs.recorder import Recorder, default_metadata
    from transport.zenoh_bus import ZenohBus

    out = Path(args.out)
    if out.is_dir() or (out.exists() and not out.is_file()):
        raise SwarmError(f"--out {out}: is a directory (or not a regular file); give the MCAP file to write, e.g. {out / 'run.mcap'}")
    if not out.parent.is_dir():
        raise SwarmError(f"--out {out}: {out.parent} is not a directory")
    metadata: dict[str, dict[str, str]] = {}
    if args.scenario:
        sc = scenario_from_args(args)
        metadata = default_metadata(
            sc.text,
            seed=sc.seed,
            command=sys.argv,
            extra={"scenario_ref": args.scenario, "algorithm": sc.optimizer.algorithm, "iterations": str(sc.optimizer.iterations), "run_id": args.run_id},
        )
    quiet = False  # once the recorder runs (or the first signal was acted on), signals here are ignored

    def on_signal(signum: int, frame: object) -> None:
        # Before the recorder runs, the first signal stops us as Ctrl-C does. Once it has
        # run, its file is sealed and a late or repeated signal must not kill the close.
        nonlocal quiet
        if not quiet:
            quiet = True
            raise KeyboardInterrupt

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    with ZenohBus(transport_options(args)) as bus:
        say_if_unlinked(bus, args.connect, "recorder")
        rec = Recorder(
            bus, args.out, run=check_run_id(args.run_id), metadata=metadata, until_done=args.until_done, say=lambda line: print(line, file=sys.stderr, flush=True)
        )
        quiet = True
        n = rec.run()  # installs its own handlers meanwhile (they stop it at a safe point)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_IGN)  # kept through interpreter shutdown, unlike a Python handler
    print(f"recorder: {n} messages on {len(rec.per_channel)} channels written to {args.out}")
    return 0


def view_main(args: argparse.Namespace) -> int:
    """``swarm view``: serve a running swarm to Foxglove over its WebSocket protocol."""
    from swarm.app.launcher import watch_parent

    watch_parent()
    from logs.view import FoxgloveServer, LiveView, ViewTeam
    from transport.zenoh_bus import ZenohBus

    host, port = parse_hostport(args.serve, "--serve")
    run_id = check_run_id(args.run_id)
    team = ViewTeam.of(scenario_from_args(args), source=args.scenario) if args.scenario else None
    opts = transport_options(args)
    if host not in ("127.0.0.1", "localhost", "::1"):
        print(f"viewer: warning: serving on {host}:{port}, beyond loopback: anyone who reaches it can watch the run (read-only; the WebSocket is not encrypted)", file=sys.stderr, flush=True)
    server = FoxgloveServer(host, port, name=f"swarm {run_id}")
    try:
        with ZenohBus(opts) as bus:
            say_if_unlinked(bus, args.connect, "viewer")
            view = LiveView(
                bus, server, run=run_id, team=team, until_done=args.until_done, url=server.url, say=lambda line: print(line, file=sys.stderr, flush=True)
            )
            known = f"the map of {args.scenario}" if team else "no map (no scenario given: only what the robots report)"
            print(f"viewer: run {run_id} served at {server.url} for Foxglove (Open connection -> Foxglove WebSocket), {known}", file=sys.stderr, flush=True)

            def on_signal(signum: int, frame: object) -> None:
                view.stop()

            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, on_signal)
            n = view.run()
    finally:
        server.close()
    print(f"viewer: {n} scenes served; {view.overflow} samples dropped while behind; malformed {dict(view.model.dropped) or 'none'}")
    return 0


def router_main(args: argparse.Namespace) -> int:
    from transport.zenoh_bus import ZenohBus

    opts = transport_options(args, mode="router")
    exposed = [e for e in opts.listen if not any(h in e for h in ("/127.", "/localhost:", "/[::1]:"))]
    if exposed and opts.secure is None:
        print(
            f"swarm router: warning: listening on {', '.join(exposed)} in the clear: any host that reaches it can publish into"
            " the runs it routes (targets included); use --secure DIR (see 'swarm certs') across machines",
            file=sys.stderr,
            flush=True,
        )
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
    add_scenario_arguments(p)
    p.add_argument("--out", type=Path, help="output directory (default: runs/<scenario>-<time>, made unique); must be new or empty")
    p.add_argument("--force", action="store_true", help="write into a non-empty --out, overwriting its files")
    p.add_argument("--run-id", help="namespace of the run's key expressions (default: <scenario>-<random>)")
    p.add_argument("--port", type=int, default=0, help="hub port on 127.0.0.1 (default: a free one)")
    p.add_argument("--step-timeout", type=float, default=30.0, help="seconds the coordinator waits for a step's states")
    p.add_argument("--zenoh-config", type=Path, metavar="FILE", help="Zenoh JSON5 config for every process")
    p.add_argument("--secure", type=Path, metavar="DIR", help="certificates from DIR (see 'swarm certs') instead of ones made for this run")
    p.add_argument("--insecure", action="store_true", help="run in the clear: no TLS, no access control (any process on the link can publish targets)")
    p.add_argument("--quiet", action="store_true", help="no progress output")
    p.add_argument(
        "--view", nargs="?", const=VIEW_DEFAULT, metavar="HOST:PORT",
        help=f"serve the run live to Foxglove (WebSocket) while it runs (default address {VIEW_DEFAULT}); see 'swarm view'",
    )  # fmt: skip
    p.add_argument(
        "--topology", choices=("router", "mesh"), default="router",
        help="router (default): the hub is a Zenoh router and every process its client; mesh: every process a Zenoh peer linked to every other",
    )  # fmt: skip
    p.add_argument("--distributed", action="store_true", help="every robot decides its own moves from its neighbours' states; the coordinator only monitors J")
    p.add_argument("--lockstep", action="store_true", help="with --distributed: every robot waits for every state of the same step (deterministic, = swarm sim --distributed)")

    p = sub.add_parser("robot", help="one robot agent process (simulated sensor and motion)")
    add_scenario_arguments(p)
    p.add_argument("--id", required=True, help="which robot of the scenario's team this process is")
    p.add_argument("--join", action="store_true", help="join a run in progress (admitted at the next step)")
    p.add_argument("--distributed", action="store_true", help="decide this robot's own moves from its neighbours' states; no coordinator")
    p.add_argument("--lockstep", action="store_true", help="with --distributed: wait for every robot's state of the same step (deterministic)")
    p.add_argument("--max-age", type=float, metavar="S", help="with --distributed: seconds a silent neighbour is waited for (default 1, lockstep 10)")
    p.add_argument("--wait-for", default="coordinator", help="roles to see before reporting ready (comma-separated)")
    p.add_argument("--startup-timeout", type=float, default=60.0)
    add_transport_arguments(p)

    p = sub.add_parser("coordinator", help="the coordinator process (never reads the obstacles)")
    add_scenario_arguments(p)
    p.add_argument("--wait-for", default="", help="roles to see before starting, e.g. 'recorder'")
    p.add_argument("--startup-timeout", type=float, default=60.0)
    p.add_argument("--step-timeout", type=float, default=30.0)
    p.add_argument("--resume", type=Path, metavar="RUN.mcap", help="continue a run whose coordinator died, from its recording")
    p.add_argument("--monitor", action="store_true", help="observe a distributed run: publish the team's J per step, decide nothing")
    add_transport_arguments(p)

    p = sub.add_parser("record", help="record a run's whole key space to MCAP")
    p.add_argument("scenario", nargs="?", help="scenario to store in the file's metadata (optional)")
    p.add_argument("--algorithm", choices=optimizer_names())
    p.add_argument("--iterations", type=int)
    p.add_argument("--seed", type=int)
    p.add_argument("--out", type=Path, required=True, help="MCAP file to write")
    p.add_argument("--until-done", type=int, metavar="M", help="stop once the coordinator and M robots report done")
    p.add_argument("--startup-timeout", type=float, default=60.0, help=argparse.SUPPRESS)
    add_transport_arguments(p)

    p = sub.add_parser("view", help="serve a running swarm live to Foxglove (WebSocket protocol)")
    p.add_argument("scenario", nargs="?", help="the run's scenario: its map is drawn, and the ranges (optional; the controller never sees the map)")
    p.add_argument("--algorithm", choices=optimizer_names(), help=argparse.SUPPRESS)
    p.add_argument("--iterations", type=int, help=argparse.SUPPRESS)
    p.add_argument("--seed", type=int, help=argparse.SUPPRESS)
    p.add_argument("--serve", default=VIEW_DEFAULT, metavar="HOST:PORT", help=f"where Foxglove connects (default {VIEW_DEFAULT})")
    p.add_argument("--until-done", action="store_true", help="exit once the run is done (default: keep serving its last state until Ctrl-C)")
    add_transport_arguments(p)

    p = sub.add_parser("router", help="run a Zenoh router (for multi-host set-ups)")
    add_transport_arguments(p, listen_default="tcp/127.0.0.1:7447")  # other hosts: an explicit --listen, ideally --secure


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
            insecure=args.insecure,
            force=args.force,
            run_id=args.run_id,
            quiet=args.quiet,
            view=args.view,
            topology=args.topology,
            distributed=args.distributed,
            lockstep=args.lockstep,
        )
        return 0
    handlers = {"robot": robot_main, "coordinator": coordinator_main, "record": record_main, "router": router_main, "view": view_main}
    return handlers[args.command](args)
