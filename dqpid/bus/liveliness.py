"""Liveliness: a service's token while it is alive, and watching who is."""

from __future__ import annotations

import threading
from collections.abc import Iterable

import zenoh

from dqpid import topics
from dqpid.bus.pubsub import _undeclare
from dqpid.errors import BusError


def declare_alive(
    session: zenoh.Session, run: str, service: str, service_id: str
) -> zenoh.LivelinessToken:
    """This service's liveliness token (alive while the session is; use it in a with-block)."""
    return session.liveliness().declare_token(topics.alive(run, service, service_id))


class LivelinessWatch:
    """Tracks which liveliness tokens under a key expression are alive (event-driven)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._alive: set[str] = set()
        self._changed = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(key_expr, self._on_sample,
                                                            history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(str(sample.key_expr))
            else:
                self._alive.discard(str(sample.key_expr))
            self._changed.notify_all()

    def alive(self) -> frozenset[str]:
        with self._changed:
            return frozenset(self._alive)

    def wait_for(self, keys: Iterable[str], timeout_s: float) -> frozenset[str]:
        """Wait until every key is alive; return the keys still missing (empty: all alive)."""
        wanted = frozenset(keys)
        with self._changed:
            self._changed.wait_for(lambda: wanted <= self._alive, timeout=timeout_s)
            return wanted - self._alive

    def close(self) -> None:
        _undeclare(self._sub)

    def __enter__(self) -> LivelinessWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_alive(session: zenoh.Session, run: str, keys: Iterable[str], timeout_s: float) -> None:
    """Block until every liveliness token in `keys` is alive; BusError naming the missing ones."""
    with LivelinessWatch(session, topics.alive_all(run)) as watch:
        missing = watch.wait_for(keys, timeout_s)
    if missing:
        raise BusError(f"not alive after {timeout_s} s: {sorted(missing)}")
