"""The agent's `Replay` port on the bus: ReplayInsert puts and `replay/sample` queries.

`exchange(store, n, seed, cer)` publishes the stored transition (BLOCK, so it is never dropped)
and asks for a minibatch with `min_seq` = the newest seq this learner stored, so the replay
answers only once that insert has landed (the put and the query take different routes). That
keeps scope "own" identical to the learner's local buffer, hence a lockstep run bit-identical to
`dqpid sim`.

Invariants:
- The robot never waits for replay longer than `timeout_s`: an unreachable or failing replay
  means an empty batch, counted as "replay_skipped", and said once in the log until it answers.
- With scope "own" in a fresh run, no query is sent while this learner has stored at most a
  minibatch: the replay draws nothing until it holds more (`dqpid.core.replay`), so the answer
  is known ("replay_not_needed").
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable

import zenoh

from dqpid import topics
from dqpid.bus import Publisher, RejectCounter, request
from dqpid.core.observation import Transition as CoreTransition
from dqpid.errors import BusError
from dqpid.schemas.messages import ReplayInsert, SampleReply, SampleRequest, Transition

log = logging.getLogger("dqpid.agent")
COUNTERS = ("replay_skipped", "replay_samples", "replay_empty", "replay_not_needed")


class BusReplay:
    """The replay service as this learner sees it."""

    def __init__(self, session: zenoh.Session, run: str, learner_id: str, *, scope: str,
                 timeout_s: float, resumed: bool, counts: dict[str, int],
                 rejects: RejectCounter) -> None:
        self.session, self.run, self.learner_id = session, run, learner_id
        self.scope, self.timeout_s, self.resumed = scope, timeout_s, resumed
        self.counts, self.rejects = counts, rejects
        self.counts.update(dict.fromkeys(COUNTERS, 0))
        self.insert_pub = Publisher(session, topics.replay_insert(run, learner_id))
        self.inserted = 0  # transitions this process stored
        self.last_stored_seq = -1
        self.down = False  # the last request went unanswered (said once, in the log)

    def close(self) -> None:
        self.insert_pub.close()

    def wait_until_answering(self, wait_s: float, stop: Callable[[], bool],
                             beat: Callable[[], None]) -> bool:
        """Probe `replay/sample` until the replay answers (or `wait_s` passes).

        The first ReplayInsert must not be published before this session knows the replay's
        subscription (a put nobody is known to want is dropped, and scope "own" would then
        differ from the local buffer). The replay declares that subscription before its
        queryable, over the same link, so an answered probe means the insert route exists.
        """
        probe = SampleRequest(learner_id=self.learner_id, n=0, seed=0, scope=self.scope)
        deadline = time.monotonic() + wait_s
        while not stop():
            beat()
            try:
                request(self.session, topics.replay_sample(self.run), probe, SampleReply,
                        timeout_s=self.timeout_s)
                return True
            except BusError as exc:
                if time.monotonic() >= deadline:
                    log.warning("no replay service answers (%s); learning without it until "
                                "it does", exc)
                    self.down = True
                    return False
            time.sleep(0.1)
        return False

    def exchange(self, store: CoreTransition | None, n: int, seed: int, cer: bool
                 ) -> list[CoreTransition]:
        if store is not None:
            self.insert_pub.put(ReplayInsert(source=self.learner_id,
                                             transitions=(Transition.from_core(store),)))
            self.last_stored_seq = store.seq
            self.inserted += 1
        if self.scope == "own" and not self.resumed and self.inserted <= n:
            self.counts["replay_not_needed"] += 1  # exact: the replay would answer empty
            return []
        return self.sample(n, seed, cer)

    def sample(self, n: int, seed: int, cer: bool) -> list[CoreTransition]:
        req = SampleRequest(learner_id=self.learner_id, n=n, seed=seed, scope=self.scope,
                            min_seq=self.last_stored_seq, cer=cer)
        try:
            reply = request(self.session, topics.replay_sample(self.run), req, SampleReply,
                            timeout_s=self.timeout_s)
        except BusError as exc:
            if not self.down:
                log.warning("replay unavailable, learning without a minibatch: %s", exc)
            self.down = True
            self.counts["replay_skipped"] += 1
            # The replay may have lost that insert (killed before it persisted it, or it went
            # out before a restarted replay subscribed): waiting for it again would stall
            # every later step by the full timeout until the next stored transition.
            self.last_stored_seq = -1
            return []
        if reply.learner_id != self.learner_id:
            self.rejects.add("replay_wrong_learner")
            self.counts["replay_skipped"] += 1
            return []
        if self.down:
            log.info("the replay service answers again (%d minibatches skipped so far)",
                     self.counts["replay_skipped"])
            self.down = False
        self.counts["replay_samples"] += 1
        if not reply.transitions:  # fewer than a minibatch stored there yet
            self.counts["replay_empty"] += 1
        log.debug("sample seed %d min_seq %d -> %s", seed, self.last_stored_seq,
                  [t.seq for t in reply.transitions])
        return [t.to_core() for t in reply.transitions]

    def use(self, minibatch: int, learn_gate: bool) -> str:
        """How replay served this learner (a gated learner may store too little to draw)."""
        c = self.counts
        drawn = c["replay_samples"] - c["replay_empty"]
        text = f"replay: {self.inserted} transitions stored, {drawn} minibatches drawn"
        if c["replay_empty"]:
            text += (f", {c['replay_empty']} requests answered empty (the replay held no more "
                     f"than {minibatch} transitions of the scope asked for)")
        if c["replay_skipped"]:
            text += (f", {c['replay_skipped']} steps learned without one (the replay did not "
                     "answer, or answered another learner)")
        if drawn == 0 and self.inserted <= minibatch:
            text += (f"; none was needed: replay draws once more than {minibatch} are stored"
                     + (" (learn_gate stores only steps outside the settling band)"
                        if learn_gate else ""))
        return text
