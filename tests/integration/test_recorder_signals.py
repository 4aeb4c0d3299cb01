"""Ctrl-C and SIGTERM stop `swarm record` at a safe point: the file it leaves is always whole.

A flood of messages keeps the writer busy inside records when the signals
arrive (twice in quick succession, like an impatient Ctrl-C, or on and on
until the process is gone); the file must then read as complete with every CRC
right, at every one of several moments, and the exit must be a clean one.
"""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import threading
import time

import pytest

from logs.reader import read_recording
from transport import keys
from transport.presence import wait_for_roles
from transport.zenoh_bus import ZenohBus, ZenohOptions

pytestmark = pytest.mark.integration


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.parametrize(
    "sig,delay,keep_on",
    [(signal.SIGINT, 0.0, False), (signal.SIGINT, 0.4, False), (signal.SIGTERM, 0.2, False), (signal.SIGINT, 1.0, False), (signal.SIGTERM, 0.2, True)],
)
def test_an_interrupted_recorder_leaves_a_whole_file(sig, delay, keep_on, tmp_path):
    port = _free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "flood.mcap"
    with ZenohBus(ZenohOptions(listen=[endpoint])) as bus:
        proc = subprocess.Popen(
            [sys.executable, "-m", "swarm", "record", "--out", str(out), "--run-id", "flood", "--connect", endpoint],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
        )
        try:
            wait_for_roles(bus, "flood", ["recorder"], 30.0, who="test")
            stop = threading.Event()

            def flood() -> None:
                payload = bytes(range(256)) * 8  # 2 KiB of raw bytes, recorded as they come
                while not stop.is_set():
                    bus.publish(keys.robot_state("flood", "r1"), payload)

            t = threading.Thread(target=flood, daemon=True)
            t.start()
            time.sleep(0.3 + delay)
            proc.send_signal(sig)
            time.sleep(0.01)
            proc.send_signal(sig)  # a second, impatient one
            # keep_on: a supervisor that signals until the process is gone, so some
            # land while the sealed file's session closes
            deadline = time.monotonic() + 30
            while keep_on and proc.poll() is None and time.monotonic() < deadline:
                proc.send_signal(sig)
                time.sleep(0.005)
            _out, err = proc.communicate(timeout=30)
            stop.set()
            t.join(5)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert proc.returncode in (0, 130), (err, _out)
    assert "Traceback" not in err, err
    rec = read_recording(out)  # raises on any damaged record or CRC
    assert rec.complete, err
    assert len(rec.messages) > 0
