"""`dqpid run --prepare` and `dqpid run --external`: a run whose services someone else starts.

docker compose (or an operator, on one machine or several) starts the services with the
commands `plan.build_plan` gives for a fixed run id, every one reading DIR/scenario.toml:

1. `prepare` (prepare.py) writes DIR/scenario.toml (the effective scenario, overrides
   applied), first moving an earlier run's files in DIR (recording, summary, replay segments,
   checkpoints, logs) to DIR/previous-<wall ns>/, so the new run's services start from nothing.
2. `ExternalSupervisor` does what `Supervisor` does without processes of its own: it waits
   until every service the scenario names (logger0, replay0, plant<i>, agent<i>) is alive and
   ready, publishes RunMetadata and "start", watches progress, publishes "stop" when every
   agent is done, and waits for each service's final lifecycle report (the logger's comes once
   run.mcap is finished) before the summary is computed from DIR/run.mcap.

Invariants:
- The services must be started with `--standalone`: they repeat "ready" until the run starts
  (this supervisor may join after they reported it) and end at the run's "stop" (plants and
  agents do anyway; logger, replay and router otherwise wait for a signal), so `docker compose
  up` ends when the run ends. A service that gives no final report is waited for
  `services.stop_timeout_s`, then the summary is made of what the logger flushed.
- Restarting is the launcher's business: here a service that reports "failed", whose
  liveliness token stays gone, or whose heartbeats stop for `services.hang_timeout_s` (an
  agent after it is done excepted) fails the run.
- Repeated "ready" reports count once in the summary's `starts`.
- The supervisor declares its own liveliness token (supervisor/supervisor0), so a router
  started with --standalone keeps routing until the supervisor has its reports.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import zenoh

from dqpid import topics
from dqpid.bus import (
    LivelinessWatch,
    Publisher,
    Subscription,
    TlsFiles,
    declare_alive,
    env_seal,
    env_tls,
    zenoh_config,
)
from dqpid.bus.run_credentials import CREDENTIALS_FILE, load_credentials
from dqpid.errors import ConfigError
from dqpid.plants.autotune import autotune_prefix_s
from dqpid.schemas.messages import AgentStatus, Heartbeat, Lifecycle
from dqpid.schemas.scenario import Scenario, check_launchable, scenario_digest
from dqpid.services.supervisor.bus_side import FINAL_REPORT_WAIT_S, POLL_S
from dqpid.services.supervisor.credentials import (
    supervisor_credentials,
)
from dqpid.services.supervisor.failures import RunFailed, first_line
from dqpid.services.supervisor.plan import RunPlan, build_plan, external_plant_keys, ports_needed
from dqpid.services.supervisor.prepare import every_service, write_scenario
from dqpid.services.supervisor.process import Child
from dqpid.services.supervisor.progress import ProgressLine
from dqpid.services.supervisor.run import Supervisor
from dqpid.services.supervisor.watch import Watch

log = logging.getLogger("dqpid.supervisor")
SUPERVISOR_ID = "supervisor0"
GONE_GRACE_S = 2.0  # a liveliness token missing this long means the service has left
MATCH_WAIT_S = 5.0


def reported_exit(detail: str) -> int | None:
    """The exit code in a final lifecycle report (runtime.final_report), if there is one."""
    try:
        report = json.loads(detail) if detail.startswith("{") else {}
    except json.JSONDecodeError:
        return None
    code = report.get("exit_code") if isinstance(report, dict) else None
    return code if isinstance(code, int) else None


class ExternalSupervisor(Supervisor):
    """Supervises services started elsewhere (see the module docstring)."""

    def __init__(self, scenario: Scenario, out_dir: Path, run_id: str, *,
                 connect: Sequence[str], listen: Sequence[str] = (),
                 progress: bool = True, insecure: bool = False,
                 credentials: Path | None = None) -> None:
        # Supervisor.__init__ is not called: it picks ports, rewrites the scenario file and
        # plans processes; here the plan only names the services to wait for.
        if not connect and not listen:
            raise ConfigError("--external needs --connect ENDPOINT (e.g. the run's router) "
                              "or --listen ENDPOINT")
        check_launchable(scenario)
        self.scenario = scenario
        self.out = out_dir
        self.stop = threading.Event()
        self.signum: int | None = None
        self.watch = Watch(steps=scenario.steps)
        self.run_id = topics.check_id(run_id, "run id")
        # With credentials (`--credentials`, a Compose secret; or prepared, `dqpid run
        # --prepare`): the services seal with the file's token and the supervisor logs in as
        # its role; else they seal with the token they were given, if any.
        path = credentials or out_dir / CREDENTIALS_FILE
        self.creds = (load_credentials(path) if (credentials or path.is_file()) and not insecure
                      else None)
        self.creds_dir = path.parent  # what the file's relative paths (its CA) start from
        self.seal = self.creds.seal() if self.creds is not None else env_seal()
        self.insecure = self.creds is None
        self.scenario_path = write_scenario(out_dir, scenario)
        self.scenario_sha256 = scenario_digest(scenario)
        planned = every_service(scenario)
        self.plan: RunPlan = build_plan(planned, self.scenario_path, out_dir, run_id,
                                        [0] * ports_needed(planned))
        self.children = [Child(s, out_dir / "logs") for s in self.plan.services]
        self.remote_agents: set[str] = set()
        self.external_plants = set(external_plant_keys(scenario))
        self.progress = ProgressLine(scenario.steps, scenario.step_s, progress,
                                    prefix_s=autotune_prefix_s(scenario))
        self.error: str | None = None
        self.hung: dict[str, int] = {}  # key -> 1 once it hung (it then fails the run)
        self._heartbeats: Subscription[Heartbeat] | None = None
        self.run_wall_s = 0.0
        self.startup_s = 0.0
        self.connect, self.listen = list(connect), list(listen)
        self._alive: LivelinessWatch | None = None
        self._gone_since: dict[str, float] = {}
        self._remote_gone: dict[str, float] = {}  # unused here: every service is watched as gone
        self.remote_rejoins: dict[str, int] = {}

    # --- hooks of Supervisor.execute --------------------------------------------------------
    def _session_config(self) -> zenoh.Config:
        if self.creds is not None:  # prepared: a client of the run's hub, as "supervisor"
            role = self.creds.role("supervisor")
            ca = (self.creds.tls or {}).get("root_ca_certificate")
            tls = None if ca is None else TlsFiles(ca=str(self.creds_dir / ca))
            return zenoh_config("client", [], self.connect or [self.creds.hub], user=role.user,
                                password=role.password, tls=tls)
        user, password = supervisor_credentials()
        return zenoh_config("peer", self.listen, self.connect, user=user, password=password,
                            tls=env_tls())

    def _enter_extra(self, session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        stack.enter_context(declare_alive(session, self.run_id, topics.SUPERVISOR_KIND,
                                          SUPERVISOR_ID))

    def _launch(self, wait_ready: Callable[[set[str]], None]) -> None:
        log.info("waiting for %s of run %s", ", ".join(c.spec.key for c in self.children),
                 self.run_id)
        self._say_waiting_for_plants()

    def _before_start(self, meta: Publisher, control: Publisher) -> None:
        if self.scenario.services.logger:
            meta.wait_matched(MATCH_WAIT_S)
        control.wait_matched(MATCH_WAIT_S)

    def _started(self) -> None:
        pass  # no pids.json: no processes of its own

    def _settle(self, lifecycle: Subscription[Lifecycle],
                status: Subscription[AgentStatus]) -> None:
        pass  # nothing of its own restarts

    def _wind_down(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus],
                   failure: BaseException | None) -> None:
        self._collect_final(lifecycle, status)
        self.finish_failure(failure)

    def _check_children(self) -> None:
        """A failed or gone service (token gone for good) fails the run (done agents
        excepted); a hung one fails it in `_check_hangs`."""
        alive = self._alive.alive() if self._alive is not None else frozenset()
        now = time.monotonic()
        for c in self.children:
            key = c.spec.key
            if key in self.watch.done:
                continue
            why = self.watch.failed.get(key)
            if why is not None:
                raise RunFailed(f"{key} failed: {first_line(why) or 'no detail'}")
            if topics.alive(self.run_id, c.spec.name, c.spec.id) in alive:
                self._gone_since.pop(key, None)
                continue
            since = self._gone_since.setdefault(key, now)
            if now - since > GONE_GRACE_S:
                raise RunFailed(f"{key} left the run (its liveliness token is gone); services "
                                "started elsewhere are not restarted by the supervisor")

    def _silent_since(self, c: Child) -> float | None:
        """When `c` last beat (None: never, or it is done); there is no process of ours."""
        heard = self.watch.last_beat.get(c.spec.key)
        return None if heard is None or c.spec.key in self.watch.done else heard[0]

    def _check_hangs(self) -> None:
        """Fail the run naming the silent service `_longest_silent` picks: it cannot be
        killed here."""
        found = self._longest_silent()
        if found is not None:
            c, why = found
            self.hung[c.spec.key] = 1
            raise RunFailed(f"{c.spec.key} {why}; services started elsewhere are not "
                            "restarted by the supervisor")

    def _collect_final(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        """After "stop": every service's final report, bounded by services.stop_timeout_s."""
        keys = {c.spec.key for c in self.children} | self.external_plants
        deadline = time.monotonic() + self.scenario.services.stop_timeout_s + FINAL_REPORT_WAIT_S
        while time.monotonic() < deadline:
            self._drain(lifecycle, status)
            if keys <= set(self.watch.stopped_detail):
                break
            time.sleep(POLL_S)
        missing = sorted(keys - set(self.watch.stopped_detail))
        if missing:
            log.warning("no final report from %s (started without --standalone?)",
                        ", ".join(missing))
        for c in self.children:
            code = reported_exit(self.watch.stopped_detail.get(c.spec.key, ""))
            if code is not None:
                c.exit_codes.append(code)
        self.watch.ready_details = {k: _distinct(v) for k, v in self.watch.ready_details.items()}


def _distinct(details: list[str]) -> list[str]:
    """Consecutive repeats of one "ready" detail (the announcements) as one."""
    return [d for i, d in enumerate(details) if i == 0 or d != details[i - 1]]


def run_external(
    scenario: Scenario, out_dir: Path, run_id: str, *, connect: Sequence[str],
    listen: Sequence[str] = (), progress: bool = True, insecure: bool = False,
    credentials: Path | None = None,
) -> tuple[int, dict[str, Any]]:
    """Supervise the externally started run and summarise it; (exit code, summary)."""
    from dqpid.services.supervisor.summary import run_and_summarise

    sup = ExternalSupervisor(scenario, out_dir, run_id, connect=connect, listen=listen,
                             progress=progress, insecure=insecure, credentials=credentials)
    return run_and_summarise(scenario, out_dir, progress, supervisor=sup)
