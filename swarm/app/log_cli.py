"""Subcommands over recordings: replay (summary, --check, --publish) and report."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from swarm.app.common import VIEW_DEFAULT, add_transport_arguments, transport_options
from swarm.domain.errors import SwarmError

__all__ = ["add_parsers", "dispatch", "replay_main", "report_main"]


def replay_main(
    log: Path,
    *,
    check: bool = False,
    publish: bool = False,
    rate: float = 1.0,
    topics: list[str] | None = None,
    start: float | None = None,
    end: float | None = None,
    run_id: str | None = None,
    wait_for: str = "",
    as_json: bool = False,
    export_foxglove: Path | None = None,
    transport: Any = None,
    view: str | None = None,
    seek: int | None = None,
) -> int:
    from logs import replay
    from logs.reader import CorruptRecording, read_recording, stream_recording

    chosen = [name for name, on in (("--check", check), ("--publish", publish), ("--export-foxglove", export_foxglove is not None), ("--view", view is not None)) if on]
    if len(chosen) > 1:
        raise SwarmError(f"{' and '.join(chosen)}: choose one")
    if seek is not None and view is None:
        raise SwarmError("--seek needs --view (it is where the view starts)")
    address = None
    if view is not None:
        from swarm.app.common import parse_hostport

        address = parse_hostport(view, "--view")  # before the recording is read
    if not chosen:
        # Only the summary: one pass over a stream, so a long run's messages are never all in memory.
        stream = stream_recording(log)
        summary = replay.summarize(stream)
        if not stream.complete:
            print(f"{log}: recording cut short; recovered {summary['messages']} messages ({stream.bytes_read} bytes) up to the last whole record", file=sys.stderr)
        if as_json:
            print(json.dumps(summary, indent=1))
        else:
            _print_summary(summary)
        return 0
    try:
        rec = read_recording(log)
    except CorruptRecording as exc:
        if not check:
            raise
        print(f"{exc}; not verified", file=sys.stderr)
        return 1  # --check fails on a damaged file like on a mismatch
    if not rec.complete:
        print(f"{log}: recording cut short; recovered {len(rec.messages)} messages ({rec.bytes_read} bytes) up to the last whole record", file=sys.stderr)
    if address is not None:
        return _serve_replay(rec, log, address, rate=rate, seek=seek)
    if export_foxglove is not None:
        from logs.view import export_foxglove as export

        if export_foxglove.is_dir() or (export_foxglove.exists() and not export_foxglove.is_file()):
            raise SwarmError(f"--export-foxglove {export_foxglove}: is a directory (or not a regular file); give the MCAP file to write")
        try:
            export_foxglove.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise SwarmError(f"--export-foxglove {export_foxglove}: cannot create {export_foxglove.parent}: {exc.strerror or exc}") from exc

        n = export(rec, export_foxglove)
        print(f"wrote {n} Foxglove messages (/scene, /explored, /coverage, /events) to {export_foxglove}")
        return 0
    if check:
        from swarm.app.verify import check as verify

        result = verify(rec)
        if result.ok:
            print(f"verified {result.verified} {result.unit}")
            return 0
        print(f"{log}: verification failed after {result.verified} verified {result.unit.split()[0]}: {result.mismatch}")
        return 1
    if publish:
        from transport.presence import wait_for_departure, wait_for_roles
        from transport.zenoh_bus import ZenohBus

        with ZenohBus(transport) as bus:
            roles = [r for r in wait_for.split(",") if r]
            target_run = run_id or (rec.messages[0].topic.split("/")[1] if rec.messages else "default")
            wait_for_roles(bus, target_run, roles, 60.0, who="replay")
            t0 = time.perf_counter()
            alive: dict[str, int] = {}

            def hold() -> None:  # let what is still queued reach them before the tokens go and the session closes
                for role in roles:
                    wait_for_departure(bus, target_run, role, 10.0)

            n = replay.publish(rec, bus, rate=rate, topics=topics or (), start_s=start, end_s=end, run_id=run_id, liveliness=alive, hold=hold)
        print(f"published {n} messages in {time.perf_counter() - t0:.2f} s, and {alive['up']} liveliness tokens ({alive['down']} withdrawn as recorded)")
    return 0


def _serve_replay(rec: Any, log: Path, address: tuple[str, int], *, rate: float, seek: int | None) -> int:
    """``swarm replay LOG --view``: serve the recording to Foxglove at ``rate``, from step ``seek``."""
    import signal
    import threading

    from logs.replay import scenario_of
    from logs.view import FoxgloveServer, Playback, ViewTeam
    from swarm.app.common import check_port_free
    from swarm.domain.errors import LogError

    host, port = address
    check_port_free(host, port, "--view")
    try:
        team: ViewTeam | None = ViewTeam.of(scenario_of(rec), source=f"{log} (metadata)")
    except LogError as exc:
        print(f"{exc}: the view shows no map", file=sys.stderr)
        team = None
    playback = Playback(rec, team=team, rate=rate)
    if seek is not None:
        playback.seek(playback.time_of_step(seek))
    server = FoxgloveServer(host, port, name=f"swarm replay {log.name}", time_range=(playback.start_ns, playback.end_ns))
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, frame: stop.set())
    pace = "as fast as it can" if rate == 0 else f"at {rate:g}x the recorded pace"
    start = f" from step {seek}" if seek is not None else ""
    say = lambda line: print(line, file=sys.stderr, flush=True)  # noqa: E731
    try:
        n = playback.play(
            server,
            stop=stop,
            waiting=lambda: say(f"replay: {log}, {len(playback.steps)} steps, served at {server.url}{start} {pace} once Foxglove connects (Open connection -> Foxglove WebSocket; Ctrl-C to stop)"),
            idle=lambda: say("replay: end of the recording; still serving its last frame (Ctrl-C to stop)"),
        )
    finally:
        server.close()
    print(f"replay: {n} scenes served")
    return 0


def _size(n: float) -> str:
    if n < 1024:
        return f"{n:.0f} B"
    for unit in ("KiB", "MiB", "GiB"):
        n /= 1024
        if n < 1024 or unit == "GiB":
            break
    return f"{n:.1f} {unit}"


def _when(ns: int) -> str:
    return time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(ns / 1e9)) + f".{(ns // 1_000_000) % 1000:03d} UTC"


def _print_summary(s: dict[str, Any]) -> None:
    """The summary in the style of ``mcap info`` / ``ros2 bag info``: one fact per line."""
    from logs.replay import drops_in_words

    state = "complete (summary and CRCs checked)" if s["complete"] else s.get("recovered", "recording cut short")
    rows: list[tuple[str, str]] = [("file", s["file"]), ("size", f"{_size(s.get('size_bytes', 0))}, {state}")]
    if "duration_s" in s:
        rows.append(("duration", f"{s['duration_s']:.3f} s"))
        rows.append(("start", _when(s["start_ns"])))
        rows.append(("end", _when(s["end_ns"])))
    if "chunks" in s:
        ratio = s["uncompressed_bytes"] / max(1, s["compressed_bytes"])
        rows.append(("compression", f"{', '.join(s['compression'])}: {s['chunks']} chunks, {_size(s['uncompressed_bytes'])} in {_size(s['compressed_bytes'])} ({ratio:.1f}x)"))
    rows.append(("messages", f"{s['messages']} on {len(s['channels'])} channels"))
    how = f"{s.get('algorithm', '?')}, distributed" if s.get("distributed") else s.get("algorithm", "?")
    rows.append(("scenario", f"{s.get('scenario')}   algorithm {how}   seed {s.get('seed', '?')}"))
    if "team" in s:
        rows.append(("team", ", ".join(f"{r['id']} (r={r['range']:g} m)" for r in s["team"])))
    rows.append(("steps", str(s["steps"])))
    if "J" in s:
        J = s["J"]
        rows.append(("J", f"first {J['first']:.4f}   best {J['best']:.4f} (step {J['best_step']})   last {J['last']:.4f}"))
    if s["distance_m"]:
        rows.append(("distance", ", ".join(f"{rid} {d:.2f} m" for rid, d in s["distance_m"].items())))
    rows.append(("dropped", drops_in_words(s["dropped"])))
    rows.append(("robots lost", ", ".join(f"{x['robot']} at step {x['step']}" for x in s["lost"]) or "none"))
    width = max(len(k) for k, _ in rows) + 1
    for key, value in rows:
        print(f"{key + ':':<{width}} {value}")
    print("channels:")
    info = s.get("channel_info", {})
    print(f"  {'count':>7}  {'rate/s':>8}  {'type':<12} key")
    for topic, n in s["channels"].items():
        c = info.get(topic, {})
        print(f"  {n:>7}  {c.get('rate_hz', 0.0):>8.2f}  {c.get('type', '?'):<12} {topic}")


def report_main(log: Path, *, out: Path, animate: Path | None = None) -> list[Path]:
    from logs.report import animate as make_gif
    from logs.report import check_animation_path, figure, load_run

    if animate is not None:
        check_animation_path(animate)  # before anything is written
    run = load_run(log)
    written = [figure(run, out)]
    if animate is not None:
        written.append(make_gif(run, animate))
    for p in written:
        print(f"wrote {p}")
    return written


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("replay", help="summarise, verify (--check) or re-publish (--publish) a recording")
    p.add_argument("log", type=Path, help="run.mcap")
    p.add_argument("--check", action="store_true", help="re-derive every recorded target from the recorded inputs")
    p.add_argument("--publish", action="store_true", help="put every recorded message back on the bus, liveliness as tokens (all but the recorder's own)")
    p.add_argument("--rate", type=float, default=1.0, help="with --publish or --view: 1 = recorded pace, 0 = as fast as possible")
    p.add_argument("--topics", action="append", metavar="KEYEXPR", help="with --publish: only these key expressions (repeatable)")
    p.add_argument("--start", type=float, metavar="S", help="with --publish: skip the first S seconds")
    p.add_argument("--end", type=float, metavar="S", help="with --publish: stop S seconds after the first message")
    p.add_argument("--wait-for", default="", metavar="ROLES", help="with --publish: roles to see (liveliness) before starting, e.g. 'recorder'")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--export-foxglove", type=Path, metavar="OUT", help="write OUT.mcap with JSON channels Foxglove displays")
    p.add_argument(
        "--view", nargs="?", const=VIEW_DEFAULT, metavar="HOST:PORT",
        help=f"serve the recording to Foxglove (WebSocket) at --rate, seekable (default address {VIEW_DEFAULT})",
    )  # fmt: skip
    p.add_argument("--seek", type=int, metavar="STEP", help="with --view: start at this step")
    add_transport_arguments(p)
    p.set_defaults(run_id=None)

    p = sub.add_parser("report", help="figure of a run (environment, trajectories, coverage, J curve)")
    p.add_argument("log", type=Path, help="run.mcap or summary.json")
    p.add_argument("-o", "--out", type=Path, required=True, help="figure file (.png, .svg, .pdf)")
    p.add_argument("--animate", type=Path, metavar="GIF", help="also write an animation of the coverage")


def dispatch(args: argparse.Namespace) -> int:
    if args.command == "replay":
        if args.rate < 0:
            from swarm.domain.errors import SwarmError

            raise SwarmError(f"--rate must be >= 0, got {args.rate}")
        return replay_main(
            args.log,
            check=args.check,
            publish=args.publish,
            rate=args.rate,
            topics=args.topics,
            start=args.start,
            end=args.end,
            run_id=args.run_id,
            wait_for=args.wait_for,
            as_json=args.json,
            export_foxglove=args.export_foxglove,
            transport=transport_options(args) if args.publish else None,
            view=args.view,
            seek=args.seek,
        )
    report_main(args.log, out=args.out, animate=args.animate)
    return 0
