"""Zenoh's own floor for the round-trip bench: a bare zenoh-python echo between two processes.

The same bytes as the TCP echo (the encoded GainCommand in, the encoded StepResult out,
prepared once), but over Zenoh peers on loopback: a subscriber with a FifoChannel whose
`recv()` blocks, and a BLOCK publisher; no DQPID layer, no codec, no callback. What it costs
above the TCP echo is Zenoh and zenoh-python; what `dqpid.bus` costs above it is ours.

Run: `python -m dqpid.bench.zenoh_raw_echo --listen EP --connect EP --key-in K
--key-out K`; it echoes until it receives the payload b"stop".
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

import zenoh

from dqpid.bench.samples import step_result
from dqpid.bus import open_session, zenoh_config
from dqpid.schemas.messages import encode_message

STOP = b"stop"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--listen", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--key-in", required=True)
    p.add_argument("--key-out", required=True)
    args = p.parse_args(argv)
    reply = encode_message(step_result(1))
    with open_session(zenoh_config("peer", [args.listen], [args.connect])) as session:
        sub = session.declare_subscriber(args.key_in, zenoh.handlers.FifoChannel(1024))
        pub = session.declare_publisher(args.key_out,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        while True:
            if sub.recv().payload.to_bytes() == STOP:
                return 0
            pub.put(reply)


if __name__ == "__main__":
    sys.exit(main())
