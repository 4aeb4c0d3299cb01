"""Hosts for multi-host tests: Linux network namespaces on one bridge, made and removed here.

``Hosts(["router", "a", "b", "control"])`` makes a namespace per host, each with
one veth link to a bridge that lives in a namespace of its own (the root
namespace is never touched: no address outside the namespaces made here is
used), with host i at 10.231.0.(i+1)/24. ``prefix(host)`` is the command prefix
that runs a process on that host; ``link(host, up)`` takes its link down or up
(the bridge side, so the host sees its carrier go). ``close()`` kills every
process left in the namespaces, then deletes them.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess

__all__ = ["Hosts", "available", "SUBNET"]

SUBNET = "10.231.0"


def available() -> str | None:
    """Why namespaces cannot be made here, or None if they can."""
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "network namespaces need iproute2 ('ip')"
    return None


def _ip(*args: str) -> None:
    res = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if res.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {res.stderr.strip()}")


class Hosts:
    def __init__(self, names: list[str]) -> None:
        tag = f"sw{os.getpid()}"
        self.net = f"{tag}-net"
        self.ns = {name: f"{tag}-{name}" for name in names}
        self.addr = {name: f"{SUBNET}.{i + 1}" for i, name in enumerate(names)}
        self._port = {name: f"e{i}" for i, name in enumerate(names)}  # bridge side of each link
        try:
            _ip("netns", "add", self.net)
            _ip("-n", self.net, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.net, "link", "set", "br0", "up")
            for i, name in enumerate(names):
                ns = self.ns[name]
                _ip("netns", "add", ns)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", self.net, "link", "add", f"e{i}", "type", "veth", "peer", "name", f"h{i}")
                _ip("-n", self.net, "link", "set", f"h{i}", "netns", ns)
                _ip("-n", self.net, "link", "set", f"e{i}", "master", "br0", "up")
                _ip("-n", ns, "addr", "add", f"{self.addr[name]}/24", "dev", f"h{i}")
                _ip("-n", ns, "link", "set", f"h{i}", "up")
        except BaseException:
            self.close()
            raise

    def prefix(self, host: str) -> list[str]:
        return ["ip", "netns", "exec", self.ns[host]]

    def link(self, host: str, up: bool) -> None:
        _ip("-n", self.net, "link", "set", self._port[host], "up" if up else "down")

    def close(self) -> None:
        for ns in [*self.ns.values(), self.net]:
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True).stdout.split()
            for pid in pids:
                try:
                    os.kill(int(pid), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
