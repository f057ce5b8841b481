"""`dqpid run`: launch a scenario's services, watch them, stop them, summarise the recording.

Sequence: write the effective scenario to DIR/scenario.toml (what every child reads), open the
supervisor's Zenoh session (listening on the hub endpoint), start the services in plan order,
wait until each is alive (liveliness) and ready (lifecycle), publish the run metadata and the
start command, then watch: progress from AgentStatus, crashes from the processes (restart per
policy, agents with --resume), completion from the agents' "done" lifecycle. Stop in reverse
order with SIGTERM, then SIGKILL after a timeout. The summary is computed from DIR/run.mcap only.
"""

from __future__ import annotations

import json
import logging
import queue
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

from dqpid import __version__, topics
from dqpid.bus import (
    LivelinessWatch,
    Publisher,
    Subscription,
    free_tcp_port,
    open_session,
    zenoh_config,
)
from dqpid.errors import DQPIDError
from dqpid.schemas.messages import AgentStatus, Lifecycle, RunControl, RunMetadata
from dqpid.schemas.scenario import Scenario, scenario_to_toml
from dqpid.services.supervisor.plan import RESTARTABLE, RunPlan, build_plan, ports_needed
from dqpid.services.supervisor.process import Child

log = logging.getLogger("dqpid.supervisor")


class RunFailed(DQPIDError):
    """The run could not complete; the message says which service and why."""


@dataclass
class Watch:
    """What the supervisor has learned about its children over the bus."""

    ready: set[str] = field(default_factory=set)  # "<kind>/<id>" that reported ready
    done: set[str] = field(default_factory=set)  # agents that finished their steps
    failed: dict[str, str] = field(default_factory=dict)  # key -> detail
    stopped_detail: dict[str, str] = field(default_factory=dict)
    last_status: dict[str, AgentStatus] = field(default_factory=dict)
    last_progress: float = field(default_factory=time.monotonic)


def git_revision() -> str:
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            cwd=Path(__file__).parent,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def run_id_for(scenario: Scenario) -> str:
    safe = "".join(c if c.isalnum() or c in "-_" else "-" for c in scenario.name)
    return f"{safe}-{scenario.seed}-{int(time.time() * 1000) % 10**9}"


class Supervisor:
    def __init__(self, scenario: Scenario, out_dir: Path, progress: bool = True) -> None:
        self.scenario = scenario
        self.out = out_dir
        self.progress = progress
        self.stop = threading.Event()
        self.watch = Watch()
        self.run_id = run_id_for(scenario)
        self.out.mkdir(parents=True, exist_ok=True)
        self.scenario_path = self.out / "scenario.toml"
        self.scenario_path.write_text(scenario_to_toml(scenario))
        ports = [free_tcp_port() for _ in range(ports_needed(scenario))]
        self.plan: RunPlan = build_plan(scenario, self.scenario_path, out_dir, self.run_id, ports)
        self.children = [Child(s, out_dir / "logs") for s in self.plan.services]
        self.error: str | None = None
        self.run_wall_s = 0.0
        self.startup_s = 0.0

    # --- bus events -------------------------------------------------------------------------
    def _drain(self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]) -> None:
        while True:
            try:
                ev = lifecycle.inbox.get_nowait().message
            except queue.Empty:
                break
            key = f"{ev.service}/{ev.id}"
            if ev.state in ("ready", "running"):
                self.watch.ready.add(key)
            elif ev.state == "stopping" and ev.detail == "done":
                self.watch.done.add(key)
            elif ev.state == "failed":
                self.watch.failed[key] = ev.detail
            elif ev.state == "stopped":
                self.watch.stopped_detail[key] = ev.detail
        while True:
            try:
                st = status.inbox.get_nowait().message
            except queue.Empty:
                break
            self.watch.last_status[st.agent_id] = st
            self.watch.last_progress = time.monotonic()

    # --- lifecycle of the run ---------------------------------------------------------------
    def _wait_ready(
        self,
        lifecycle: Subscription[Lifecycle],
        status: Subscription[AgentStatus],
        alive: LivelinessWatch,
    ) -> None:
        keys = {c.spec.key for c in self.children}
        wanted_alive = {topics.alive(self.run_id, c.spec.name, c.spec.id) for c in self.children}
        deadline = time.monotonic() + self.scenario.services.startup_timeout_s
        while time.monotonic() < deadline and not self.stop.is_set():
            self._drain(lifecycle, status)
            for c in self.children:
                code = c.poll()
                if code is not None:
                    raise RunFailed(
                        f"{c.spec.key} exited with code {code} during start-up:\n{c.tail()}"
                    )
            if wanted_alive <= alive.alive() and keys <= self.watch.ready:
                return
            time.sleep(0.02)
        if self.stop.is_set():
            raise RunFailed("interrupted during start-up")
        missing = sorted(keys - self.watch.ready)
        raise RunFailed(
            f"services not ready after {self.scenario.services.startup_timeout_s} s: {missing}"
        )

    def _check_children(self) -> None:
        policy = self.scenario.services
        for c in self.children:
            code = c.poll()
            if code is None or c.stopping:
                continue
            if c.spec.name == "agent" and c.spec.key in self.watch.done and code == 0:
                continue
            c.exit_codes.append(code)
            detail = self.watch.failed.get(c.spec.key, "")
            if (
                c.spec.name in RESTARTABLE
                and policy.restart == "on-failure"
                and c.restarts < policy.max_restarts
            ):
                c.restarts += 1
                log.warning(
                    "%s exited with %d; restart %d/%d",
                    c.spec.key,
                    code,
                    c.restarts,
                    policy.max_restarts,
                )
                self.watch.ready.discard(c.spec.key)
                c.start(restart=True)
                self.watch.last_progress = time.monotonic()
                continue
            why = f": {detail}" if detail else ""
            raise RunFailed(f"{c.spec.key} exited with code {code}{why}\n{c.tail()}")

    def _show(self, final: bool = False) -> None:
        if not self.progress:
            return
        steps = self.scenario.steps
        parts = []
        for aid, st in sorted(self.watch.last_status.items()):
            r = sum(st.reward) / len(st.reward) if st.reward else float("nan")
            parts.append(
                f"{aid} step {st.step}/{steps} reward {r:+.3f} depth {max(st.depth, default=0)}"
            )
        line = f"\r  t {self._sim_s():7.1f} s  " + "  ".join(parts)
        end = "\n" if final or not sys.stdout.isatty() else ""
        print(line, end=end, flush=True)

    def _sim_s(self) -> float:
        steps = [st.step for st in self.watch.last_status.values()]
        return min(steps, default=0) * self.scenario.step_s

    def _monitor(
        self, lifecycle: Subscription[Lifecycle], status: Subscription[AgentStatus]
    ) -> None:
        agents = {c.spec.key for c in self.children if c.spec.name == "agent"}
        shown, every = 0.0, 1.0 if sys.stdout.isatty() else 5.0
        timeout = self.scenario.services.step_timeout_s
        while not self.stop.is_set():
            self._drain(lifecycle, status)
            if agents <= self.watch.done:
                return
            self._check_children()
            if time.monotonic() - self.watch.last_progress > timeout:
                raise RunFailed(
                    f"no learning step for {timeout} s (last: "
                    f"{ {k: v.step for k, v in self.watch.last_status.items()} })"
                )
            if time.monotonic() - shown > every:
                self._show()
                shown = time.monotonic()
            time.sleep(0.02)
        raise RunFailed("interrupted")

    def _stop_all(self) -> None:
        timeout = self.scenario.services.stop_timeout_s
        for c in reversed(self.children):
            grace = 2.0 if c.spec.name in ("agent", "plant") else 0.0  # they stop on "stop"
            code = c.terminate(timeout, grace_s=grace)
            log.info("stopped %s: exit code %s", c.spec.key, code)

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
        """Run to completion or raise RunFailed; children are always stopped on the way out."""
        cfg = zenoh_config("peer", [self.plan.hub])
        t0 = time.perf_counter()
        with (
            open_session(cfg) as session,
            Subscription(session, topics.lifecycle_all(self.run_id), Lifecycle) as lifecycle,
            Subscription(session, topics.agent_status_all(self.run_id), AgentStatus) as status,
            LivelinessWatch(session, topics.alive_all(self.run_id)) as alive,
            Publisher(session, topics.meta(self.run_id)) as meta,
            Publisher(session, topics.control(self.run_id)) as control,
        ):
            try:
                for c in self.children:
                    c.start()
                self._wait_ready(lifecycle, status, alive)
                meta.put(self.metadata())
                self.startup_s = time.perf_counter() - t0
                t1 = time.perf_counter()
                control.put(
                    RunControl(action="start", run_id=self.run_id, wall_t_ns=time.time_ns())
                )
                self.watch.last_progress = time.monotonic()
                self._monitor(lifecycle, status)
                self.run_wall_s = time.perf_counter() - t1
                self._show(final=True)
            except RunFailed as exc:
                self.error = str(exc)
                raise
            finally:
                if self.progress and self.watch.last_status:
                    print(flush=True)
                control.put(RunControl(action="stop", run_id=self.run_id, wall_t_ns=time.time_ns()))
                self._stop_all()
                self._drain(lifecycle, status)

    def services_report(self) -> dict[str, Any]:
        report: dict[str, Any] = {}
        for c in self.children:
            detail = self.watch.stopped_detail.get(c.spec.key, "")
            try:
                stats = json.loads(detail) if detail.startswith("{") else {}
            except json.JSONDecodeError:
                stats = {}
            report[c.spec.id] = {
                "kind": c.spec.name,
                "exit_code": c.exit_codes[-1] if c.exit_codes else None,
                "restarts": c.restarts,
                "pid": c.pid,
                **({"rejected": stats.get("rejected", {})} if stats else {}),
            }
        return report


def install_stop(stop: threading.Event) -> None:
    def handler(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)


def run_and_summarise(
    scenario: Scenario, out_dir: Path, progress: bool = True
) -> tuple[int, dict[str, Any]]:
    """Execute a run and build its summary from the recording; (exit code, summary)."""
    from dqpid.analysis.from_recording import summary_from_recording

    sup = Supervisor(scenario, out_dir, progress)
    install_stop(sup.stop)
    code = 0
    try:
        sup.execute()
    except RunFailed as exc:
        print(f"dqpid run: run failed: {exc}", file=sys.stderr)
        code = 1
    summary: dict[str, Any] = {}
    mcap = out_dir / "run.mcap"
    if scenario.services.logger and mcap.exists():
        try:
            summary = summary_from_recording(mcap, wall_time_s=sup.run_wall_s)
        except DQPIDError as exc:
            print(f"dqpid run: cannot summarise {mcap}: {exc}", file=sys.stderr)
            code = code or 1
    summary.update(
        {
            "mode": scenario.mode,
            "run_id": sup.run_id,
            "startup_s": sup.startup_s,
            "services": sup.services_report(),
            "failed": sup.error,
        }
    )
    rejected: dict[str, int] = {}
    for svc in summary["services"].values():
        for reason, n in svc.get("rejected", {}).items():
            rejected[reason] = rejected.get(reason, 0) + n
    summary["rejected"] = rejected
    return code, summary
