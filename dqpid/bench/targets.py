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
           "husky_lockstep.ratio", lambda r: r["husky_lockstep"]["ratio"], "<=", 1.15,
           "the in-process side is `dqpid sim --record`, which writes the same run.mcap as the "
           "distributed run's logger (the row below the ratio has the run without a recording). "
           "Per learning step two Zenoh hops sit on the critical path, each waking a process that "
           "waited. Traced in a run (medians): StepResult to GainCommand 0.65 ms (the hop, about "
           "0.37 ms, then the agent's work, 0.37 ms against 0.2 ms in `dqpid sim`), GainCommand to"
           " the next StepResult 4.6-4.8 ms (the hop, 0.36-0.45 ms, then the physics, 4.1-4.4 ms "
           "against 3.95 ms alone). Code right after a wait runs slower than back to back (the "
           "Waking line above), and two vCPUs that share one core slow each other (a busy loop on "
           "the other vCPU slows `dqpid sim`'s physics to 4.1 ms per step). The ratio moves by up "
           "to 0.1 between identical runs. Measured without enough effect: idle vCPUs polling "
           "before they halt (docs/latency.md), no logger at all (within the run-to-run spread), "
           "sending the PlantStates from a thread during the next step's physics, spinning before "
           "the wait, pinning services to cores, a lower priority for the logger. Waiting in the "
           "subscription's channel, which the services do, saves about 0.1 ms per hop over a "
           "callback"),
    Target("distributed / in-process wall time, Husky schedule lockstep (learning with replay)",
           "husky_schedule_lockstep.ratio", lambda r: r["husky_schedule_lockstep"]["ratio"],
           "<=", 1.15,
           "as on husky.toml, plus one replay query per learning step that stores or draws (most "
           "steps of this schedule): the query's round trip and the replay's draw sit on the "
           "agent's critical path"),
    Target("Husky distributed run, simulated s per wall s",
           "husky_lockstep.sim_speed_x", lambda r: r["husky_lockstep"]["sim_speed_x"], ">=", 150,
           "the MuJoCo plant and the learner's step, plus the transport above"),
    Target("DQPID bus round trip p99 / bare zenoh-python echo p99",
           "rtt.zenoh_p99_us / rtt.zenoh_raw_p99_us",
           lambda r: r["rtt"]["zenoh_p99_us"] / r["rtt"]["zenoh_raw_p99_us"], "<=", 1.15,
           "what dqpid.bus adds to a bare zenoh-python echo: decoding and validating each "
           "message, the Inbox hand-over to the service loop and the bell thread that ends its "
           "wait. Both echoes cross Zenoh's tx and rx threads in each direction (the bare echo "
           "alone is about twice a raw TCP echo at p99, the TCP row)"),
    Target("replay service inserts per s",
           "replay.inserts_per_s", lambda r: r["replay"]["inserts_per_s"], ">=", 50_000,
           "transitions arrive 256 to a request; each is decoded, stored and appended to the "
           "segment log in Python"),
    Target("replay minibatch sample p99 (ms)",
           "replay.sample_p99_ms", lambda r: r["replay"]["sample_p99_ms"], "<=", 1.0,
           "the bare zenoh-python queryable answering the same bytes (the floor column) already "
           "spends most of the budget at p99. Above it, timed inside the service at p50: its loop "
           "wakes for the request (about 70 us), draws 32 transitions (about 0.1 ms, against 25 "
           "us for the same draw back to back: each request finds the code cold), puts the reply "
           "together from the stored wire bytes (about 11 us; encoding 32 Transitions took about "
           "60 us) and hands it to Zenoh (about 55 us); the querier then decodes and validates "
           "it (about 40 us). With idle vCPUs polling before they halt the target is met; with "
           "every process on one vCPU it was met in one run and missed in another "
           "(docs/latency.md). Answering on a thread that waits in "
           "the queryable's channel, instead of in the service loop, measured the same"),
    Target("replay minibatch sample p99 / bare zenoh-python queryable p99",
           "replay.sample_p99_ms / replay.floor_sample_p99_ms",
           lambda r: r["replay"]["sample_p99_ms"] / r["replay"]["floor_sample_p99_ms"], "<=", 2.0,
           "the replay service's own work on top of the same query: its loop waking, the draw of "
           "32 and putting the reply together from stored wire bytes, and the querier decoding "
           "and validating 32 transitions"),
    Target("an agent's store-and-sample request p99 (ms)",
           "replay.after_insert_p99_ms", lambda r: r["replay"]["after_insert_p99_ms"], "<=", 1.0,
           "one round trip that carries the step's transition: the sample's cost plus decoding, "
           "storing and appending that transition to the segment log"),
    Target("logger / raw mcap messages per s",
           "logger.msgs_per_s / logger.raw_mcap_msgs_per_s",
           lambda r: r["logger"]["msgs_per_s"] / r["logger"]["raw_mcap_msgs_per_s"], ">=", 0.9,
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
