"""Helper processes of the bench: start, wait for readiness, stop; peak memory from /proc.

Helpers run as `python -m <module>` children (fork + exec, nothing inherited or pickled), their
output in a log file under the bench's work directory. Peak memory is the kernel's VmHWM (the
resident-set high-water mark) of a live process; a sampler thread reads it for every service
child while a run is on, since a process that has exited no longer has it.
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import IO

from dqpid.bus import Subscription
from dqpid.errors import DQPIDError
from dqpid.schemas.messages import Lifecycle

PROC = Path("/proc")


class BenchError(DQPIDError):
    """A measurement could not be taken; the message says which and why."""


def spawn(module: str, args: Sequence[str], log_path: Path,
          stdout: int | IO[bytes] | None = None) -> subprocess.Popen[bytes]:
    """Start `python -m module args...`; stderr (and stdout unless given) go to `log_path`."""
    log_path.parent.mkdir(parents=True, exist_ok=True)
    with open(log_path, "ab") as log:
        return subprocess.Popen(
            [sys.executable, "-m", module, *args], stdout=stdout if stdout is not None else log,
            stderr=log, stdin=subprocess.DEVNULL, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )


def stop(proc: subprocess.Popen[bytes], timeout_s: float = 10.0) -> int:
    """SIGTERM, wait, then SIGKILL; the exit code."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=timeout_s)
    return int(proc.returncode)


def log_tail(path: Path, lines: int = 8) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return ""


def wait_lifecycle(life: Subscription[Lifecycle], service: str, state: str,
                   proc: subprocess.Popen[bytes], log_path: Path,
                   timeout_s: float = 60.0) -> Lifecycle:
    """The first Lifecycle `state` of `service`; BenchError if the process dies or time runs out."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            ev = life.inbox.get(timeout=0.05).message
        except queue.Empty:
            if proc.poll() is not None and state != "stopped":
                raise BenchError(f"{service} exited with code {proc.returncode} before "
                                 f"{state!r}:\n{log_tail(log_path)}") from None
            continue
        if ev.service == service and ev.state == state:
            return ev
        if ev.service == service and ev.state == "failed":
            raise BenchError(f"{service} failed: {ev.detail}\n{log_tail(log_path)}")
    raise BenchError(f"{service} did not report {state!r} within {timeout_s} s:\n"
                     f"{log_tail(log_path)}")


# --- /proc ------------------------------------------------------------------------------------
def peak_rss_mb(pid: int) -> float | None:
    """VmHWM of a live process in MiB (None: gone, a zombie, or not readable)."""
    try:
        text = (PROC / str(pid) / "status").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0  # the kernel reports kB
    return None


def main_thread_cpu_ns(pid: int) -> int | None:
    """CPU time of a live process's main thread in ns (/proc/<pid>/schedstat, exact)."""
    try:
        return int((PROC / str(pid) / "schedstat").read_text().split()[0])
    except (OSError, IndexError, ValueError):
        return None


def children_of(pid: int) -> list[int]:
    """Pids whose parent is `pid` (one scan of /proc)."""
    found = []
    for entry in PROC.iterdir():
        if not entry.name.isdigit():
            continue
        with contextlib.suppress(OSError, IndexError, ValueError):
            if int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry.name))
    return found


def service_name(pid: int) -> str | None:
    """`kind` of a `python -m dqpid.services.<kind>` process, else None."""
    try:
        argv = (PROC / str(pid) / "cmdline").read_bytes().split(b"\0")
    except OSError:
        return None
    for i, arg in enumerate(argv[:-1]):
        if arg == b"-m" and argv[i + 1].startswith(b"dqpid.services."):
            return argv[i + 1].decode().removeprefix("dqpid.services.")
    return None


class PeakRssSampler:
    """Samples VmHWM of a run's service processes until stopped (a context manager).

    The processes are named by kind from the supervisor's `pids.json` (read every sample, so
    a restarted service is followed at once); without that file, from this process's children
    (the supervisor runs in this process) and their `-m dqpid.services.<kind>` argument. The
    peak of a kind is the largest VmHWM read from any of its processes; the last `interval_s`
    of a process's life can be missed.
    """

    def __init__(self, pids_file: Path | None = None, interval_s: float = 0.05,
                 rescan_s: float = 0.25) -> None:
        self.pids_file = pids_file
        self.interval_s = interval_s
        self.rescan_s = rescan_s
        self.peaks: dict[str, float] = {}
        self._known: dict[int, str] = {}
        self._next_scan = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bench-rss", daemon=True)

    def _from_pids_file(self) -> bool:
        if self.pids_file is None:
            return False
        try:
            record = json.loads(self.pids_file.read_text())
        except (OSError, ValueError):
            return False
        for entry in record.get("services", {}).values():
            for pid in entry.get("pids", []):
                self._known[int(pid)] = str(entry.get("kind", "?"))
        return True

    def _discover(self) -> None:
        if self._from_pids_file() or time.monotonic() < self._next_scan:
            return
        self._next_scan = time.monotonic() + self.rescan_s
        for pid in children_of(os.getpid()):
            if pid not in self._known and (name := service_name(pid)) is not None:
                self._known[pid] = name

    def _sample(self) -> None:
        for pid, name in list(self._known.items()):
            mb = peak_rss_mb(pid)
            if mb is not None:
                self.peaks[name] = max(mb, self.peaks.get(name, 0.0))

    def _run(self) -> None:
        while not self._stop.is_set():
            self._discover()
            self._sample()
            self._stop.wait(self.interval_s)

    def __enter__(self) -> PeakRssSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()
