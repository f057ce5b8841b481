"""Child processes of a run: start, watch, restart, stop (SIGTERM, then SIGKILL).

Children are started with `subprocess.Popen` (fork + exec of a fresh interpreter), so no Zenoh
state is ever inherited by a child. Each child's output goes to `<out>/logs/<kind>-<id>.log`
(appended over restarts). Every child runs in its own session (process group), so a Ctrl-C in
the terminal reaches only the supervisor, which stops the children in order.

Bookkeeping invariants: `pids` lists every process started for this service, oldest first;
`exit_codes` holds one entry per process that has ended, in the same order (`reap` records an
exit at most once, whoever notices it first: the watch loop or the stop sequence).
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

from dqpid.services.shutdown import SUPERVISOR_PID_ENV
from dqpid.services.supervisor.credentials import SUPERVISOR_ONLY_ENV
from dqpid.services.supervisor.plan import ServiceSpec

log = logging.getLogger("dqpid.supervisor")
KILL_WAIT_S = 10.0  # how long a SIGKILLed child may take to be reaped


def signal_name(signum: int) -> str:
    """'SIGKILL', or 'signal 77' for a number Python has no name for."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def describe_exit(code: int | None) -> str:
    """'exited with code 1', 'was killed by SIGKILL', 'is still running'."""
    if code is None:
        return "is still running"
    if code < 0:
        return f"was killed by {signal_name(-code)}"
    return f"exited with code {code}"


def child_env(extra: dict[str, str] | None = None) -> dict[str, str]:
    """A child's environment: this one, plus the supervisor's pid (so the child stops on its
    own if the supervisor dies, see runtime), minus the supervisor's own Zenoh credentials,
    plus `extra` (its own role and the run's token; an empty value removes the variable)."""
    env = {k: v for k, v in os.environ.items() if k not in SUPERVISOR_ONLY_ENV}
    env.update({"PYTHONUNBUFFERED": "1", SUPERVISOR_PID_ENV: str(os.getpid())})
    for k, v in (extra or {}).items():
        if v:
            env[k] = v
        else:
            env.pop(k, None)
    return env


@dataclass
class Child:
    spec: ServiceSpec
    log_dir: Path
    env: dict[str, str] = field(default_factory=dict)  # added to child_env (secrets: not argv)
    proc: subprocess.Popen[bytes] | None = None
    restarts: int = 0
    pids: list[int] = field(default_factory=list)
    started_at: float = 0.0  # monotonic time of the current process's start
    exit_codes: list[int] = field(default_factory=list)
    stopping: bool = False
    _reaped: bool = True  # the current process's exit is recorded (True: there is none)
    _log: IO[bytes] | None = None

    @property
    def log_path(self) -> Path:
        return self.log_dir / f"{self.spec.name}-{self.spec.id}.log"

    def start(self, restart: bool = False) -> None:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        if self._log is None:
            self._log = open(self.log_path, "ab")  # noqa: SIM115 - closed in close_log()
        argv = self.spec.restart_argv if restart else self.spec.argv
        self.proc = subprocess.Popen(
            list(argv),
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=child_env(self.env),
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        self.pids.append(self.proc.pid)
        self.started_at = time.monotonic()
        self._reaped = False
        if restart:
            self.restarts += 1
        log.info("started %s (pid %d)%s", self.spec.key, self.proc.pid,
                 " [restart]" if restart else "")

    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def poll(self) -> int | None:
        """Exit code if the current process has ended, else None."""
        return None if self.proc is None else self.proc.poll()

    def reap(self) -> int | None:
        """Record the current process's exit code once; the code (None if still running)."""
        code = self.poll()
        if code is None and self._reaped and self.proc is not None and self.exit_codes:
            return self.exit_codes[-1]  # outlived SIGKILL, recorded as killed
        if code is not None and not self._reaped:
            self.exit_codes.append(code)
            self._reaped = True
        return code

    @property
    def last_exit(self) -> int | None:
        return self.exit_codes[-1] if self.exit_codes else None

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
        if grace_s > 0 and proc.poll() is None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(timeout=grace_s)
        self._sigterm_then_kill(proc, timeout_s, max(timeout_s, KILL_WAIT_S))
        code = self.reap()
        self.close_log()
        return code

    def kill_hung(self, grace_s: float) -> int:
        """End a process whose loop is stuck: SIGTERM, `grace_s` to exit, then SIGKILL.

        Unlike `terminate` it leaves the child restartable (the log stays open). The exit code
        (negative: the signal that ended it).
        """
        proc = self.proc
        assert proc is not None
        self._sigterm_then_kill(proc, grace_s, KILL_WAIT_S)
        code = self.reap()
        assert code is not None  # reaped, or recorded as killed
        return code

    def _sigterm_then_kill(self, proc: subprocess.Popen[bytes], term_wait_s: float,
                           kill_wait_s: float) -> None:
        """SIGTERM; after `term_wait_s` SIGKILL; then wait at most `kill_wait_s` more.

        A process that outlives even that (uninterruptible sleep) is recorded as killed by
        SIGKILL, so that `exit_codes` keeps one entry per process that `pids` lists.
        """
        if proc.poll() is not None:
            return
        proc.send_signal(signal.SIGTERM)
        # A stopped process (SIGSTOP, or a debugger) would see the SIGTERM only when continued:
        # continue it, so it can stop cleanly (a logger then finishes its recording).
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGCONT)
        sent = time.monotonic()
        try:
            proc.wait(timeout=term_wait_s)
            log.info("%s exited %.2f s after SIGTERM", self.spec.key, time.monotonic() - sent)
            return
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop in %.1f s: SIGKILL", self.spec.key, term_wait_s)
        proc.kill()
        try:
            proc.wait(timeout=kill_wait_s)
        except subprocess.TimeoutExpired:  # e.g. in uninterruptible sleep
            log.error("%s (pid %d) survives SIGKILL after %.0f s; counted as killed",
                      self.spec.key, proc.pid, kill_wait_s)
            if not self._reaped:
                self.exit_codes.append(-signal.SIGKILL)
                self._reaped = True

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def tail(self, lines: int = 5) -> str:
        try:
            text = self.log_path.read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])
