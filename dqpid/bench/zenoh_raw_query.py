"""Zenoh's own floor for the replay sample bench: a bare zenoh-python queryable.

It answers every query with the same bytes, one encoded SampleReply of a minibatch of wire
transitions (prepared once), from a thread waiting in the queryable's channel: no store, no
draw, no codec, no DQPID layer. What a replay sample costs above it is ours (the draw, the
encoding, the decoding at the querier and the hand-overs between threads).

Run: `python -m dqpid.bench.zenoh_raw_query --listen EP --connect EP --key K
[--batch N]`; it answers until a query's payload is b"stop".
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import zenoh

from dqpid.bench.samples import SOURCE, wire_transitions
from dqpid.bus import open_session, zenoh_config
from dqpid.core.params import AgentParams
from dqpid.schemas.messages import SampleReply, encode_message

STOP = b"stop"


def reply_bytes(batch: int) -> bytes:
    """The encoded SampleReply a replay service sends for a minibatch of `batch`."""
    return encode_message(SampleReply(learner_id=SOURCE, transitions=tuple(
        wire_transitions(batch)), stored=AgentParams().replay_capacity))


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--key", required=True)
    p.add_argument("--batch", type=int, default=AgentParams().minibatch)
    args = p.parse_args(argv)
    reply = reply_bytes(args.batch)
    with open_session(zenoh_config("peer", [args.listen], [args.connect])) as session:
        queryable = session.declare_queryable(args.key, zenoh.handlers.FifoChannel(1024))
        while True:
            query = queryable.recv()
            payload = query.payload
            stopping = payload is not None and payload.to_bytes() == STOP
            query.reply(args.key, reply)
            query.drop()
            if stopping:
                return 0


if __name__ == "__main__":
    sys.exit(main())
