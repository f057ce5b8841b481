"""The integration tests' harness: `dqpid run` as a real process, its children by pid, a bus probe.

- `DqpidRun`: `python -m dqpid run SCENARIO --out DIR ...` with stdout/stderr in files. Its
  children are found through DIR/pids.json, which the supervisor keeps current (restarts
  included); `kill_everything` SIGKILLs the supervisor and every pid the file ever listed (after
  checking /proc that the pid still is a dqpid process), so nothing outlives a test.
- `scenario_variant`: a scenario file with some fields replaced (steps, [services] keys).
- `BusProbe`: a peer session connected to the run's hub (from pids.json), subscribed to the
  agents' status and the replay's stats, so a test can act at a given learning step.
- `wall_free_payloads`: recorded messages of some types as msgpack bytes with the wall-clock
  fields zeroed, keyed by the topic under dqpid/<run>/ (for bit-for-bit comparisons).
"""

from __future__ import annotations

import contextlib
import json
import os
import queue
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import pytest
import zenoh

from dqpid import topics
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.bus import Subscription, free_tcp_port, loopback, open_session, zenoh_config
from dqpid.bus.run_credentials import CREDENTIALS_FILE, OBSERVER, load_credentials
from dqpid.schemas.messages import AgentStatus, ReplayStats
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_to_toml

REPO = Path(__file__).resolve().parents[2]
SCENARIOS = REPO / "scenarios"


def scenario_variant(base: str | Path, dest: Path, *, steps: int | None = None,
                     **services: Any) -> Path:
    """Write `base` (a name in scenarios/ or a path) with steps and [services] keys replaced."""
    path = Path(base) if Path(base).suffix == ".toml" else SCENARIOS / f"{base}.toml"
    sc = load_scenario(path)
    sc = msgspec.structs.replace(sc, steps=steps if steps is not None else sc.steps,
                                 services=msgspec.structs.replace(sc.services, **services))
    dest.write_text(scenario_to_toml(sc))
    return dest


def _is_dqpid_process(pid: int) -> bool:
    """True if `pid` is a live (non-zombie) process whose command line mentions dqpid."""
    try:
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return b"dqpid" in cmdline and state != "Z"


def alive(pid: int) -> bool:
    return _is_dqpid_process(pid)


@dataclass
class DqpidRun:
    out: Path
    popen: subprocess.Popen[bytes]
    stdout_path: Path
    stderr_path: Path
    seen_pids: set[int] = field(default_factory=set)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def pids_json(self) -> dict[str, Any] | None:
        try:
            info: dict[str, Any] = json.loads((self.out / "pids.json").read_text())
        except (OSError, json.JSONDecodeError):
            return None
        for svc in info["services"].values():
            self.seen_pids.update(svc["pids"])
        return info

    def wait_state(self, state: str, timeout_s: float = 60.0) -> dict[str, Any]:
        """pids.json once it says `state` ("running": the start command was sent)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            info = self.pids_json()
            if info is not None and info["state"] in (state, "finished", "failed", "stopped"):
                return info
            if self.popen.poll() is not None:
                pytest.fail(f"dqpid run exited with {self.popen.returncode} before {state!r}:\n"
                            f"{self.stderr()}")
            time.sleep(0.05)
        pytest.fail(f"pids.json not {state!r} after {timeout_s} s:\n{self.stderr()}")

    @property
    def run_id(self) -> str:
        info = self.pids_json()
        assert info is not None, "no pids.json yet"
        return str(info["run_id"])

    def service_pid(self, sid: str) -> int:
        info = self.pids_json()
        assert info is not None, "no pids.json yet"
        return int(info["services"][sid]["pid"])

    def wait(self, timeout_s: float) -> int:
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"dqpid run (pid {self.pid}) still running after {timeout_s} s;\n"
                        f"stdout:\n{self.stdout()}\nstderr:\n{self.stderr()}")

    def summary(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out / "summary.json").read_text())
        return data

    def recording(self) -> RunRecording:
        return read_run(self.out / "run.mcap")

    def scenario(self) -> Scenario:
        return load_scenario(self.out / "scenario.toml")

    def live_pids(self) -> list[int]:
        """Every process of this run that is still alive (the supervisor and its children)."""
        self.pids_json()
        return sorted(p for p in {self.pid, *self.seen_pids} if alive(p))

    def kill_everything(self) -> None:
        """SIGKILL the supervisor and every child it ever started, by pid."""
        if self.popen.poll() is None:
            self.popen.kill()
            self.popen.wait(timeout=10)
        for pid in self.live_pids():
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGKILL)
        deadline = time.monotonic() + 10
        while self.live_pids() and time.monotonic() < deadline:
            time.sleep(0.05)


def start_run(scenario: Path, out: Path, *args: str) -> DqpidRun:
    out.mkdir(parents=True, exist_ok=True)
    stdout, stderr = out.parent / f"{out.name}.stdout", out.parent / f"{out.name}.stderr"
    cmd = [sys.executable, "-m", "dqpid", "run", str(scenario), "--out", str(out), *args]
    with open(stdout, "wb") as o, open(stderr, "wb") as e:
        popen = subprocess.Popen(cmd, stdout=o, stderr=e, stdin=subprocess.DEVNULL, cwd=REPO)
    return DqpidRun(out, popen, stdout, stderr)


class BusProbe:
    """A test peer on a running run's bus: the agents' steps and the replay's stats."""

    def __init__(self, session: zenoh.Session, run_id: str) -> None:
        self.session, self.run_id = session, run_id
        self.status: Subscription[AgentStatus] = Subscription(
            session, topics.agent_status_all(run_id), AgentStatus)
        self.stats: Subscription[ReplayStats] = Subscription(
            session, topics.replay_stats(run_id), ReplayStats)
        self.steps: dict[str, int] = {}
        self.last_stats: ReplayStats | None = None

    def poll(self) -> None:
        with contextlib.suppress(queue.Empty):
            while True:
                st = self.status.inbox.get_nowait().message
                self.steps[st.agent_id] = max(self.steps.get(st.agent_id, -1), st.step)
        with contextlib.suppress(queue.Empty):
            while True:
                self.last_stats = self.stats.inbox.get_nowait().message

    def wait_step(self, agent_id: str, step: int, run: DqpidRun, timeout_s: float = 60.0,
                  ) -> int:
        """Block until `agent_id` reported a status for `step` or later; the step reached."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.poll()
            if self.steps.get(agent_id, -1) >= step:
                return self.steps[agent_id]
            if run.popen.poll() is not None:
                pytest.fail(f"the run ended before {agent_id} reached step {step}:\n"
                            f"{run.stderr()}")
            time.sleep(0.01)
        pytest.fail(f"{agent_id} did not reach step {step} in {timeout_s} s "
                    f"(steps {self.steps}):\n{run.stderr()}")

    def close(self) -> None:
        self.stats.close()
        self.status.close()


def probe_config(out: Path, hub: str, role: str = OBSERVER) -> zenoh.Config:
    """A session on a run's bus: with `role`'s credentials, a client of the hub, where the run
    is secured (OUT/credentials.json); else a peer of the open bus (--insecure)."""
    path = out / CREDENTIALS_FILE
    if not path.exists():
        return zenoh_config(listen=[loopback(free_tcp_port())], connect=[hub])
    creds = load_credentials(path).role(role)
    return zenoh_config("client", [], [hub], user=creds.user, password=creds.password)


@contextlib.contextmanager
def bus_probe(run: DqpidRun) -> Iterator[BusProbe]:
    info = run.wait_state("starting")
    with open_session(probe_config(run.out, info["hub"])) as session:
        probe = BusProbe(session, info["run_id"])
        try:
            yield probe
        finally:
            probe.close()


def relative_topic(topic: str) -> str:
    """'dqpid/<run>/plant/plant0/state' -> 'plant/plant0/state'."""
    return topic.split("/", 2)[2]


def wall_free_payloads(rec: RunRecording, types: tuple[type[msgspec.Struct], ...],
                       ) -> dict[str, list[bytes]]:
    """msgpack bytes of every recorded message of `types` (wall_t_ns zeroed), per topic."""
    out: dict[str, list[bytes]] = {}
    for r in rec.records:
        m = r.message
        if isinstance(m, types):
            if "wall_t_ns" in m.__struct_fields__:
                m = msgspec.structs.replace(m, wall_t_ns=0)
            out.setdefault(relative_topic(r.topic), []).append(msgspec.msgpack.encode(m))
    return out
