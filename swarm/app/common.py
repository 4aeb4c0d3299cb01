"""What the face's subcommands share: progress lines, output directories, scenario and transport flags.

Transport flags (``--listen``, ``--connect``, ``--zenoh-config``, ``--secure``)
come from this one helper so every process can be pointed at another host the
same way.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, TextIO

from swarm.domain.errors import ScenarioError, SwarmError
from swarm.domain.plugins import optimizer_names
from swarm.domain.scenario import Scenario, load_scenario

__all__ = [
    "DEFAULT_SCENARIO",
    "Progress",
    "default_out_dir",
    "claim_out_dir",
    "add_scenario_arguments",
    "scenario_from_args",
    "add_transport_arguments",
    "transport_options",
    "check_run_id",
    "parse_hostport",
    "check_port_free",
    "VIEW_DEFAULT",
    "say_if_unlinked",
    "roles",
]

DEFAULT_SCENARIO = "obstacles5"


class Progress:
    """Iteration / J progress on stderr: one rewritten line on a terminal; otherwise a line
    at the first step, every 10% and at least every 5 s."""

    def __init__(self, label: str, *, stream: TextIO | None = None, enabled: bool = True) -> None:
        self.label = label
        self.stream: TextIO = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.enabled = enabled
        self.t0 = time.perf_counter()
        self._last = -1.0

    def __call__(self, k: int, total: int, J: float, extra: str = "") -> None:
        if not self.enabled:
            return
        done = k + 1 == total
        now = time.perf_counter()
        if self.tty:
            if now - self._last < 0.1 and not done:
                return
            self._last = now
            end = "\n" if done else ""
            print(f"\r{self.label}: step {k + 1}/{total}  J={J:.4f}{extra}  {now - self.t0:.1f}s   ", end=end, file=self.stream, flush=True)
        elif done or k == 0 or (k + 1) % max(1, total // 10) == 0 or now - self._last >= 5.0:
            self._last = now
            print(f"{self.label}: step {k + 1}/{total}  J={J:.4f}{extra}  {now - self.t0:.1f}s", file=self.stream, flush=True)


def default_out_dir(scenario: Scenario) -> Path:
    return Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%d-%H%M%S')}"


def claim_out_dir(out: Path | None, scenario: Scenario, *, force: bool = False) -> Path:
    """The output directory of one run, created and owned by it.

    Without ``out``: ``runs/<scenario>-<time>``, with ``-2``, ``-3``, ... added when
    another run took that name (the directory is created exclusively, so two runs
    started in the same second never share one). With ``out``: it must not exist
    or be empty, unless ``force`` (then files in it may be overwritten).
    """
    if out is None:
        base = default_out_dir(scenario)
        base.parent.mkdir(parents=True, exist_ok=True)
        for n in range(1, 10_000):
            path = base if n == 1 else base.with_name(f"{base.name}-{n}")
            try:
                path.mkdir()
            except FileExistsError:
                continue
            return path
        raise SwarmError(f"{base.parent}: no free run directory name for {base.name} (9999 taken)")
    if out.exists() and not out.is_dir():
        raise SwarmError(f"--out {out}: exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not force:
        raise SwarmError(f"--out {out}: exists and is not empty; choose another directory, or --force to overwrite what is in it")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise SwarmError(f"--out {out}: cannot create the directory: {exc.strerror or exc}") from exc
    return out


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
        "--mode", choices=("peer", "client"), default="peer",
        help="Zenoh session mode: peer (default: links to every peer it learns of) or client (everything through the router or hub it connects to; listens nowhere)",
    )  # fmt: skip
    g.add_argument(
        "--lease-ms", type=int, default=None, metavar="MS",
        help="Zenoh link lease: a hung peer is declared gone after this long (default 2000; swarm run scales it with the team)",
    )  # fmt: skip
    p.set_defaults(_listen_default=listen_default)


# The certificate (common name) each subcommand presents with --secure; a robot presents its --id.
_IDENTITY = {"coordinator": "coordinator", "record": "recorder", "router": "router", "replay": "replay", "view": "viewer"}


def transport_options(args: argparse.Namespace, *, mode: str | None = None, identity: str | None = None) -> Any:
    """The subcommand's :class:`ZenohOptions`; with ``--secure DIR`` as ``identity`` (default: by subcommand).

    ``mode``: the Zenoh session mode (default ``--mode``: peer, or client, which listens nowhere).
    """
    mode = mode or getattr(args, "mode", None) or "peer"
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
        secure = SecureConfig.load(args.secure, name, check_run_id(args.run_id))
        listen_default = "tls/" + listen_default.removeprefix("tcp/")
    lease = getattr(args, "lease_ms", None)
    if lease is not None and lease < 100:
        raise SwarmError(f"--lease-ms must be at least 100, got {lease}")
    if mode == "client" and args.listen:
        raise SwarmError("--mode client listens nowhere: drop --listen (it reaches the others through what it connects to)")
    if mode == "client" and not args.connect:
        raise SwarmError("--mode client needs --connect ENDPOINT (a router or swarm run's hub)")
    return ZenohOptions(
        listen=args.listen or ([] if mode == "client" else [listen_default]),
        connect=args.connect,
        mode=mode,
        config_file=args.zenoh_config,
        secure=secure,
        **({"lease_ms": lease} if lease is not None else {}),
    )


def add_scenario_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("scenario", nargs="?", default=DEFAULT_SCENARIO, help=f"built-in name or TOML path (default: {DEFAULT_SCENARIO})")
    p.add_argument("--algorithm", choices=optimizer_names(), help="override [optimizer].algorithm")
    p.add_argument("--iterations", type=int, help="override [optimizer].iterations")
    p.add_argument("--seed", type=int, help="override the scenario seed")


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    return load_scenario(args.scenario).replace(algorithm=args.algorithm, iterations=args.iterations, seed=args.seed)


def distributed_scenario(sc: Scenario, algorithm: str | None) -> Scenario:
    """``sc`` with the controller every robot runs in a distributed run; ``algorithm``: the one asked for, if any."""
    from robot_agent.distributed import per_robot_algorithm

    try:
        return sc.replace(algorithm=per_robot_algorithm(sc.optimizer.algorithm, explicit=algorithm is not None))
    except ValueError as exc:
        raise SwarmError(str(exc)) from exc


def check_run_id(run_id: str) -> str:
    from transport import keys

    if not keys.valid_name(run_id):
        raise ScenarioError("--run-id", [f"{run_id!r} must be 1-64 letters, digits, '-' or '_'"])
    return run_id


VIEW_DEFAULT = "127.0.0.1:8765"  # Foxglove's default WebSocket address


def parse_hostport(text: str, flag: str) -> tuple[str, int]:
    """``"HOST:PORT"`` (IPv6 as ``[::1]:PORT``) as (host, port); SwarmError naming ``flag`` otherwise."""
    host, sep, port = text.rpartition(":")
    host = host.strip("[]")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise SwarmError(f"{flag} {text!r}: expected HOST:PORT with a port 0-65535, e.g. {VIEW_DEFAULT}")
    return host, int(port)


def check_port_free(host: str, port: int, flag: str) -> None:
    """Refuse at once a viewer address that is taken (port 0: any free one, always fine)."""
    import socket

    if port == 0:
        return
    try:
        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.bind((host, port))
    except OSError as exc:
        raise SwarmError(f"{flag} {host}:{port}: cannot listen there: {exc.strerror or exc} (another viewer, or Foxglove's own bridge? choose another port)") from exc


def roles(text: str) -> list[str]:
    return [r for r in text.split(",") if r]


def say_if_unlinked(bus: Any, connect: Sequence[str], who: str, *, wait: float = 3.0) -> None:
    """Say at once (within ``wait`` s) that nothing answers at the ``--connect`` endpoints.

    Not fatal: hand-started processes may come up in any order, and Zenoh keeps
    trying; but a wrong address should not look like a slow peer.
    """
    if not connect or bus.wait_linked(wait):
        return
    print(f"{who}: no link to {', '.join(connect)} after {wait:g} s: nothing answers there (wrong address or port, or not started yet); still trying", file=sys.stderr, flush=True)
