"""`dqpid run`'s supervisor: launch a scenario's services, watch them, restart, stop them.

Sequence: move an earlier run's files in DIR aside (outdir.py), write the effective scenario
to DIR/scenario.toml (what every child reads), open the supervisor's Zenoh session (listening
on the hub endpoint), start the services in plan order (DIR/pids.json lists them), wait until
each is alive (liveliness) and ready (lifecycle), publish the run metadata and the start
command, then watch: progress from AgentStatus, crashes from the processes, completion from the
agents' "done" lifecycle. Stop in reverse order (the stop command, then SIGTERM, then SIGKILL
after a timeout) and collect every service's final report.

Invariants:
- Every child is stopped on every way out of `execute` (success, failure, SIGTERM/SIGINT).
- A crashed agent, replay or logger is restarted (policy `restart = "on-failure"`, at most
  `max_restarts` times each; agents with --resume); a plant is never restarted (a physical
  state cannot be resumed), so its exit fails the run.
- A child whose heartbeats stop while its process runs (its loop is stuck; its Zenoh threads
  may still keep its liveliness token) is hung after `hang_timeout_s`: it is killed and then
  treated as a crash (restarted per policy; a hung plant fails the run). Only a child heard
  beating since its start is judged, so a service that sends no heartbeats is never killed.
- A run that completes waits (bounded by startup_timeout_s) for restarted services to be ready
  again before it stops them, so a restarted logger records the end of the run.
- Failures raise RunFailed whose str() is ONE line naming the service and what happened; the
  last lines of its log are in `.detail`. A stop signal raises RunInterrupted (exit 128 + sig);
  its line names the step the agents had reached when they stopped (known after the stop, not
  when the signal came: they go on until the stop command reaches them).
- A restarted agent's start is reported twice: "ready" (fresh, or resumed at a checkpoint's
  step) and, once it re-synchronised with its plant, a Lifecycle "running" that says where it
  joined and how many steps of learning were lost; the supervisor says that on its console and
  the summary's `starts` keeps it in place of the "ready" detail.
- DIR/pids.json's final state is "finished" (completed), "failed" or "stopped" (a signal).
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import queue
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

from dqpid import __version__, topics
from dqpid.bus import (
    LivelinessWatch,
    Publisher,
    Subscription,
    env_credentials,
    env_credentials_file,
    env_tls,
    free_tcp_port,
    open_session,
    zenoh_config,
)
from dqpid.errors import ConfigError, DQPIDError
from dqpid.recording import git_revision
from dqpid.schemas.messages import (
    REJOINED_AT,
    AgentStatus,
    Heartbeat,
    Lifecycle,
    RunControl,
    RunMetadata,
)
from dqpid.schemas.scenario import (
    Scenario,
    check_launchable,
    scenario_digest,
    scenario_to_toml,
)
from dqpid.services.runtime import SUPERVISOR_PASSWORD_ENV, SUPERVISOR_USER_ENV
from dqpid.services.supervisor.outdir import set_aside_earlier
from dqpid.services.supervisor.pids import pids_record, write_pids
from dqpid.services.supervisor.plan import (
    RESTARTABLE,
    RunPlan,
    build_plan,
    ports_needed,
    remote_agent_keys,
)
from dqpid.services.supervisor.process import Child, describe_exit
from dqpid.services.supervisor.progress import ProgressLine

log = logging.getLogger("dqpid.supervisor")
POLL_S = 0.02
FINAL_REPORT_WAIT_S = 2.0  # for the last services' "stopped" events after their exit
HUNG_GRACE_S = 2.0  # SIGTERM to SIGKILL for a hung child (its loop will likely never see it)


class RunFailed(DQPIDError):
    """The run could not complete; str() is one line naming the service and why."""

    def __init__(self, message: str, detail: str = "") -> None:
        super().__init__(message)
        self.detail = detail  # e.g. the last lines of the failed service's log


class RunInterrupted(RunFailed):
    """The supervisor was asked to stop (SIGTERM, SIGINT) before the run completed.

    `at_step`: stopped while the run ran; its message is rewritten with the step the agents
    stopped at once they have (Supervisor.finish_failure).
    """

    def __init__(self, message: str, signum: int, at_step: bool = False) -> None:
        super().__init__(message)
        self.signum = signum
        self.at_step = at_step


# Services whose loops every BLOCK put of the others may wait on (a hang there stalls those).
CONSUMERS = frozenset({"logger", "replay"})


@dataclass
class Watch:
    """What the supervisor has learned about its children over the bus."""

    ready: set[str] = field(default_factory=set)  # "<kind>/<id>" ready since its last start
    ready_details: dict[str, list[str]] = field(default_factory=dict)  # one per ready event
    done: set[str] = field(default_factory=set)  # agents that finished their steps
    failed: dict[str, str] = field(default_factory=dict)  # key -> detail
    stopped_detail: dict[str, str] = field(default_factory=dict)
    last_status: dict[str, AgentStatus] = field(default_factory=dict)
    last_progress: float = field(default_factory=time.monotonic)
    # key -> (monotonic time heard, the beating pid; 0: not given)
    last_beat: dict[str, tuple[float, int]] = field(default_factory=dict)
    scenario_sha256: dict[str, str] = field(default_factory=dict)  # key -> as its "ready" said
    versions: dict[str, str] = field(default_factory=dict)  # key -> DQPID version, as it said

    def on_lifecycle(self, ev: Lifecycle) -> None:
        key = f"{ev.service}/{ev.id}"
        if ev.state == "ready":
            self.ready.add(key)
            self.ready_details.setdefault(key, []).append(ev.detail)
            if ev.scenario_sha256:
                self.scenario_sha256[key] = ev.scenario_sha256
            if ev.version:
                self.versions[key] = ev.version
        elif ev.state == "running":
            self.ready.add(key)
            if ev.service == "agent" and ev.detail.startswith(REJOINED_AT):
                # What the agent's latest start came to: it replaces that start's "ready"
                # detail ("resumed at step 50") in the summary's `starts`.
                starts = self.ready_details.setdefault(key, [""])
                starts[-1] = ev.detail
                lost = not ev.detail.endswith("no learning lost")
                log.log(logging.WARNING if lost else logging.INFO, "%s is %s", ev.id, ev.detail)
        elif ev.state == "stopping" and ev.detail == "done":
            self.done.add(key)
        elif ev.state == "failed":
            self.failed[key] = ev.detail
            self.stopped_detail[key] = ev.detail
        elif ev.state == "stopped":
            self.stopped_detail[key] = ev.detail


def run_id_for(scenario: Scenario) -> str:
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in scenario.name)
    return f"{safe}-{scenario.seed}-{int(time.time() * 1000) % 10**9}"


def first_line(text: str) -> str:
    return text.strip().splitlines()[0] if text.strip() else ""


def supervisor_credentials() -> tuple[str | None, str | None]:
    """The supervisor's own user and password ($DQPID_SUPERVISOR_USER/_PASSWORD, for a router
    started with --supervisor-user), else the services' ($DQPID_ZENOH_USER/_PASSWORD)."""
    user = os.environ.get(SUPERVISOR_USER_ENV) or None
    if user is None:
        return env_credentials()
    password = os.environ.get(SUPERVISOR_PASSWORD_ENV) or None
    if password is None:
        raise ConfigError(f"${SUPERVISOR_USER_ENV} is set but ${SUPERVISOR_PASSWORD_ENV} "
                          f"is not")
    return user, password


class Supervisor:
    def __init__(self, scenario: Scenario, out_dir: Path, progress: bool = True) -> None:
        check_launchable(scenario)
        self.scenario = scenario
        self.out = out_dir
        self.stop = threading.Event()
        self.signum: int | None = None  # the signal that set `stop`
        self.watch = Watch()
        self.run_id = scenario.services.run_id or run_id_for(scenario)
        set_aside_earlier(out_dir)  # a new run never mixes with an earlier one
        self.out.mkdir(parents=True, exist_ok=True)
        self.scenario_path = self.out / "scenario.toml"
        self.scenario_path.write_text(scenario_to_toml(scenario))
        self.scenario_sha256 = scenario_digest(scenario)
        ports = [free_tcp_port() for _ in range(ports_needed(scenario))]
        self.plan: RunPlan = build_plan(scenario, self.scenario_path, out_dir, self.run_id, ports)
        self.children = [Child(s, out_dir / "logs") for s in self.plan.services]
        # "agent/<id>" of learners started elsewhere (services.remote_agents): waited for,
        # never started, restarted or stopped here.
        self.remote_agents = set(remote_agent_keys(scenario))
        self._alive: LivelinessWatch | None = None  # while execute() runs
        self._remote_gone: dict[str, float] = {}  # remote agent -> when its token went
        self.remote_rejoins: dict[str, int] = {}  # remote agent -> times it came back
        self.progress = ProgressLine(scenario.steps, scenario.step_s, progress)
        self.error: str | None = None
        self.hung: dict[str, int] = {}  # key -> how often it was killed as hung
        self._heartbeats: Subscription[Heartbeat] | None = None  # while execute() runs
        self.run_wall_s = 0.0
        self.startup_s = 0.0

    def request_stop(self, signum: int) -> None:
        self.signum = signum
        self.stop.set()

    def write_pids(self, state: str) -> None:
        write_pids(self.out, pids_record(self.run_id, self.plan.hub, self.children, state))

    # --- bus events -------------------------------------------------------------------------
    def _drain(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]) -> None:
        while True:
            try:
                self.watch.on_lifecycle(lifecycle.inbox.get_nowait().message)
            except queue.Empty:
                break
        while True:
            try:
                st = status.inbox.get_nowait().message
            except queue.Empty:
                break
            self.watch.last_status[st.agent_id] = st
            self.watch.last_progress = time.monotonic()
        if self._heartbeats is not None:
            for item in self._heartbeats.inbox.drain():
                beat = item.message
                self.watch.last_beat[f"{beat.service}/{beat.id}"] = (time.monotonic(), beat.pid)

    def _check_scenarios(self) -> None:
        """Every service must run this run's scenario: one started elsewhere reads its own copy,
        which may differ (an edit on one machine, or options given to `dqpid run` only)."""
        for key, digest in sorted(self.watch.scenario_sha256.items()):
            if digest != self.scenario_sha256:
                version = self.watch.versions.get(key, "")
                # Two versions may write the same file's complete scenario differently.
                other = (f"; it runs DQPID {version}, this run {__version__}: run one version "
                         "on every machine" if version and version != __version__ else "")
                raise RunFailed(
                    f"{key} runs another scenario than this run's ({self.scenario_path}): start "
                    f"it with a copy of that file (options given to `dqpid run`, such as --steps "
                    f"or --seed, change only this machine's copy){other}")

    # --- lifecycle of the run ---------------------------------------------------------------
    def _interrupted(self, when: str | None = None) -> RunInterrupted:
        """The stop by signal; `when` None: while the run ran (at the step reached)."""
        signum = self.signum or signal.SIGTERM
        at = f"at step {self.steps_done()}/{self.scenario.steps}" if when is None else when
        return RunInterrupted(f"stopped by {signal.Signals(signum).name} {at}", signum,
                              at_step=when is None)

    def steps_done(self) -> int:
        """The slowest agent's newest reported step: how far the run got."""
        return min((st.step for st in self.watch.last_status.values()), default=0)

    def finish_failure(self, failure: BaseException | None) -> str:
        """After the stop and the final reports: the run's final state for pids.json
        ("finished", "failed", "stopped"); sets `error`. A stop while running now names the
        step the agents really stopped at (they go on until the stop command reaches them)."""
        if isinstance(failure, RunInterrupted) and failure.at_step:
            failure.args = (str(self._interrupted()),)
        if isinstance(failure, RunFailed):
            self.error = str(failure)
        if failure is None:
            return "finished"
        return "stopped" if isinstance(failure, RunInterrupted) else "failed"

    def _wait_ready(
        self,
        lifecycle: Subscription[Lifecycle],
        status: Subscription[AgentStatus],
        alive: LivelinessWatch,
    ) -> None:
        keys = {c.spec.key for c in self.children} | self.remote_agents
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
        missing = sorted(keys - self.watch.ready)
        raise RunFailed(f"services not ready after {timeout} s: {', '.join(missing)}")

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
        code = c.kill_hung(min(self.scenario.services.stop_timeout_s, HUNG_GRACE_S))
        self.watch.last_beat.pop(key, None)
        after = time.monotonic()
        for other, (_, pid) in self.watch.last_beat.items():
            self.watch.last_beat[other] = (after, pid)
        self._on_exit(c, code, why)

    def _on_exit(self, c: Child, code: int, why: str = "") -> None:
        """Restart a crashed service per policy, or fail the run with one clear line."""
        policy, key = self.scenario.services, c.spec.key
        why = why or first_line(self.watch.failed.get(key, ""))
        # Code 0 from a service that should still run: it stopped on a SIGTERM (from someone
        # else) or by itself; either way too early.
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

    def _stop_all(self) -> None:
        timeout = self.scenario.services.stop_timeout_s
        for c in reversed(self.children):
            grace = 2.0 if c.spec.name in ("agent", "plant") else 0.0  # they stop on "stop"
            code = c.terminate(timeout, grace_s=grace)
            log.info("stopped %s: exit code %s", c.spec.key, code)

    def _collect_final(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        """Wait briefly for the final report of every service that exited by itself (and of
        every remote agent that finished its steps)."""
        wanted = {c.spec.key for c in self.children if c.last_exit == 0}
        wanted |= self.remote_agents & self.watch.done
        deadline = time.monotonic() + FINAL_REPORT_WAIT_S
        while True:
            self._drain(lifecycle, status)
            if wanted <= set(self.watch.stopped_detail) or time.monotonic() >= deadline:
                return
            time.sleep(POLL_S)

    def metadata(self) -> RunMetadata:
        from dqpid.recording import software_versions

        return RunMetadata(
            run_id=self.run_id,
            scenario_toml=self.scenario_path.read_text(),
            seed=self.scenario.seed,
            scenario_name=self.scenario.name,
            versions={**software_versions(), "dqpid": __version__},
            git_revision=git_revision(),
            wall_t_ns=time.time_ns(),
        )

    def execute(self) -> None:
        """Run to completion or raise RunFailed; on every way out "stop" is published and the
        run wound down (`_wind_down`). `ExternalSupervisor` overrides the hooks, not this."""
        t0 = time.perf_counter()
        with (
            open_session(self._session_config()) as session,
            contextlib.ExitStack() as extra,
            Subscription(session, topics.lifecycle_all(self.run_id), Lifecycle) as lifecycle,
            Subscription(session, topics.agent_status_all(self.run_id), AgentStatus) as status,
            LivelinessWatch(session, topics.alive_all(self.run_id)) as alive,
            Publisher(session, topics.meta(self.run_id)) as meta,
            Publisher(session, topics.control(self.run_id)) as control,
            Subscription(session, topics.heartbeat_all(self.run_id), Heartbeat) as heartbeats,
        ):
            self._enter_extra(session, extra)
            self._heartbeats, self._alive = heartbeats, alive
            t1: float | None = None  # when the run phase started
            failure: BaseException | None = None
            try:
                self._launch()
                self._wait_ready(lifecycle, status, alive)
                self._before_start(meta, control)
                meta.put(self.metadata())
                self.startup_s = time.perf_counter() - t0
                t1 = time.perf_counter()
                control.put(
                    RunControl(action="start", run_id=self.run_id, wall_t_ns=time.time_ns())
                )
                self._started()
                self.watch.last_progress = time.monotonic()
                self._monitor(lifecycle, status)
                self.run_wall_s = time.perf_counter() - t1
                self.progress.update(self.watch.last_status, self._restarts(), force=True)
                self._settle(lifecycle, status)
            except BaseException as exc:
                failure = exc
                raise
            finally:
                if t1 is not None and self.run_wall_s == 0.0:  # failed or stopped
                    self.run_wall_s = time.perf_counter() - t1
                self.progress.close()
                control.put(RunControl(action="stop", run_id=self.run_id, wall_t_ns=time.time_ns()))
                self._wind_down(lifecycle, status, failure)
                self._heartbeats = None

    # --- hooks of execute (ExternalSupervisor overrides them) -------------------------------
    def _session_config(self) -> zenoh.Config:
        router = self.scenario.services.router
        user, password = supervisor_credentials()
        if router:  # a client of the router, like every service of the run (see plan.py)
            return zenoh_config("client", [], [router], user=user, password=password,
                                tls=env_tls())
        return zenoh_config("peer", [self.plan.hub], [], user=user, password=password,
                            credentials_file=env_credentials_file(), tls=env_tls())

    def _enter_extra(self, session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        """Entities of the session besides the supervisor's subscriptions and publishers."""

    def _launch(self) -> None:
        for c in self.children:
            c.start()
        self.write_pids("starting")

    def _before_start(self, meta: Publisher, control: Publisher) -> None:
        """The services are ready; the metadata and the start command go out next."""

    def _started(self) -> None:
        self.write_pids("running")

    def _wind_down(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus],
                   failure: BaseException | None) -> None:
        self._stop_all()
        self._collect_final(lifecycle, status)
        self.write_pids(self.finish_failure(failure))

    def final_reports(self) -> dict[str, dict[str, Any]]:
        """Each service's last lifecycle report (exit code, rejects by reason, counters), by
        id; remote agents' too, as far as they arrived."""
        reports: dict[str, dict[str, Any]] = {}
        keys = [c.spec.key for c in self.children] + sorted(self.remote_agents)
        for key in keys:
            detail = self.watch.stopped_detail.get(key, "")
            try:
                stats = json.loads(detail) if detail.startswith("{") else {}
            except json.JSONDecodeError:
                stats = {}
            reports[key.split("/", 1)[1]] = stats if isinstance(stats, dict) else {}
        return reports


def install_stop(sup: Supervisor) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        sup.request_stop(signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
