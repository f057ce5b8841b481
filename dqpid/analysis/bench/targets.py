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
           "per learning step two Zenoh hops sit on the critical path. Traced inside a run "
           "(medians): GainCommand creation to the plant's loop 0.36-0.45 ms, StepResult "
           "creation to the agent's loop about 0.37 ms (the agent's put alone about 60 us); "
           "the agent's work before its command 0.37 ms against 0.2 ms in `dqpid sim` (the put, "
           "the message conversion); and the physics runs about 4 % slower than alone, "
           "because the two vCPUs share one core's resources (a busy loop on the other vCPU "
           "slows `dqpid sim`'s physics from 3.95 to 4.1 ms per step). Waiting in the "
           "subscription's channel instead of a callback saved about 0.1 ms per hop; "
           "pinning services to cores and lowering the logger's priority did not help"),
    Target("Husky distributed run, simulated s per wall s",
           "husky_lockstep.sim_speed_x", lambda r: r["husky_lockstep"]["sim_speed_x"], ">=", 100,
           "the MuJoCo plant and the learner's step, plus the transport above"),
    Target("Zenoh round trip p99 / raw TCP p99",
           "rtt.zenoh_p99_us / rtt.tcp_p99_us",
           lambda r: r["rtt"]["zenoh_p99_us"] / r["rtt"]["tcp_p99_us"], "<=", 2.0,
           "Zenoh itself: the bare zenoh-python echo (blocking receives, no DQPID layer, "
           "no codec) is already far above twice the TCP floor on this machine; "
           "each direction crosses Zenoh's tx and rx threads before the loop waiting in the "
           "channel wakes (each a wake-up of a possibly idle core on this VM), where the TCP "
           "echo is one blocking read and write per direction, and its p99 itself ranges "
           "from about 15 to 180 us between runs (cores kept hot or not): the ratio measures "
           "hand-overs, not the wire. Tried and measured worse or unusable: polling Zenoh's "
           "channels (longer tails), express puts (no gain, and the put blocks its caller), "
           "Zenoh's lowlatency transport (no fragmentation: a 300 kB message never arrived), "
           "QoS off, batching off, shared memory off, fewer runtime threads (no change)"),
    Target("replay service inserts per s",
           "replay.inserts_per_s", lambda r: r["replay"]["inserts_per_s"], ">=", 50_000,
           "inserts wait in Zenoh's channel and the loop takes them in bursts; each is "
           "decoded, stored and appended to the segment log in Python"),
    Target("replay minibatch sample p99 (ms)",
           "replay.sample_p99_ms", lambda r: r["replay"]["sample_p99_ms"], "<=", 1.0,
           "a Zenoh query and its reply between two Python processes (about the round trip "
           "below), drawing and encoding 32 transitions (about 55 us) and decoding them in the "
           "querier (about 40 us); the query reaches the replay's loop through a callback "
           "and a Condition (the loop also polls the insert channel, so it cannot wait in "
           "one channel); the tail is preemption on a 2-core machine"),
    Target("logger / raw mcap messages per s",
           "logger.msgs_per_s / logger.raw_mcap_msgs_per_s",
           lambda r: r["logger"]["msgs_per_s"] / r["logger"]["raw_mcap_msgs_per_s"], ">=", 0.7,
           "taking each PlantState from Zenoh's channel and decoding it (about 3 us), then "
           "the recorder (the 'McapRecorder in this process' row, its own chunk writer); on two "
           "cores the publishing process and Zenoh's threads share the CPU with the logger"),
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
