"""Runs split over test hosts: router + supervisor on host A, agents on other hosts.

- `write_scenario`: a small Husky scenario with remote agents (`[services] remote_agents`,
  `router`, `run_id`), lockstep or realtime.
- `Site`: the processes of one split run inside a `HostNet`: `router()`, `supervisor()`,
  `agent()`, `probe()`, each `python -m ...` inside its host, logs under the test's tmp dir.
- `reference_gains`: the gains agent i chooses at every step when plant i and agent i run in one
  process (`run_inprocess` for i = 0, the same loop for other indices).
- `recorded_gains`, `lifecycle_details`: what the logger on host A wrote into run.mcap.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from dqpid.analysis.recording import RunRecording, read_run
from dqpid.inprocess import make_agent
from dqpid.plants.loop import ControlLoop
from dqpid.schemas.messages import GainCommand, Lifecycle
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream
from tests.network.netns import HostNet, HostProcess

PY = sys.executable
ROUTER_PORT = 7447
REPO = Path(__file__).resolve().parents[2]

TOML = """
name = "net-husky"
preset = "original"
seed = 7
steps = {steps}
mode = "{mode}"
safe_gains = [0.5, 0.5, 0.5, 0.5]
[plant]
kind = "husky"
[setpoint]
v_x = 0.4
w_z = -0.2
[timing]
time_scale = {time_scale}
[agent]
minibatch = 4  # replay starts after 4 stored transitions, well inside the run
cer = true
[services]
plants = {plants}
remote_agents = true
router = "{router}"
run_id = "{run_id}"
startup_timeout_s = 60
step_timeout_s = 60
checkpoint_every = {every}
"""


def write_scenario(path: Path, router: str, *, run_id: str = "net", steps: int = 30,
                   mode: str = "lockstep", plants: int = 1, time_scale: float = 1.0,
                   every: int = 50) -> Path:
    path.write_text(TOML.format(router=router, run_id=run_id, steps=steps, mode=mode,
                                plants=plants, time_scale=time_scale, every=every))
    return path


@dataclass
class Site:
    """The processes of one run split over the hosts of `net` (router on host `hub`)."""

    net: HostNet
    scenario: Path
    run_id: str
    tmp: Path
    hub: str = "a"
    scheme: str = "tcp"  # of the router's endpoint: "tls" for encrypted links
    procs: dict[str, HostProcess] = field(default_factory=dict)

    @property
    def router_endpoint(self) -> str:
        return self.net.hosts[self.hub].endpoint(ROUTER_PORT).replace("tcp/", f"{self.scheme}/")

    @property
    def out(self) -> Path:
        return self.tmp / "run"

    def _spawn(self, host: str, label: str, argv: list[str],
               env: dict[str, str] | None = None) -> HostProcess:
        proc = self.net.spawn(host, label, argv, self.tmp / "logs", env=env)
        self.procs[label] = proc
        return proc

    def router(self, *extra: str) -> HostProcess:
        return self._spawn(self.hub, "router", [
            PY, "-m", "dqpid.services.router", "--run", self.run_id,
            "--listen", self.router_endpoint, *extra])

    def supervisor(self, env: dict[str, str] | None = None,
                   insecure: bool = True) -> HostProcess:
        """`dqpid run`; `insecure`: next to a router the test started (`router()`), which holds
        the run's credentials and rules, if any; False: the default, where `dqpid run` is the
        router itself (on the scenario's `services.router`) and secures the run."""
        return self._spawn(self.hub, "supervisor", [
            PY, "-m", "dqpid", "run", str(self.scenario), "--out", str(self.out), "--quiet",
            *(["--insecure"] if insecure else [])], env=env)

    def agent(self, host: str, index: int, *extra: str, mode: str = "client",
              connect: bool = True) -> HostProcess:
        """An agent on `host`; `connect` False: it finds the hub in its --credentials file."""
        listen = ["--listen", self.net.hosts[host].endpoint(7448)] if mode == "peer" else []
        to = ["--mode", mode, "--connect", self.router_endpoint] if connect else []
        return self._spawn(host, f"agent{index}", [
            PY, "-m", "dqpid.services.agent", "--run", self.run_id, "--id", f"agent{index}",
            "--index", str(index), "--scenario", str(self.scenario), *to, *listen, *extra])

    def probe(self) -> tuple[HostProcess, Path]:
        path = self.tmp / "liveliness.jsonl"
        proc = self._spawn(self.hub, "probe", [
            PY, "-m", "tests.network.probe", "--run", self.run_id,
            "--connect", self.router_endpoint, "--out", str(path)])
        return proc, path

    def wait_supervisor(self, timeout_s: float) -> int:
        """The supervisor's exit code; a failure message with every log if it hangs or fails."""
        sup = self.procs["supervisor"]
        code = sup.wait(timeout_s)
        if code != 0:
            logs = "\n".join(f"--- {name}:\n{p.log()[-3000:]}" for name, p in self.procs.items())
            children = "\n".join(f"--- {f.name}:\n{f.read_text(errors='replace')[-2000:]}"
                                 for f in sorted((self.out / "logs").glob("*.log")))
            raise AssertionError(f"supervisor exit {code} (None: still running after "
                                 f"{timeout_s} s)\n{logs}\n{children}")
        return code

    def summary(self) -> dict[str, Any]:
        return dict(json.loads((self.out / "summary.json").read_text()))

    def recording(self) -> RunRecording:
        return read_run(self.out / "run.mcap")


def wait_for_line(proc: HostProcess, text: str, timeout_s: float = 30.0) -> None:
    """Wait until `text` is in the process's log (it is started and listening)."""
    deadline = time.monotonic() + timeout_s
    while text not in proc.log():
        if not proc.alive() or time.monotonic() > deadline:
            raise AssertionError(f"{proc.label}: no {text!r} in its log:\n{proc.log()[-3000:]}")
        time.sleep(0.05)


def reference_gains(scenario: Scenario, index: int) -> list[tuple[float, ...]]:
    """The gains of every step when plant i and agent i run in one process (dqpid sim's loop)."""
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant", index))
    agent = make_agent(scenario, index)
    obs = loop.reset()
    out = []
    for _ in range(scenario.steps):
        gains = agent.act(obs)
        out.append(tuple(float(g) for g in gains))
        obs = loop.step(gains).observation()
        agent.learn(agent.observe(obs))
    return out


def recorded_gains(rec: RunRecording, agent_id: str) -> list[tuple[float, ...]]:
    """The recorded GainCommands of one agent, by step (one per step in lockstep)."""
    cmds = sorted((m for m in rec.of_type(GainCommand) if m.agent_id == agent_id),
                  key=lambda m: m.step)
    return [tuple(m.gains) for m in cmds]


def lifecycle_details(rec: RunRecording, service: str, service_id: str) -> list[Lifecycle]:
    return [m for m in rec.of_type(Lifecycle) if m.service == service and m.id == service_id]


def as_array(rows: list[tuple[float, ...]]) -> np.ndarray:
    return np.asarray(rows, dtype=np.float64)
