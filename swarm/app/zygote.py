"""The spawner's side of :mod:`swarm.app.spawner`: ``python -m swarm.app.zygote``.

It imports what a robot runs, once, then forks a robot per request line on stdin
(see that module for the protocol and why).
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
import traceback
from typing import Any

__all__: list[str] = []


def _robot(request: dict[str, Any], launcher: int) -> None:
    """In the grandchild: become the robot. Never returns."""
    code = 1
    try:
        os.setsid()
        fd = os.open(request["log"], os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.close(null)
        os.environ.clear()
        os.environ.update(request["env"])
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # line-buffered, as PYTHONUNBUFFERED gives a fresh one
        sys.stderr = open(2, "w", buffering=1, closefd=False)
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGPIPE):
            signal.signal(sig, signal.default_int_handler if sig == signal.SIGINT else signal.SIG_DFL)
        # Adopted by the launcher once the middle process has exited (at once): only then
        # are the parent-death signal and the parent watch about the right process.
        deadline = time.monotonic() + 10.0
        while os.getppid() != launcher and time.monotonic() < deadline:
            time.sleep(0.001)
        _name(f"robot {_robot_id(request['argv'])}")
        from swarm.app.cli import main

        sys.argv = ["swarm", *request["argv"]]
        code = main(list(request["argv"]))
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except KeyboardInterrupt:
        code = 130
    except BaseException:
        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _robot_id(argv: list[str]) -> str:
    return argv[argv.index("--id") + 1] if "--id" in argv[:-1] else "?"


def _name(name: str) -> None:
    """The name ``ps -o comm`` and ``top`` show (the command line stays the spawner's)."""
    try:
        with open("/proc/self/comm", "w") as f:
            f.write(name[:15])
    except OSError:
        pass


def _serve() -> int:
    launcher = os.getppid()
    # What every robot imports, once, here: forked children share these pages. Building
    # the CLI's parser loads the optimizer plug-ins (their names are in its help); the
    # rest is what `swarm robot` imports as it starts.
    import robot_agent  # noqa: F401
    import swarm.app.launcher  # noqa: F401
    import swarm.app.launcher_cli  # noqa: F401
    import swarm.app.sim  # noqa: F401
    import transport.zenoh_bus  # noqa: F401
    from swarm.app.cli import build_parser

    build_parser()

    out = sys.stdout.buffer
    for line in sys.stdin.buffer:
        try:
            request = json.loads(line)
            r, w = os.pipe()
            middle = os.fork()
            if middle == 0:
                os.close(r)
                robot = os.fork()
                if robot == 0:
                    os.close(w)
                    _robot(request, launcher)
                os.write(w, f"{robot}\n".encode())
                os._exit(0)
            os.close(w)
            os.waitpid(middle, 0)
            with os.fdopen(r) as f:
                reply: dict[str, Any] = {"pid": int(f.read().strip())}
        except Exception as exc:
            reply = {"error": f"{type(exc).__name__}: {exc}"}
        out.write((json.dumps(reply) + "\n").encode())
        out.flush()
    return 0


if __name__ == "__main__":
    sys.exit(_serve())
