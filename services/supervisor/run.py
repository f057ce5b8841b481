"""`dqpid run`'s supervisor: launch a scenario's services, watch them, restart, stop them.

Sequence: move an earlier run's files in DIR aside (outdir.py), write the effective scenario to
DIR/scenario.toml (what every child reads), make the run's credentials, seal and TLS files
(security.py), open the supervisor's Zenoh session (listening on the hub endpoint: secured, a
router every service is a client of), start the logger and wait until it is ready
(subscribed: the recording then holds every other service's start-up), start the others in
plan order (DIR/pids.json lists them), wait until each is alive (liveliness) and ready
(lifecycle), publish the run metadata and the start command, then watch: progress from
AgentStatus, crashes from the processes, completion from the agents' "done" lifecycle. Stop in
reverse order (the stop command, then SIGTERM, then SIGKILL after a timeout) and collect every
service's final report. What it reads from the bus is `BusSide` (bus_side.py), how it keeps
its processes `ProcessSide` (process_side.py), how it waits through start-up and the run
`RunPhases` (phases.py).

Invariants:
- Every child is stopped on every way out of `execute` (success, failure, SIGTERM/SIGINT).
- Crashed and hung children are restarted or fail the run as process_side.py says.
- A run that completes waits (bounded by startup_timeout_s) for restarted services to be ready
  again before it stops them, so a restarted logger records the end of the run.
- Failures raise RunFailed whose str() is ONE line naming the service and what happened; the
  last lines of its log are in `.detail`. A stop signal raises RunInterrupted (exit 128 + sig);
  its line names the step the agents had reached when they stopped (known after the stop, not
  when the signal came: they go on until the stop command reaches them).
- DIR/pids.json's final state is "finished" (completed), "failed" or "stopped" (a signal).
- Once every process has stopped, a recording part a killed logger left torn is rewritten
  complete (dqpid.recovery), so every MCAP tool opens the run's files.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
import time
from collections.abc import Callable
from pathlib import Path
from types import FrameType

import zenoh

from dqpid import __version__, topics
from dqpid.bus import (
    LivelinessWatch,
    Publisher,
    Seal,
    Subscription,
    free_tcp_port,
    open_session,
)
from dqpid.bus.run_credentials import RunCredentials
from dqpid.plants.autotune import autotune_prefix_s, autotune_wall_s
from dqpid.recording import RECORDING_FILE, git_revision
from dqpid.recovery import recover_parts
from dqpid.schemas.messages import AgentStatus, Heartbeat, Lifecycle, RunControl, RunMetadata
from dqpid.schemas.scenario import (
    Scenario,
    check_launchable,
    scenario_digest,
    scenario_to_toml,
)
from dqpid.service_kinds import LOGGER
from dqpid.services.supervisor.failures import RunFailed, RunInterrupted, first_line
from dqpid.services.supervisor.outdir import set_aside_earlier
from dqpid.services.supervisor.phases import RunPhases
from dqpid.services.supervisor.plan import (
    RunPlan,
    build_plan,
    external_plant_keys,
    ports_needed,
    remote_agent_keys,
)
from dqpid.services.supervisor.process import Child
from dqpid.services.supervisor.progress import ProgressLine
from dqpid.services.supervisor.security import RunSecurity
from dqpid.services.supervisor.watch import Watch

log = logging.getLogger("dqpid.supervisor")


def run_id_for(scenario: Scenario) -> str:
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in scenario.name)
    return f"{safe}-{scenario.seed}-{int(time.time() * 1000) % 10**9}"


class Supervisor(RunPhases):
    def __init__(self, scenario: Scenario, out_dir: Path, progress: bool = True,
                 insecure: bool = False) -> None:
        check_launchable(scenario)
        self.scenario = scenario
        self.out = out_dir
        self.stop = threading.Event()
        self.signum: int | None = None  # the signal that set `stop`
        self.watch = Watch(steps=scenario.steps)
        self.run_id = scenario.services.run_id or run_id_for(scenario)
        aside = set_aside_earlier(out_dir)  # a new run never mixes with an earlier one
        if aside is not None and progress:
            print(f"moved the earlier run's files in {out_dir} to {aside}", flush=True)
        self.out.mkdir(parents=True, exist_ok=True)
        self.scenario_path = self.out / "scenario.toml"
        self.scenario_path.write_text(scenario_to_toml(scenario))
        self.scenario_sha256 = scenario_digest(scenario)
        ports = [free_tcp_port() for _ in range(ports_needed(scenario))]
        self.insecure = insecure
        # Secured (the default) every service is a client of the hub (security.py).
        self.security = RunSecurity.make(scenario, out_dir, self.run_id, ports, insecure)
        self.plan: RunPlan = build_plan(scenario, self.scenario_path, out_dir, self.run_id, ports,
                                        via_hub=not insecure, hub=self.security.hub,
                                        live_args=self.security.live_args())
        # "agent/<id>" of learners started elsewhere (services.remote_agents): waited for,
        # never started, restarted or stopped here.
        self.remote_agents = set(remote_agent_keys(scenario))
        self.external_plants = set(external_plant_keys(scenario))  # waited for, like those
        # Started elsewhere: they get their roles from credentials.json (or its per-role copy).
        elsewhere = sorted(self.remote_agents | self.external_plants)
        remote = [(k.split("/")[0], k.split("/")[1]) for k in elsewhere]
        self.processes = [(s.name, s.id) for s in self.plan.services] + remote
        # A plant of one's own speaks the plain protocol (docs/plant-protocol.md): no seals.
        self.security.settle(out_dir, self.processes, remote,
                             unsealed=bool(self.external_plants))
        self.seal: Seal | None = self.security.seal  # dqpid.bus.seal
        self.creds: RunCredentials | None = self.security.creds
        self.children = [Child(s, out_dir / "logs", env=self.security.child_env(s.id))
                         for s in self.plan.services]
        self._alive: LivelinessWatch | None = None  # while execute() runs
        self._remote_gone: dict[str, float] = {}  # remote agent -> when its token went
        self.remote_rejoins: dict[str, int] = {}  # remote agent -> times it came back
        self.progress = ProgressLine(scenario.steps, scenario.step_s, progress,
                                    prefix_s=autotune_prefix_s(scenario))
        self.error: str | None = None
        self.hung: dict[str, int] = {}  # key -> how often it was killed as hung
        self._heartbeats: Subscription[Heartbeat] | None = None  # while execute() runs
        self.run_wall_s = 0.0
        self.startup_s = 0.0

    def request_stop(self, signum: int) -> None:
        self.signum = signum
        self.stop.set()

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
        # Streamed subscriptions: the hub's Zenoh threads route the run's traffic, and a
        # Python callback there would make them wait for this interpreter's lock.
        with (
            open_session(self._session_config()) as session,
            contextlib.ExitStack() as extra,
            Subscription(session, topics.lifecycle_all(self.run_id), Lifecycle,
                         rejects=self.watch.rejects, stream=True, seal=self.seal) as lifecycle,
            Subscription(session, topics.agent_status_all(self.run_id), AgentStatus,
                         rejects=self.watch.rejects, stream=True, seal=self.seal) as status,
            LivelinessWatch(session, topics.alive_all(self.run_id)) as alive,
            Publisher(session, topics.meta(self.run_id)) as meta,
            Publisher(session, topics.control(self.run_id), seal=self.seal) as control,
            Subscription(session, topics.heartbeat_all(self.run_id), Heartbeat,
                         rejects=self.watch.rejects, stream=True) as heartbeats,
        ):
            self._enter_extra(session, extra)
            self._heartbeats, self._alive = heartbeats, alive
            t1: float | None = None  # when the run phase started
            failure: BaseException | None = None
            try:
                self._launch(lambda keys: self._wait_ready(lifecycle, status, alive, keys))
                self._wait_ready(lifecycle, status, alive)
                self._before_start(meta, control)
                meta.put(self.metadata())
                self.startup_s = time.perf_counter() - t0
                t1 = time.perf_counter()
                control.put(
                    RunControl(action="start", run_id=self.run_id, wall_t_ns=time.time_ns())
                )
                self._started()
                # A realtime autotune prefix runs on the clock before the first learning step.
                self.watch.last_progress = time.monotonic() + autotune_wall_s(self.scenario)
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
                # Why, for services started elsewhere: their console is not this one.
                why = "" if failure is None else first_line(str(failure))
                control.put(RunControl(action="stop", run_id=self.run_id, detail=why,
                                       wall_t_ns=time.time_ns()))
                self._wind_down(lifecycle, status, failure)
                self._heartbeats = None

    # --- hooks of execute (ExternalSupervisor overrides them) -------------------------------
    def _session_config(self) -> zenoh.Config:
        return self.security.session_config(self.run_id, self.scenario.services.router)

    def _enter_extra(self, session: zenoh.Session, stack: contextlib.ExitStack) -> None:
        """Entities of the session besides the supervisor's subscriptions and publishers."""

    def _launch(self, wait_ready: Callable[[set[str]], None]) -> None:
        """Start the services; the logger first, and the others once it is ready (subscribed),
        so the recording holds their start-up too (their "starting" and "ready")."""
        first = [c for c in self.children if c.spec.name == LOGGER.name]
        for c in first:
            c.start()
        self.write_pids("starting")
        if first:
            wait_ready({c.spec.key for c in first})
        for c in self.children:
            if c not in first:
                c.start()
        self.write_pids("starting")
        self._say_waiting_for_plants()

    def _before_start(self, meta: Publisher, control: Publisher) -> None:
        """The services are ready; the metadata and the start command go out next."""

    def _started(self) -> None:
        self.write_pids("running")

    def _wind_down(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus],
                   failure: BaseException | None) -> None:
        try:
            self._stop_all()
            self._collect_final(lifecycle, status)
            self.watch.unconfirmed()
            self._complete_recording()
        finally:  # pids.json ends in a final state whatever happened on the way
            self.write_pids(self.finish_failure(failure))

    def _complete_recording(self) -> None:
        """Every process stopped: a part a killed logger left torn is rewritten complete."""
        if self.scenario.services.logger:
            for r in recover_parts(self.out / RECORDING_FILE):
                log.warning("%s was left unfinished by its logger: rewritten as a complete "
                            "MCAP (%d messages; %d bytes after its last intact record lost); "
                            "the torn original is kept as %s",
                            r.path, r.messages, r.lost_bytes, r.torn_copy)


def install_stop(sup: Supervisor) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        sup.request_stop(signum)

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
