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
           "the in-process side is `dqpid sim --record`, which writes the same run.mcap as the "
           "distributed run's logger (without the recording the in-process run is about 10 % "
           "faster: the row below the ratio). Per learning step two Zenoh hops sit on the critical"
           " path, each waking a process that waited. Traced in a run (medians): StepResult to "
           "GainCommand 0.65 ms (the hop, about 0.37 ms, then the agent's work, 0.37 ms against "
           "0.2 ms in `dqpid sim`), GainCommand to the next StepResult 4.6-4.8 ms (the hop, "
           "0.36-0.45 ms, then the physics, 4.1-4.4 ms against 3.95 ms alone). Code right after a "
           "wait runs slower on this VM (the Waking line above), and the two vCPUs share one "
           "core's resources (a busy loop on the other slows `dqpid sim`'s physics to 4.1 ms per "
           "step). The ratio moves by up to 0.1 between identical runs. Measured and not enough: "
           "waiting in the subscription's channel (about 0.1 ms per hop saved, kept), idle vCPUs "
           "polling before they halt (`guest_halt_poll_ns` 200 us: 1.24, or 1.33-1.36 against "
           "`dqpid sim`; 10 ms: 1.31 against `dqpid sim`, see docs/latency.md), no logger at all "
           "(within the run-to-run spread), the plant handing its PlantStates to a thread that "
           "sends them during the next step's physics (no change), spinning before the wait, "
           "pinning services to cores and lowering the logger's priority (no gain or worse)"),
    Target("Husky distributed run, simulated s per wall s",
           "husky_lockstep.sim_speed_x", lambda r: r["husky_lockstep"]["sim_speed_x"], ">=", 100,
           "the MuJoCo plant and the learner's step, plus the transport above"),
    Target("Zenoh round trip p99 / raw TCP p99",
           "rtt.zenoh_p99_us / rtt.tcp_p99_us",
           lambda r: r["rtt"]["zenoh_p99_us"] / r["rtt"]["tcp_p99_us"], "<=", 2.0,
           "Zenoh itself: the bare zenoh-python echo (blocking receives, no DQPID layer, no codec)"
           " alone is at or far above the bound (its p99 was 2 to 20 times the TCP echo's across "
           "runs here, and the TCP echo's own p99 ranges from about 15 to 220 us between runs). "
           "Each direction crosses Zenoh's tx and rx threads, and each hand-over between threads "
           "can wake an idle vCPU, which on this VM costs a VM entry on the host; the TCP echo is "
           "one blocking read and write per direction. With idle vCPUs polling 200 us before they "
           "halt (`guest_halt_poll_ns`, docs/latency.md) the bus round trip fell from about "
           "290/520 to 70-90/180-230 us (p50/p99) and the bare echo from about 210/430 to "
           "40-50/100-160 us, still 5 to 13 times the TCP p99 (then 16-43 us). Measured worse or "
           "unusable: polling Zenoh's channels (longer tails), express puts (no gain, and the put "
           "blocks its caller), Zenoh's lowlatency transport (no fragmentation: a 300 kB message "
           "never arrived), QoS off, batching off, shared memory off, fewer runtime threads (no "
           "change)"),
    Target("replay service inserts per s",
           "replay.inserts_per_s", lambda r: r["replay"]["inserts_per_s"], ">=", 50_000,
           "inserts wait in Zenoh's channel and the loop takes them in bursts; each is "
           "decoded, stored and appended to the segment log in Python"),
    Target("replay minibatch sample p99 (ms)",
           "replay.sample_p99_ms", lambda r: r["replay"]["sample_p99_ms"], "<=", 1.0,
           "the bare zenoh-python queryable answering the same bytes (the floor column) "
           "already spends most of the budget at p99. Above it the service draws 32 "
           "transitions, encodes the reply and the querier decodes it: about 0.1 ms back to "
           "back, 0.3 ms as measured inside the service, where each request finds the code "
           "cold (a second draw right after the first took 31 us against 160). With idle vCPUs "
           "polling 200 us before they halt (`guest_halt_poll_ns`, docs/latency.md) the "
           "sample p99 was 0.75-0.93 ms (floor 0.24-0.35): met. Answering on a thread that "
           "waits in the queryable's channel instead of through the loop measured the same, "
           "and was not kept"),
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
