"""How a service process comes to stop: signals, and its supervisor's exit.

SIGTERM/SIGINT/SIGHUP set the service's stop event (a threading.Event its loop polls). A
service started by `dqpid run` (SUPERVISOR_PID_ENV set) also stops when its supervisor is gone,
even one killed by SIGKILL that could not stop its children: it finishes its files as on
SIGTERM instead of running on as an orphan.
"""

from __future__ import annotations

import ctypes
import logging
import os
import signal
import sys
import threading
from types import FrameType

log = logging.getLogger("dqpid.service")

# `dqpid run` puts its pid here in every child's environment.
SUPERVISOR_PID_ENV = "DQPID_SUPERVISOR_PID"
SUPERVISOR_CHECK_S = 0.5  # how often a supervised service looks for its supervisor
PR_SET_PDEATHSIG = 1  # prctl option: the signal to get when the parent exits (linux/prctl.h)
# What the kernel sends when the supervisor exits: not SIGTERM, so the stop handler can say why.
PARENT_DEATH_SIGNAL = signal.SIGHUP


def install_stop_handlers(stop: threading.Event, supervisor: int | None = None) -> None:
    """SIGTERM, SIGINT and SIGHUP set `stop`. When the `supervisor` pid is this process's
    parent, SIGHUP is the kernel's `die_with_parent` signal, and is logged so."""
    from_supervisor = supervisor is not None and os.getppid() == supervisor

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            return  # a repeat: a dying parent signals once per thread it loses
        if signum == PARENT_DEATH_SIGNAL and from_supervisor:
            log.error("the supervisor (pid %d) is gone: stopping", supervisor)
        else:
            log.info("signal %s: stopping", signal.Signals(signum).name)
        # Set it from another thread: this handler runs in the main thread, which may hold the
        # Event's lock right now (inside stop.set(), or inside this handler for an earlier
        # signal); setting it here would then wait for itself for ever.
        threading.Thread(target=stop.set, name="dqpid-stop", daemon=True).start()

    for signum in (signal.SIGTERM, signal.SIGINT, PARENT_DEATH_SIGNAL):
        signal.signal(signum, handler)



def supervisor_pid() -> int | None:
    """The supervisor's pid from the environment (None: not started by `dqpid run`)."""
    text = os.environ.get(SUPERVISOR_PID_ENV, "")
    return int(text) if text.isdigit() and int(text) > 1 else None


def supervisor_gone(pid: int, parent_at_start: int) -> bool:
    """Whether the supervisor `pid` has exited (or this process was re-parented away)."""
    if os.getppid() != parent_at_start:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def die_with_parent(signum: int) -> bool:
    """Have Linux send `signum` to this process once its parent exits (prctl); False where
    that is not available. It is kept across exec and survives a SIGKILLed parent."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def watch_supervisor(stop: threading.Event, pid: int) -> threading.Thread:
    """Set `stop` once the supervisor is gone.

    When the supervisor is this process's parent (as `dqpid run` starts it), the kernel sends
    PARENT_DEATH_SIGNAL the moment it exits (`die_with_parent`); checking the parent right
    after asking closes the window in which it died first (the stop handler then says why the
    service stops). A daemon thread checks every 0.5 s as well (another launcher in between, or no
    prctl).
    """
    parent = os.getppid()
    if parent == pid and die_with_parent(PARENT_DEATH_SIGNAL) and os.getppid() != parent:
        log.error("the supervisor (pid %d) is gone: stopping", pid)
        stop.set()  # gone before the kernel was asked: no signal will come

    def watch() -> None:
        while not stop.wait(SUPERVISOR_CHECK_S):
            if supervisor_gone(pid, parent):
                log.error("the supervisor (pid %d) is gone: stopping", pid)
                stop.set()
                return

    thread = threading.Thread(target=watch, name="dqpid-supervisor-watch", daemon=True)
    thread.start()
    return thread

