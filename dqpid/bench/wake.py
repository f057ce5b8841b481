"""How much slower the same Python work runs right after its thread slept: the machine's
cost of waking, which every hop between services pays and a single process does not.

The work is a replay service's answer: draw a minibatch from a store of wire transitions and
put the reply's bytes together. It is timed back to back (caches and predictors hot) and after
a short sleep like a service's wait for its next message. The closer the ratio is to 1, the
less a hop between services costs beyond the transport itself; on the shared virtual machine
of docs/benchmarks.md the work after a wait runs about 1.4 times slower, and a replay request
inside the service, which waits longer, found its draw about four times slower than the same
draw back to back.
"""

from __future__ import annotations

import time

from dqpid.bench.samples import SOURCE, wire_transitions
from dqpid.bench.stats import percentile
from dqpid.core.params import AgentParams
from dqpid.schemas.messages import EncodedSampleReply, encode_message
from dqpid.services.replay.store import ReplayStore

SLEEP_S = 0.0004  # about one hop of a lockstep exchange
BLOCK = 20  # calls per block of each kind


def bench_wake(repeats: int, stored: int = 10_000) -> dict[str, float]:
    """Median µs of the work back to back and after a SLEEP_S sleep, and their ratio."""
    n = AgentParams().minibatch
    store = ReplayStore(stored, stored)
    for key, t in enumerate(wire_transitions(stored)):
        store.add(t, key)

    def work(seed: int) -> float:
        t0 = time.perf_counter_ns()
        batch = store.sample_encoded(SOURCE, n, seed, "own", False)
        encode_message(EncodedSampleReply(learner_id=SOURCE, transitions=tuple(batch),
                                          stored=stored))
        return (time.perf_counter_ns() - t0) / 1e3

    hot, woken = [], []
    rounds = max(1, repeats // BLOCK)
    for r in range(rounds):  # alternating blocks, so a change of the machine's load hits both
        base = 2 * r * (BLOCK + 1)
        work(base)  # warms up; not counted
        hot += [work(base + 1 + i) for i in range(BLOCK)]
        for i in range(BLOCK):
            time.sleep(SLEEP_S)
            woken.append(work(base + BLOCK + 1 + i))
    h, w = percentile(hot, 50), percentile(woken, 50)
    return {"hot_us": h, "after_sleep_us": w, "ratio": w / h, "sleep_ms": SLEEP_S * 1e3}
