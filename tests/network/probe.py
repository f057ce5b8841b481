"""A bus probe for the network tests: logs when liveliness tokens of a run come and go.

`python -m tests.network.probe --run RUN --connect ENDPOINT --out FILE` (started inside a test
host) writes one JSON line per liveliness change: {"wall_t_ns", "key", "alive"}. It shows
whether Zenoh closed a session during a partition (the token goes) and when it reconnected
(the token comes back). Stops on SIGTERM/SIGINT.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType
from typing import IO

import zenoh

from dqpid import topics
from dqpid.bus import open_session, zenoh_config


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.network.probe")
    p.add_argument("--run", required=True)
    p.add_argument("--connect", required=True)
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    lock = threading.Lock()
    with open(args.out, "a", encoding="utf-8") as out, \
            open_session(zenoh_config("peer", connect=[args.connect])) as session:

        def on_sample(sample: zenoh.Sample) -> None:
            write(out, lock, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        sub = session.liveliness().declare_subscriber(topics.alive_all(args.run), on_sample,
                                                      history=True)
        print("probe ready", flush=True)
        stop.wait()
        sub.undeclare()
    return 0


def write(out: IO[str], lock: threading.Lock, key: str, alive: bool) -> None:
    with lock:
        out.write(json.dumps({"wall_t_ns": time.time_ns(), "key": key, "alive": alive}) + "\n")
        out.flush()


if __name__ == "__main__":
    sys.exit(main())
