"""The agent's `Replay` port on the bus: one `replay/sample/<agent>` query per learning step.

`exchange(store, n, seed, cer)` is one round trip: the query carries the transition to store
and asks for the minibatch; the replay stores first and draws after, so the draw always sees
the learner's newest transition. Scope "own" therefore equals the learner's local buffer, and a
lockstep run is bit-identical to `dqpid sim`.

Invariants:
- The robot never waits for replay longer than `timeout_s`: an unreachable or failing replay
  means an empty batch, counted as "replay_skipped" (and the transition it carried as
  "replay_unstored"), said once in the log until the replay answers again.
- No query goes out for a step that stores nothing and needs no draw: with scope "own" in a
  fresh run, while this learner has stored at most a minibatch, the replay would answer empty
  (`dqpid.core.replay`), so a storing step then asks for n = 0 ("replay_not_needed").
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Literal

import zenoh

from dqpid import topics
from dqpid.bus import RejectCounter, Seal, request
from dqpid.core.observation import Transition as CoreTransition
from dqpid.errors import BusError
from dqpid.schemas.messages import SampleReply, SampleRequest, Transition

log = logging.getLogger("dqpid.agent")
COUNTERS = ("replay_skipped", "replay_samples", "replay_empty", "replay_not_needed",
            "replay_stored", "replay_unstored")


class BusReplay:
    """The replay service as this learner sees it."""

    def __init__(self, session: zenoh.Session, run: str, learner_id: str, *,
                 scope: Literal["own", "all"],
                 timeout_s: float, resumed: bool, counts: dict[str, int],
                 rejects: RejectCounter, seal: Seal | None = None) -> None:
        self.session, self.run, self.learner_id = session, run, learner_id
        self.seal = seal  # the replay takes only the run's own queries (dqpid.bus.seal)
        self.scope, self.timeout_s, self.resumed = scope, timeout_s, resumed
        self.counts, self.rejects = counts, rejects
        self.counts.update(dict.fromkeys(COUNTERS, 0))
        self.key = topics.replay_sample(run, learner_id)
        self.down = False  # the last request went unanswered (said once, in the log)

    def wait_until_answering(self, wait_s: float, stop: Callable[[], bool],
                             beat: Callable[[], None]) -> bool:
        """Probe the replay (a request that stores and draws nothing) until it answers or
        `wait_s` passes; False: learn without it until it does."""
        deadline = time.monotonic() + wait_s
        while not stop():
            beat()
            try:
                self.request(SampleRequest(learner_id=self.learner_id, n=0, seed=0,
                                           scope=self.scope))
                return True
            except BusError as exc:
                if time.monotonic() >= deadline:
                    log.warning("no replay service answers (%s); learning without it until "
                                "it does", exc)
                    self.down = True
                    return False
            time.sleep(0.1)
        return False

    def request(self, req: SampleRequest) -> SampleReply:
        return request(self.session, self.key, req, SampleReply, timeout_s=self.timeout_s,
                       seal=self.seal)

    def exchange(self, store: CoreTransition | None, n: int, seed: int, cer: bool
                 ) -> list[CoreTransition]:
        stores = () if store is None else (Transition.from_core(store),)
        self.counts["replay_stored"] += len(stores)  # by this process
        if self.scope == "own" and not self.resumed and self.counts["replay_stored"] <= n:
            self.counts["replay_not_needed"] += 1  # exact: the replay would answer empty
            if not stores:
                return []
            n = 0
        req = SampleRequest(learner_id=self.learner_id, n=n, seed=seed, scope=self.scope,
                            cer=cer, store=stores)
        try:
            reply = self.request(req)
        except BusError as exc:
            if not self.down:
                log.warning("replay unavailable, learning without a minibatch: %s", exc)
            self.down = True
            self.counts["replay_skipped"] += n > 0
            self.counts["replay_unstored"] += len(stores)
            return []
        if reply.learner_id != self.learner_id:
            self.rejects.add("replay_wrong_learner")
            self.counts["replay_skipped"] += 1
            return []
        if self.down:
            log.info("the replay service answers again (%d minibatches skipped so far)",
                     self.counts["replay_skipped"])
            self.down = False
        if n == 0:
            return []
        self.counts["replay_samples"] += 1
        if not reply.transitions:  # fewer than a minibatch stored there yet
            self.counts["replay_empty"] += 1
        log.debug("sample seed %d -> %s", seed, [t.seq for t in reply.transitions])
        return [t.to_core() for t in reply.transitions]

    def use(self, minibatch: int, learn_gate: bool) -> str:
        """How replay served this learner (a gated learner may store too little to draw)."""
        c = self.counts
        drawn = c["replay_samples"] - c["replay_empty"]
        stored = c["replay_stored"]
        text = f"replay: {stored} transitions stored, {drawn} minibatches drawn"
        if c["replay_empty"]:
            text += (f", {c['replay_empty']} requests answered empty (the replay held no more "
                     f"than {minibatch} transitions of the scope asked for)")
        if c["replay_skipped"]:
            text += (f", {c['replay_skipped']} steps learned without one (the replay did not "
                     "answer, or answered another learner)")
        if drawn == 0 and stored <= minibatch:
            text += (f"; none was needed: replay draws once more than {minibatch} are stored"
                     + (" (learn_gate stores only steps outside the settling band)"
                        if learn_gate else ""))
        return text
