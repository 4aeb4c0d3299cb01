"""The floor under the swarm's bus round trip: a plain Zenoh ping-pong between two processes.

The parent opens a peer session listening on ``tcp/127.0.0.1:<port>`` with
multicast scouting off, spawns an echo child (``[sys.executable, "-m",
"bench.pingpong", "--echo", ...]``, never a fork after ``zenoh.open``) that
connects to it, and times round trips of msgpack payloads published with
``CongestionControl.BLOCK``. Two ways of receiving on the parent side:

* ``channel``: the subscriber's FIFO channel, ``recv()`` in the main thread
  (the least Python between the socket and the clock);
* ``queue``: a callback pushing into a ``queue.Queue`` that the main thread
  pops, which is how the project's agents and coordinator receive
  (``transport.inbox.Inbox``).

The child echoes from its subscriber callback. It is always reaped: asked to
stop over the bus, then SIGTERM, then SIGKILL.

``spin=True`` keeps one core busy with a third process during the
measurement. On an otherwise idle virtual machine every round trip wakes a
halted vCPU, which can triple it; a running swarm keeps the cores busy, so
that is the floor to compare it with.
"""

from __future__ import annotations

import argparse
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgpack
import numpy as np

__all__ = ["percentile", "summarize_us", "payload", "measure", "PAYLOAD_SIZES"]

#: Payload sizes in bytes: about a Targets message of a small team, and a RobotState with a full polygon.
PAYLOAD_SIZES = (200, 10_000)

_ROOT = Path(__file__).resolve().parents[1]  # so the child finds the ``bench`` package


def percentile(samples: Sequence[float] | np.ndarray, q: float) -> float:
    """The q-th percentile (q in [0, 100]) by linear interpolation between order statistics."""
    if len(samples) == 0:
        raise ValueError("percentile of no samples")
    if not 0.0 <= q <= 100.0:
        raise ValueError(f"percentile q must be in [0, 100], got {q}")
    return float(np.percentile(np.asarray(samples, dtype=float), q))


def summarize_us(samples_ns: Sequence[int] | np.ndarray) -> dict[str, float]:
    """Round-trip statistics in microseconds from samples in nanoseconds."""
    us = np.asarray(samples_ns, dtype=float) / 1e3
    return {
        "n": int(len(us)),
        "median_us": percentile(us, 50),
        "p99_us": percentile(us, 99),
        "min_us": float(us.min()),
        "mean_us": float(us.mean()),
    }


def payload(size: int, seq: int) -> bytes:
    """A msgpack map ``{"seq": seq, "pad": b"..."}`` of exactly ``size`` bytes (size >= 32)."""
    head = len(msgpack.packb({"seq": seq, "pad": b""}))
    pad = size - head
    # msgpack bin headers grow by 1 byte past 255 and by 2 more past 65535 bytes.
    pad -= 1 if pad > 255 + 1 else 0
    pad -= 2 if pad > 65535 + 3 else 0
    out = msgpack.packb({"seq": seq, "pad": b"\0" * max(pad, 0)})
    if len(out) != size:
        raise ValueError(f"cannot build a {size}-byte payload (got {len(out)})")
    return out


def _config(listen: list[str], connect: list[str]) -> Any:
    import zenoh

    conf = zenoh.Config()
    for key, value in {
        "mode": "peer",
        "scouting/multicast/enabled": False,
        "listen/endpoints": listen,
        "connect/endpoints": connect,
    }.items():
        conf.insert_json5(key, json.dumps(value))
    return conf


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _echo(connect: str, prefix: str, lifetime: float) -> int:
    """The child: echo every ping as a pong until told to stop (or ``lifetime`` s)."""
    import zenoh

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with zenoh.open(_config(["tcp/127.0.0.1:0"], [connect])) as session:
        pub = session.declare_publisher(f"{prefix}/pong", congestion_control=zenoh.CongestionControl.BLOCK)
        ping = session.declare_subscriber(f"{prefix}/ping", lambda s: pub.put(s.payload))
        halt = session.declare_subscriber(f"{prefix}/stop", lambda s: stop.set())
        token = session.liveliness().declare_token(f"{prefix}/echo")  # after the subscribers: readiness
        stop.wait(lifetime)
        token.undeclare()
        halt.undeclare()
        ping.undeclare()
        pub.undeclare()
    return 0


def _reap(proc: subprocess.Popen[bytes], *, polite: bool = True) -> int | None:
    """Wait for ``proc`` (if ``polite``), then SIGTERM, then SIGKILL its group; its status."""
    steps = ((None, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)) if polite else ((signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0))
    for sig, wait in steps:
        if proc.poll() is not None:
            break
        if sig is not None:
            try:
                os.killpg(proc.pid, sig)
            except (ProcessLookupError, PermissionError):
                pass
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.poll()


def measure(
    *,
    round_trips: int = 2000,
    warmup: int = 200,
    sizes: Sequence[int] = PAYLOAD_SIZES,
    modes: Sequence[str] = ("channel", "queue"),
    spin: bool = False,
    timeout: float = 60.0,
) -> dict[str, Any]:
    """Median and p99 round trip per payload size and receive mode, in microseconds."""
    spinner = None
    if spin:
        spinner = subprocess.Popen(
            [sys.executable, "-c", "while True: pass"], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, start_new_session=True
        )
    try:
        out = _measure(round_trips=round_trips, warmup=warmup, sizes=sizes, modes=modes, timeout=timeout)
    finally:
        if spinner is not None:
            _reap(spinner, polite=False)
    return {**out, "spin": spin}


def _measure(*, round_trips: int, warmup: int, sizes: Sequence[int], modes: Sequence[str], timeout: float) -> dict[str, Any]:
    import zenoh

    port = _free_port()
    hub = f"tcp/127.0.0.1:{port}"
    prefix = f"bench/pingpong/{os.getpid()}-{port}"
    results: list[dict[str, Any]] = []
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(_ROOT), *filter(None, [env.get("PYTHONPATH")])])
    t0 = time.perf_counter()
    with zenoh.open(_config([hub], [])) as session:
        alive = threading.Event()
        watch = session.liveliness().declare_subscriber(f"{prefix}/echo", lambda s: alive.set() if s.kind == zenoh.SampleKind.PUT else None, history=True)
        pub = session.declare_publisher(f"{prefix}/ping", congestion_control=zenoh.CongestionControl.BLOCK)
        child = subprocess.Popen(
            [sys.executable, "-m", "bench.pingpong", "--echo", "--connect", hub, "--prefix", prefix, "--lifetime", str(timeout * 4)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            env=env,
            cwd=_ROOT,
            start_new_session=True,
        )
        try:
            if not alive.wait(timeout):
                raise RuntimeError(f"ping-pong echo child (pid {child.pid}) not seen within {timeout:g} s")
            startup_s = time.perf_counter() - t0
            for mode in modes:
                for size in sizes:
                    msgs = [payload(size, i) for i in range(warmup + round_trips)]
                    rtt = _round_trips(session, pub, f"{prefix}/pong", msgs, mode=mode, timeout=timeout)[warmup:]
                    results.append({"mode": mode, "bytes": size, **summarize_us(rtt)})
            session.put(f"{prefix}/stop", b"")
        finally:
            status = _reap(child)
            err = child.stderr.read().decode(errors="replace") if child.stderr else ""
            if child.stderr:
                child.stderr.close()
            watch.undeclare()
            pub.undeclare()
    if status not in (0, None) or (err.strip() and status != 0):
        raise RuntimeError(f"ping-pong echo child exited with status {status}: {err.strip()[-500:]}")
    return {"round_trips": round_trips, "warmup": warmup, "child_startup_s": startup_s, "results": results}


def _round_trips(session: Any, pub: Any, pong_key: str, msgs: list[bytes], *, mode: str, timeout: float) -> list[int]:
    """One round trip per message, strictly one in flight; returns each in ns."""
    if mode not in ("channel", "queue"):
        raise ValueError(f"unknown receive mode {mode!r} (channel or queue)")
    out: list[int] = []
    if mode == "queue":
        q: queue.Queue[bytes] = queue.Queue()
        sub = session.declare_subscriber(pong_key, lambda s: q.put(s.payload.to_bytes()))

        def poll(wait: float) -> bytes | None:
            try:
                return q.get(timeout=wait)
            except queue.Empty:
                return None

        try:
            _handshake(pub, poll, timeout)
            for m in msgs:
                t0 = time.perf_counter_ns()
                pub.put(m)
                got = q.get(timeout=timeout)
                out.append(time.perf_counter_ns() - t0)
                if got != m:
                    raise RuntimeError("ping-pong: the echo differs from the ping")
        except queue.Empty:
            raise RuntimeError(f"ping-pong: no pong within {timeout:g} s") from None
        finally:
            sub.undeclare()
        return out
    sub = session.declare_subscriber(pong_key)

    def poll_channel(wait: float) -> bytes | None:
        deadline = time.monotonic() + wait
        while True:
            s = sub.try_recv()
            if s is not None:
                return bytes(s.payload.to_bytes())
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.001)

    # recv() cannot time out: a watchdog puts an empty pong locally if the echo goes silent.
    progress = [time.monotonic()]
    done = threading.Event()

    def watchdog() -> None:
        while not done.wait(0.5):
            if time.monotonic() - progress[0] > timeout:
                session.put(pong_key, b"")
                return

    try:
        _handshake(pub, poll_channel, timeout)
        dog = threading.Thread(target=watchdog, daemon=True)
        dog.start()
        for m in msgs:
            t0 = time.perf_counter_ns()
            pub.put(m)
            got = sub.recv().payload.to_bytes()
            out.append(time.perf_counter_ns() - t0)
            progress[0] = time.monotonic()
            if got != m:
                raise RuntimeError(f"ping-pong: no pong within {timeout:g} s" if not got else "ping-pong: the echo differs from the ping")
    finally:
        done.set()
        sub.undeclare()
    return out


def _handshake(pub: Any, poll: Any, timeout: float) -> None:
    """Ping until the echo answers (our pong subscription may still be reaching it), then drain."""
    hello = payload(64, -1)
    deadline = time.monotonic() + timeout
    while poll(0.1) != hello:
        if time.monotonic() > deadline:
            raise RuntimeError(f"ping-pong: the echo did not answer within {timeout:g} s")
        pub.put(hello)
    while poll(0.05) is not None:  # echoes of earlier hellos
        pass


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m bench.pingpong", description=__doc__.splitlines()[0])
    p.add_argument("--echo", action="store_true", help="run as the echo child")
    p.add_argument("--connect", default="")
    p.add_argument("--prefix", default="bench/pingpong")
    p.add_argument("--lifetime", type=float, default=240.0)
    p.add_argument("--round-trips", type=int, default=2000)
    p.add_argument("--spin", action="store_true", help="keep one core busy meanwhile")
    args = p.parse_args(argv)
    if args.echo:
        return _echo(args.connect, args.prefix, args.lifetime)
    print(json.dumps(measure(round_trips=args.round_trips, spin=args.spin), indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
