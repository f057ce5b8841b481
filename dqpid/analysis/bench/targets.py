"""The performance targets, checked against a bench result (met or missed, never hidden).

Each target names the figure it judges, the bound, and what limits that figure when it is
missed (printed beside a miss, so a reader knows whether the cause is ours to fix).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

Result = dict[str, Any]


@dataclass(frozen=True)
class Target:
    name: str
    figure: str  # how the value is formed from the result's keys
    value: Callable[[Result], float]
    op: Literal["<=", ">="]
    bound: float
    limit: str  # what bounds the figure, shown when the target is missed

    def check(self, result: Result) -> dict[str, Any]:
        v = float(self.value(result))
        met = v <= self.bound if self.op == "<=" else v >= self.bound
        return {"name": self.name, "figure": self.figure, "value": v, "op": self.op,
                "bound": self.bound, "met": met}


def _step(result: Result, n: int) -> float:
    return float(result["agent"]["step_ms"][str(n)])


TARGETS: tuple[Target, ...] = (
    Target("distributed / in-process wall time, Husky lockstep",
           "husky_lockstep.ratio", lambda r: r["husky_lockstep"]["ratio"], "<=", 1.3,
           "per step the agent waits for a replay sample query (a Zenoh query between Python "
           "threads, about 1 ms inside a run), even while the replay holds no more of its "
           "transitions than a minibatch and the reply must be empty; the plant publishes ten "
           "PlantStates before its StepResult; and the GainCommand/StepResult round trip"),
    Target("Husky distributed run, simulated s per wall s",
           "husky_lockstep.sim_speed_x", lambda r: r["husky_lockstep"]["sim_speed_x"], ">=", 100,
           "the MuJoCo plant and the learner's step, plus the transport above"),
    Target("Zenoh round trip p99 / raw TCP p99",
           "rtt.zenoh_p99_us / rtt.tcp_p99_us",
           lambda r: r["rtt"]["zenoh_p99_us"] / r["rtt"]["tcp_p99_us"], "<=", 2.0,
           "zenoh-python delivers each sample on one of Zenoh's threads, which must take the "
           "GIL, and the bus hands it to the service loop through a queue (a thread wake-up), "
           "on both ends, plus Zenoh's own tx/rx threads; the TCP echo is one blocking read and "
           "write per direction, so the ratio measures those hand-overs, not the wire"),
    Target("replay service inserts per s",
           "replay.inserts_per_s", lambda r: r["replay"]["inserts_per_s"], ">=", 50_000,
           "one Zenoh callback (GIL, msgpack decode, queue hand-over) per one-transition "
           "insert, then the store and the segment log in the service loop"),
    Target("replay minibatch sample p99 (ms)",
           "replay.sample_p99_ms", lambda r: r["replay"]["sample_p99_ms"], "<=", 1.0,
           "a Zenoh query and reply between Python threads; the service's periodic fsync and "
           "stats share its one loop, and other processes preempt on a shared machine"),
    Target("logger / raw mcap messages per s",
           "logger.msgs_per_s / logger.raw_mcap_msgs_per_s",
           lambda r: r["logger"]["msgs_per_s"] / r["logger"]["raw_mcap_msgs_per_s"], ">=", 0.7,
           "each PlantState is received in a Zenoh callback (Python entry, msgpack decode, "
           "queue hand-over) on a thread that needs the same GIL as the writing loop, so "
           "receiving and writing take turns; the recorder alone is the 'McapRecorder in this "
           "process' row, most of its time in the mcap library's pure-Python writer"),
    Target("agent step at 10^4 centroids (ms)",
           "agent.step_ms.10000", lambda r: _step(r, 10_000), "<=", 1.0,
           "the online update and 32 replayed Double-Q updates in Python"),
    Target("agent step growth, 10^3 -> 10^5 centroids",
           "agent.step_ms.100000 / agent.step_ms.1000",
           lambda r: _step(r, 100_000) / _step(r, 1_000), "<=", 2.0,
           "one linear numpy scan of the table per new state (a remembered answer is reused)"),
)


def check_targets(result: Result) -> list[dict[str, Any]]:
    out = []
    for t in TARGETS:
        entry = t.check(result)
        if not entry["met"]:
            entry["limit"] = t.limit
        out.append(entry)
    return out
