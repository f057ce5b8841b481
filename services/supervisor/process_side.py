"""The supervisor's process side: its children's exits, hangs, restarts and stop.

`ProcessSide` is a base of `Supervisor` (run.py); DIR/pids.json follows every start.

Invariants:
- A crashed agent, replay or logger is restarted (policy `restart = "on-failure"`, at most
  `max_restarts` times each; agents with --resume); a plant is never restarted (a physical
  state cannot be resumed), so its exit fails the run.
- A child whose heartbeats stop while its process runs (its loop is stuck; its Zenoh threads
  may still keep its liveliness token) is hung after `hang_timeout_s`: it is killed (SIGTERM
  and SIGCONT, SIGKILL after its kind's `sigterm_grace_s`) and then treated as a crash
  (restarted per policy; a hung plant fails the run). Only a child heard beating since its
  start is judged, so a service that sends no heartbeats is never killed.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from dqpid.schemas.scenario import Scenario
from dqpid.service_kinds import BY_NAME, CONSUMERS, RESTARTABLE
from dqpid.services.runtime import MISMATCH_EXIT
from dqpid.services.supervisor.failures import RunFailed, first_line, logged_error
from dqpid.services.supervisor.pids import pids_record, write_pids
from dqpid.services.supervisor.plan import RunPlan
from dqpid.services.supervisor.process import Child, describe_exit
from dqpid.services.supervisor.watch import Watch

log = logging.getLogger("dqpid.supervisor")


class ProcessSide:
    """Keeps `children` running (the attributes below are set by Supervisor)."""

    scenario: Scenario
    out: Path
    run_id: str
    plan: RunPlan
    watch: Watch
    children: list[Child]
    hung: dict[str, int]  # key -> how often it was killed as hung

    def write_pids(self, state: str) -> None:
        write_pids(self.out, pids_record(self.run_id, self.plan.hub, self.children, state))

    def _check_children(self) -> None:
        for c in self.children:
            if c.stopping or c.proc is None:
                continue
            code = c.reap()
            if code is None:
                continue
            if c.spec.name == "agent" and c.spec.key in self.watch.done and code == 0:
                continue
            self._on_exit(c, code)

    def _silent_since(self, c: Child) -> float | None:
        """When `c`'s current process last beat (None: it never did, or it is not judged)."""
        heard = self.watch.last_beat.get(c.spec.key)
        if (heard is None or c.stopping or c.proc is None or c.spec.key in self.watch.done
                or heard[0] < c.started_at or heard[1] not in (0, c.pid)):
            return None
        return heard[0]

    def _longest_silent(self) -> tuple[Child, str] | None:
        """The child to kill of those silent past services.hang_timeout_s, and how long (text).

        A stuck consumer holds up its producers' BLOCK puts, so they go silent too, after it:
        the consumers others' puts wait on (logger, replay) go first, then the one silent the
        longest. Beats come once a second, so "longest" alone could pick a producer whose last
        beat happened to fall before the stuck consumer's.
        """
        timeout = self.scenario.services.hang_timeout_s
        if timeout <= 0:
            return None
        now = time.monotonic()
        silent = [(since, c) for c in self.children
                  if (since := self._silent_since(c)) is not None and now - since > timeout]
        if not silent:
            return None
        since, c = min(silent, key=lambda sc: (sc[1].spec.name not in CONSUMERS, sc[0]))
        return c, f"hung: no heartbeat for {now - since:.1f} s (services.hang_timeout_s = " \
                  f"{timeout:g})"

    def _check_hangs(self) -> None:
        """Kill the silent child `_longest_silent` picks, then handle it as an exit.

        One per pass: once the cause is gone the others get a fresh window to beat again
        before they are judged.
        """
        found = self._longest_silent()
        if found is None:
            return
        c, why = found
        if c.poll() is not None:
            return  # it exited by itself: _check_children handles that
        key = c.spec.key
        log.error("%s (pid %d) %s; killing it", key, c.pid, why)
        self.hung[key] = self.hung.get(key, 0) + 1
        grace = BY_NAME[c.spec.name].sigterm_grace_s
        code = c.kill_hung(min(self.scenario.services.stop_timeout_s, grace))
        self.watch.last_beat.pop(key, None)
        after = time.monotonic()
        for other, (_, pid) in self.watch.last_beat.items():
            self.watch.last_beat[other] = (after, pid)
        self._on_exit(c, code, why, stopped_here=True)

    def _on_exit(self, c: Child, code: int, why: str = "", stopped_here: bool = False) -> None:
        """Restart a crashed service per policy, or fail the run with one clear line;
        `stopped_here`: the supervisor ended it (hung), so an exit by itself came from its
        SIGTERM."""
        policy, key = self.scenario.services, c.spec.key
        why = why or first_line(self.watch.failed.get(key, ""))
        if code == MISMATCH_EXIT and not stopped_here:  # a restart would meet the same parts
            # Its "failed" event may still be on the way: its log has the same line.
            why = why or logged_error(c.tail())
            raise RunFailed(f"{key} stopped the run: {why or 'its parts do not fit'}", c.tail())
        # Code 0 from a service that should still run: it stopped on a SIGTERM (from someone
        # else) or by itself; either way too early.
        if stopped_here and code >= 0:
            how = "was stopped by SIGTERM"
        else:
            how = describe_exit(code) + (" before the run ended" if code == 0 else "")
        what = f"{key} (pid {c.pid}) {how}{': ' + why if why else ''}"
        if c.spec.name not in RESTARTABLE:
            raise RunFailed(f"{what}; a {c.spec.name} is never restarted (a physical state "
                            "cannot be resumed), so the run stopped", c.tail())
        if policy.restart != "on-failure":
            raise RunFailed(f"{what}; not restarted (services.restart = {policy.restart!r})",
                            c.tail())
        if c.restarts >= policy.max_restarts:
            raise RunFailed(f"{what}; not restarted again after {c.restarts} restarts "
                            f"(services.max_restarts = {policy.max_restarts})", c.tail())
        self.watch.ready.discard(key)
        self.watch.failed.pop(key, None)
        c.start(restart=True)
        log.warning("%s; restarting it (%d/%d)%s", what, c.restarts, policy.max_restarts,
                    " with --resume (from its newest checkpoint, if it has one)"
                    if c.spec.name == "agent" else "")
        self.write_pids("running")
        self.watch.last_progress = time.monotonic()

    def _restarts(self) -> dict[str, int]:
        return {c.spec.id: c.restarts for c in self.children}

    def _stop_all(self) -> None:
        timeout = self.scenario.services.stop_timeout_s
        for c in reversed(self.children):
            grace = 2.0 if c.spec.name in ("agent", "plant") else 0.0  # they stop on "stop"
            code = c.terminate(timeout, grace_s=grace)
            log.info("stopped %s: exit code %s", c.spec.key, code)

