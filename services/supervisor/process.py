"""Child processes of a run: start, watch, restart, stop (SIGTERM, then SIGKILL).

Children are started with `subprocess.Popen` (fork + exec of a fresh interpreter), so no Zenoh
state is ever inherited by a child. Each child's output goes to `<out>/logs/<kind>-<id>.log`.
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from dqpid.services.supervisor.plan import ServiceSpec

log = logging.getLogger("dqpid.supervisor")


@dataclass
class Child:
    spec: ServiceSpec
    log_dir: Path
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    exit_codes: list[int] = field(default_factory=list)
    stopping: bool = False
    _log: IO[bytes] | None = None

    def start(self, restart: bool = False) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self._log is None:
            self._log = open(self.log_dir / f"{self.spec.name}-{self.spec.id}.log", "ab")  # noqa: SIM115
        argv = self.spec.restart_argv if restart else self.spec.argv
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(
            list(argv),
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        log.info(
            "started %s (pid %d)%s", self.spec.key, self.proc.pid, " [restart]" if restart else ""
        )

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def poll(self) -> int | None:
        """Exit code if the process has ended since it was started, else None."""
        return None if self.proc is None else self.proc.poll()

    def terminate(self, timeout_s: float, grace_s: float = 0.0) -> int | None:
        """Wait `grace_s` for a voluntary exit, then SIGTERM, wait, then SIGKILL.

        Returns the exit code (negative: killed by that signal). The grace period matters for
        services that stop on the run's stop command: a SIGTERM that lands while the
        interpreter is already shutting down would kill it with the default action.
        """
        self.stopping = True
        proc = self.proc
        if proc is None:
            return None
        if grace_s > 0:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=grace_s)
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                log.warning("%s did not stop in %.1f s: SIGKILL", self.spec.key, timeout_s)
                proc.kill()
                proc.wait(timeout=timeout_s)
        code = proc.returncode
        self.exit_codes.append(code)
        self.close_log()
        return code

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def tail(self, lines: int = 5) -> str:
        path = self.log_dir / f"{self.spec.name}-{self.spec.id}.log"
        try:
            text = path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


def wait_all_exited(children: list[Child], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    for c in children:
        if c.proc is not None and c.proc.poll() is None:
            try:
                c.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.proc.kill()
