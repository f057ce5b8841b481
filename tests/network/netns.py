"""Test hosts: Linux network namespaces on one virtual switch, built and torn down by a test.

`HostNet` creates a switch namespace holding a bridge and, per host, a namespace whose veth
interface (198.18.1.<n>/24, from the 198.18.0.0/15 benchmarking block) is plugged into that
bridge. Nothing is configured in the root namespace: the hosts reach only each other and
their own loopback, never the machine's real network. `cut(host)` / `heal(host)` take the
host's switch port down and up (a cable pulled far away: the host's own interface stays up,
its packets are simply lost, so TCP sees silence, not an error).

Processes run inside a host with `ip netns exec NS ...`; `HostNet.close()` kills every
process it started (by pid) and deletes the namespaces, which also removes their veths.
Names carry the test process id so parallel runs never collide.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

SUBNET = "198.18.1"  # 198.18.0.0/15 (RFC 2544): never routed to the real network
_NETS = itertools.count()


class NetnsUnavailable(RuntimeError):
    """Namespaces cannot be made here (not root, no `ip`, no CAP_NET_ADMIN)."""


def ip(*args: str) -> str:
    """Run `ip ARGS` and return its output; NetnsUnavailable with its message on failure."""
    exe = shutil.which("ip")
    if exe is None:
        raise NetnsUnavailable("`ip` (iproute2) is not installed")
    done = subprocess.run([exe, *args], capture_output=True, text=True, timeout=20, check=False)
    if done.returncode != 0:
        raise NetnsUnavailable(f"`ip {' '.join(args)}` failed: {done.stderr.strip()}")
    return done.stdout


def _pids_in(ns: str) -> list[int]:
    done = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True,
                          timeout=20, check=False)
    return [int(t) for t in done.stdout.split() if t.isdigit()]


@dataclass
class Host:
    name: str  # short name used by the test ("a", "b", ...)
    ns: str  # namespace name
    addr: str  # IPv4 address on the host's veth
    veth: str  # the host's interface
    port: str  # its switch-side peer (cut/heal acts on it)

    def endpoint(self, port: int) -> str:
        return f"tcp/{self.addr}:{port}"


@dataclass
class HostProcess:
    host: Host
    label: str
    popen: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def alive(self) -> bool:
        return self.popen.poll() is None

    def wait(self, timeout_s: float) -> int | None:
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def signal(self, sig: signal.Signals) -> None:
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)


@dataclass
class HostNet:
    """A switch and hosts on it; use as a context manager (or call close() in a finally)."""

    tag: str = field(default_factory=lambda: f"dq{os.getpid() % 100000}n{next(_NETS)}")
    hosts: dict[str, Host] = field(default_factory=dict)
    procs: list[HostProcess] = field(default_factory=list)
    _namespaces: list[str] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.switch = f"{self.tag}sw"
        try:
            self._add_ns(self.switch)
            ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            ip("-n", self.switch, "link", "set", "br0", "up")
        except NetnsUnavailable:
            self.close()
            raise

    def _add_ns(self, ns: str) -> None:
        ip("netns", "add", ns)
        self._namespaces.append(ns)
        ip("-n", ns, "link", "set", "lo", "up")

    def add_host(self, name: str) -> Host:
        n = len(self.hosts) + 1
        ns = f"{self.tag}{name}"
        host = Host(name, ns, f"{SUBNET}.{n}", veth=ns, port=f"{ns}s")
        self._add_ns(host.ns)
        ip("link", "add", host.veth, "netns", host.ns, "type", "veth",
           "peer", "name", host.port, "netns", self.switch)
        ip("-n", self.switch, "link", "set", host.port, "master", "br0")
        ip("-n", self.switch, "link", "set", host.port, "up")
        ip("-n", host.ns, "addr", "add", f"{host.addr}/24", "dev", host.veth)
        ip("-n", host.ns, "link", "set", host.veth, "up")
        self.hosts[name] = host
        return host

    def cut(self, name: str) -> None:
        ip("-n", self.switch, "link", "set", self.hosts[name].port, "down")

    def heal(self, name: str) -> None:
        ip("-n", self.switch, "link", "set", self.hosts[name].port, "up")

    def spawn(self, name: str, label: str, argv: Sequence[str], log_dir: Path,
              env: dict[str, str] | None = None) -> HostProcess:
        """Start `argv` inside host `name`; stdout and stderr go to log_dir/<label>.log."""
        host = self.hosts[name]
        log_dir.mkdir(parents=True, exist_ok=True)
        log_path = log_dir / f"{label}.log"
        with open(log_path, "wb") as out:
            popen = subprocess.Popen(
                [shutil.which("ip") or "ip", "netns", "exec", host.ns, *argv],
                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                env={**os.environ, "PYTHONUNBUFFERED": "1", **(env or {})},
            )
        proc = HostProcess(host, label, popen, log_path)
        self.procs.append(proc)
        return proc

    def close(self) -> None:
        """Stop what was started here (SIGTERM, then SIGKILL), then delete the namespaces."""
        for proc in self.procs:
            proc.signal(signal.SIGTERM)
        deadline = time.monotonic() + 10.0
        for proc in self.procs:
            if proc.wait(max(0.1, deadline - time.monotonic())) is None:
                proc.signal(signal.SIGKILL)
                proc.wait(5.0)
        for ns in self._namespaces:  # what those started (a supervisor's children), by pid
            for pid in _pids_in(ns):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        for ns in reversed(self._namespaces):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=20,
                           check=False)
        self._namespaces.clear()

    def link_bytes(self, name: str) -> tuple[int, int]:
        """(received, sent) bytes on a host's interface so far."""
        stats = json.loads(ip("-n", self.hosts[name].ns, "-j", "-s", "link", "show",
                              "dev", self.hosts[name].veth))[0]["stats64"]
        return int(stats["rx"]["bytes"]), int(stats["tx"]["bytes"])

    def __enter__(self) -> HostNet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
