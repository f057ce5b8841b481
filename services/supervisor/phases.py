"""The phases of a run the supervisor waits through: start-up, the run, and the settling after it.

`RunPhases` is the base of `Supervisor` (run.py). Each phase polls the bus side (bus_side.py:
lifecycles, statuses, liveliness) and the process side (process_side.py: exits, hangs,
restarts) every POLL_S until its condition holds, and fails the run with ONE line (RunFailed)
when a service exits during start-up, start-up times out, or no learning step comes for
`step_timeout_s`. A stop signal ends any phase with RunInterrupted.
"""

from __future__ import annotations

import signal
import threading
import time

from dqpid import topics
from dqpid.bus import LivelinessWatch, Subscription
from dqpid.schemas.messages import AgentStatus, Lifecycle
from dqpid.services.supervisor.bus_side import POLL_S, BusSide
from dqpid.services.supervisor.failures import RunFailed, RunInterrupted, first_line
from dqpid.services.supervisor.process import describe_exit
from dqpid.services.supervisor.process_side import ProcessSide
from dqpid.services.supervisor.progress import ProgressLine


class RunPhases(BusSide, ProcessSide):
    """Waits through the run's phases (the attributes below are set by Supervisor)."""

    stop: threading.Event  # set by a stop signal
    signum: int | None  # the signal that set `stop`
    progress: ProgressLine

    def _interrupted(self, when: str | None = None) -> RunInterrupted:
        """The stop by signal; `when` None: while the run ran (at the step reached)."""
        signum = self.signum or signal.SIGTERM
        at = f"at step {self.steps_done()}/{self.scenario.steps}" if when is None else when
        return RunInterrupted(f"stopped by {signal.Signals(signum).name} {at}", signum,
                              at_step=when is None)

    def steps_done(self) -> int:
        """The slowest agent's newest reported step: how far the run got."""
        return min((st.step for st in self.watch.last_status.values()), default=0)

    def _wait_ready(
        self,
        lifecycle: Subscription[Lifecycle],
        status: Subscription[AgentStatus],
        alive: LivelinessWatch,
        only: set[str] | None = None,
    ) -> None:
        """Until every service (or those of `only`) is alive and ready; RunFailed if one
        exits or the start-up times out."""
        keys = only if only is not None else (
            {c.spec.key for c in self.children} | self.remote_agents | self.external_plants)
        wanted_alive = {topics.alive(self.run_id, *k.split("/")) for k in keys}
        timeout = self.scenario.services.startup_timeout_s
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self.stop.is_set():
            self._drain(lifecycle, status)
            for c in self.children:
                code = c.reap()
                if code is not None:
                    why = first_line(self.watch.failed.get(c.spec.key, ""))
                    raise RunFailed(f"{c.spec.key} (pid {c.pid}) {describe_exit(code)} during "
                                    f"start-up{': ' + why if why else ''}", c.tail())
            self._check_scenarios()
            if wanted_alive <= alive.alive() and keys <= self.watch.ready:
                return
            time.sleep(POLL_S)
        if self.stop.is_set():
            raise self._interrupted("during start-up")
        raise self._not_ready(sorted(keys - self.watch.ready), timeout)

    def _monitor(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        agents = {c.spec.key for c in self.children if c.spec.name == "agent"}
        agents |= self.remote_agents
        timeout = self.scenario.services.step_timeout_s
        while not self.stop.is_set():
            self._drain(lifecycle, status)
            if agents <= self.watch.done:
                return
            self._check_scenarios()  # a service restarted elsewhere may read another copy
            self._watch_remote_agents()
            self._check_external_plants()
            self._check_children()
            self._check_hangs()
            # Those checks may have waited seconds for a process to stop: take what came
            # meanwhile before judging or showing progress.
            self._drain(lifecycle, status)
            if time.monotonic() - self.watch.last_progress > timeout:
                steps = {k: v.step for k, v in sorted(self.watch.last_status.items())}
                gone = "".join(f"; {k} (started elsewhere) left {time.monotonic() - t:.0f} s "
                               f"ago and did not come back"
                               for k, t in sorted(self._remote_gone.items()))
                raise RunFailed(f"no learning step for {timeout} s (last steps: {steps}){gone}")
            self.progress.update(self.watch.last_status, self._restarts())
            time.sleep(POLL_S)
        raise self._interrupted()

    def _settle(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        """After completion: let restarted services come back up before everything stops."""
        keys = {c.spec.key for c in self.children}
        deadline = time.monotonic() + self.scenario.services.startup_timeout_s
        while not keys <= self.watch.ready and time.monotonic() < deadline:
            if self.stop.is_set():
                return
            self._drain(lifecycle, status)
            self._check_children()
            self._check_hangs()
            time.sleep(POLL_S)

