"""The supervisor's bus side: what it takes from the run's messages and tokens.

`BusSide` is a base of `Supervisor` (run.py): draining the lifecycle, status and heartbeat
inboxes into its `Watch`, checking that every service runs this run's scenario, noticing
agents started elsewhere leave and come back, and waiting for the final reports. It starts
and stops no process (that is `ProcessSide`, process_side.py); it only reads the bus and
raises RunFailed.
"""

from __future__ import annotations

import json
import logging
import queue
import time
from pathlib import Path
from typing import Any

from dqpid import __version__, topics
from dqpid.bus import LivelinessWatch, Subscription
from dqpid.schemas.messages import AgentStatus, Heartbeat, Lifecycle
from dqpid.schemas.scenario import Scenario
from dqpid.services.supervisor.failures import RunFailed
from dqpid.services.supervisor.process import Child
from dqpid.services.supervisor.watch import Watch

log = logging.getLogger("dqpid.supervisor")
POLL_S = 0.02
FINAL_REPORT_WAIT_S = 2.0  # for the last services' "stopped" events after their exit
PLANT_GONE_S = 2.0  # an external plant's liveliness token missing this long: it has left


class BusSide:
    """Reads the run's bus into `watch` (the attributes below are set by Supervisor)."""

    scenario: Scenario
    scenario_path: Path
    scenario_sha256: str
    run_id: str
    watch: Watch
    children: list[Child]
    remote_agents: set[str]  # "agent/<id>" of learners started elsewhere
    external_plants: set[str]  # "plant/<id>" of plants that join from elsewhere
    out: Path
    remote_rejoins: dict[str, int]
    _alive: LivelinessWatch | None
    _remote_gone: dict[str, float]
    _heartbeats: Subscription[Heartbeat] | None

    def _drain(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]) -> None:
        # Statuses first: an agent's last status comes before its "done", which it confirms.
        while True:
            try:
                item = status.inbox.get_nowait()
            except queue.Empty:
                break
            self.watch.on_status(item.message, item.key)
        while True:
            try:
                item = lifecycle.inbox.get_nowait()
            except queue.Empty:
                break
            self.watch.on_lifecycle(item.message, item.key)
        if self._heartbeats is not None:
            for item in self._heartbeats.inbox.drain():
                self.watch.on_heartbeat(item.message, item.key)

    def _check_scenarios(self) -> None:
        """Every service must run this run's scenario: one started elsewhere reads its own copy,
        which may differ (an edit on one machine, or options given to `dqpid run` only)."""
        for key, digest in sorted(self.watch.scenario_sha256.items()):
            if digest != self.scenario_sha256:
                raise RunFailed(self._scenario_differs(key, digest))

    def _scenario_differs(self, key: str, digest: str) -> str:
        """The line for a service whose scenario's digest is not this run's: the two digests,
        what to copy, and the versions only where both are DQPID's and they differ (two
        versions may write the same file's complete scenario differently)."""
        version = self.watch.versions.get(key, "")
        # A plant of one's own reports its own program's version, not DQPID's.
        dqpid_version = key not in self.external_plants
        other = (f"; it runs DQPID {version}, this run {__version__}: run one version on every "
                 "machine" if dqpid_version and version and version != __version__ else "")
        return (f"{key} runs another scenario than this run's ({self.scenario_path}): its "
                f"scenario's SHA-256 is {digest[:12]}…, this run's {self.scenario_sha256[:12]}…; "
                f"give it a copy of this run folder's scenario.toml (options given "
                f"to `dqpid run`, such as --steps or --seed, change only this machine's copy)"
                f"{other}")

    def _watch_remote_agents(self) -> None:
        """Say when an agent started elsewhere leaves the run (its liveliness token goes) and
        when it is back: the supervisor cannot restart it, its user can."""
        if not self.remote_agents or self._alive is None:
            return
        alive, now = self._alive.alive(), time.monotonic()
        for key in sorted(self.remote_agents - self.watch.done):
            here = topics.alive(self.run_id, *key.split("/")) in alive
            if not here and key not in self._remote_gone:
                self._remote_gone[key] = now
                log.warning(
                    "%s (started elsewhere) left the run: its liveliness token is gone. Restart "
                    "it on its machine with --resume and the same --checkpoint-dir to continue "
                    "from its newest checkpoint; without a learning step for %g s "
                    "(services.step_timeout_s) the run fails", key,
                    self.scenario.services.step_timeout_s)
            elif here and key in self._remote_gone:
                log.warning("%s is back after %.1f s", key, now - self._remote_gone.pop(key))
                self.remote_rejoins[key] = self.remote_rejoins.get(key, 0) + 1

    def _say_waiting_for_plants(self) -> None:
        """Tell the user which plants and learners the run waits for and how to start them."""
        wait_s = self.scenario.services.startup_timeout_s
        for key in sorted(self.remote_agents):
            agent_id = key.split("/", 1)[1]
            creds = self.out / f"credentials-{agent_id}.json"
            copy, flag = "", ""
            if creds.exists():  # secured: the role's file goes with the command
                copy = f"copy {creds} (and {self.out / 'tls'}/, if any) there, then "
                flag = f" --credentials {creds.name}"
            # --index, not --id: the index picks the plant it drives and its seed stream (the
            # id follows it), so `--id agent1` alone would drive plant0.
            # --checkpoint-dir: what --resume continues from if the agent stops mid-run.
            print(f"waiting up to {wait_s:g} s for {agent_id} to join from its machine: "
                  f"{copy}dqpid service agent --run {self.run_id} --index "
                  f"{agent_id.removeprefix('agent')} --scenario SCENARIO.toml{flag} "
                  f"--checkpoint-dir ckpt", flush=True)
        if self.external_plants:
            ids = ", ".join(k.split("/", 1)[1] for k in sorted(self.external_plants))
            print(f"waiting up to {wait_s:g} s for {ids} to "
                  f"join: python examples/first_order_plant.py --run-dir {self.out} (or a plant "
                  "of your own, docs/plant-protocol.md)", flush=True)

    def _not_ready(self, missing: list[str], timeout: float) -> RunFailed:
        """The one line for a start-up that timed out; a plant that never joined first."""
        absent = [k.split("/", 1)[1] for k in missing if k in self.external_plants]
        if absent:
            return RunFailed(f"no plant joined within {timeout:g} s (services.startup_timeout_s):"
                             f" {', '.join(absent)} never reported ready; start one with "
                             f"`python examples/first_order_plant.py --run-dir {self.out}`")
        remote = [k.split("/", 1)[1] for k in missing if k in self.remote_agents]
        if remote:
            return RunFailed(f"no learner joined within {timeout:g} s "
                             f"(services.startup_timeout_s): {', '.join(remote)} never reported "
                             f"ready; start each on its machine with `dqpid service agent --run "
                             f"{self.run_id} --index I --credentials credentials-agentI.json "
                             f"...` (agentI drives plantI; README: Learners on other "
                             f"machines)")
        return RunFailed(f"services not ready after {timeout} s: {', '.join(missing)}")

    def _check_external_plants(self) -> None:
        """A plant that joined from elsewhere and left (its liveliness token gone) fails the
        run: a physical state cannot be resumed, and nothing here can restart it."""
        if not self.external_plants or self._alive is None:
            return
        alive, now = self._alive.alive(), time.monotonic()
        for key in sorted(self.external_plants):
            why = self.watch.failed.get(key)
            if why is not None:
                raise RunFailed(f"{key} (started elsewhere) failed: {why.splitlines()[0]}")
            if topics.alive(self.run_id, *key.split("/")) in alive:
                self._remote_gone.pop(key, None)
            elif now - self._remote_gone.setdefault(key, now) > PLANT_GONE_S:
                raise RunFailed(f"{key} (started elsewhere) left the run: its liveliness token "
                                "is gone, and a plant is never restarted")

    def _collect_final(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        """Wait briefly for the final report of every service that exited by itself (and of
        every remote agent that finished its steps)."""
        wanted = {c.spec.key for c in self.children if c.last_exit == 0}
        wanted |= self.remote_agents & self.watch.done
        wanted |= self.external_plants
        deadline = time.monotonic() + FINAL_REPORT_WAIT_S
        while True:
            self._drain(lifecycle, status)
            if wanted <= set(self.watch.stopped_detail) or time.monotonic() >= deadline:
                return
            time.sleep(POLL_S)

    def final_reports(self) -> dict[str, dict[str, Any]]:
        """Each service's last lifecycle report (exit code, rejects by reason, counters), by
        id; remote agents' too, as far as they arrived."""
        reports: dict[str, dict[str, Any]] = {}
        keys = ([c.spec.key for c in self.children] + sorted(self.remote_agents)
                + sorted(self.external_plants))
        for key in keys:
            detail = self.watch.stopped_detail.get(key, "")
            try:
                stats = json.loads(detail) if detail.startswith("{") else {}
            except json.JSONDecodeError:
                stats = {}
            reports[key.split("/", 1)[1]] = stats if isinstance(stats, dict) else {}
        return reports
