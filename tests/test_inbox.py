"""Inbox: the loop-side multiplexer over Zenoh channels, tested with plain Python sources."""

from __future__ import annotations

import queue
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

import pytest

from dqpid.bus import Inbox
from dqpid.bus import inbox as inbox_module
from dqpid.errors import BusError


class Source:
    """A poll function over a fixed list of items (`_SKIP` stands for a rejected sample)."""

    def __init__(self, items: Iterable[Any]) -> None:
        self.items = deque(items)
        self.polls = 0

    def __call__(self) -> Any:
        self.polls += 1
        return self.items.popleft() if self.items else None


def test_items_of_one_source_keep_their_order_and_skips_are_dropped() -> None:
    inbox = Inbox()
    inbox.attach(Source([1, inbox_module._SKIP, 2, inbox_module._SKIP, inbox_module._SKIP, 3]))
    assert [inbox.get(timeout=1.0) for _ in range(3)] == [1, 2, 3]
    assert inbox.empty()


def test_sources_take_turns_so_a_flood_does_not_starve_another() -> None:
    inbox = Inbox()
    flood, quiet = Source(f"f{i}" for i in range(1000)), Source(["q0", "q1"])
    inbox.attach(flood)
    inbox.attach(quiet)
    first = [inbox.get(timeout=1.0) for _ in range(2 * inbox_module.STREAM_BURST + 2)]
    assert {"q0", "q1"} <= set(first)  # within two passes, not after the whole flood


def test_get_times_out_with_queue_empty_and_get_nowait_does_not_wait() -> None:
    inbox = Inbox()
    src = Source([])
    inbox.attach(src)
    t0 = time.monotonic()
    with pytest.raises(queue.Empty):
        inbox.get(timeout=0.05)
    assert time.monotonic() - t0 >= 0.05
    assert src.polls > 1  # it kept looking while it waited
    with pytest.raises(queue.Empty):
        inbox.get_nowait()


def test_an_item_arriving_while_waiting_is_returned() -> None:
    inbox = Inbox()
    src = Source([])
    inbox.attach(src)
    arrive_at = time.monotonic() + 0.05

    def late() -> Any:
        return "late" if time.monotonic() >= arrive_at and src.polls < 10**6 else None

    inbox.attach(late)
    inbox.detach(src)
    assert inbox.get(timeout=5.0) == "late"


def test_empty_and_drain_keep_what_they_looked_at() -> None:
    inbox = Inbox()
    inbox.attach(Source(["a", "b"]))
    inbox.attach(Source(["c"]))
    assert not inbox.empty()  # looking took an item out of its channel: it is held, not lost
    assert sorted(inbox.drain()) == ["a", "b", "c"]
    assert inbox.empty()
    with pytest.raises(queue.Empty):
        inbox.get(block=False)


def test_a_detached_source_is_no_longer_polled() -> None:
    inbox = Inbox()
    src = Source(["x"])
    inbox.attach(src)
    inbox.detach(src)
    assert inbox.empty()
    assert src.polls == 0


def test_a_pushed_sample_wakes_a_waiting_get_and_is_converted_in_the_loop() -> None:
    import threading

    inbox = Inbox()
    inbox.attach(Source([]))  # a quiet stream: the wait naps, the push must cut it short
    converted_on: list[str] = []

    def convert(raw: Any) -> Any:
        converted_on.append(threading.current_thread().name)
        return inbox_module._SKIP if raw == "bad" else raw.upper()

    def pusher() -> None:
        time.sleep(0.05)
        inbox.push(convert, "bad")
        inbox.push(convert, "ok")

    t = threading.Thread(target=pusher, name="zenoh-like")
    t.start()
    assert inbox.get(timeout=5.0) == "OK"
    t.join()
    assert converted_on == [threading.current_thread().name] * 2  # decoded by the consumer


def test_pushed_samples_go_before_a_streams_backlog() -> None:
    inbox = Inbox()
    inbox.attach(Source(f"s{i}" for i in range(100)))
    for i in range(3):
        inbox.push(lambda raw: raw, f"p{i}")
    first = [inbox.get(timeout=1.0) for _ in range(3)]
    assert first == ["p0", "p1", "p2"]  # pushed (latency-critical) samples go first
    rest = [inbox.get(timeout=1.0) for _ in range(100)]
    assert rest == [f"s{i}" for i in range(100)]


class Waited:
    """A blocking source over a queue.Queue: `ring` puts the bell's skip marker."""

    def __init__(self) -> None:
        self.q: queue.Queue[Any] = queue.Queue()
        self.blocks = 0
        self.rings = 0

    def poll(self) -> Any:
        try:
            return self.q.get_nowait()
        except queue.Empty:
            return None

    def block(self) -> Any:
        self.blocks += 1
        return self.q.get(timeout=10.0)  # a lost bell fails the test instead of hanging it

    def ring(self) -> None:
        self.rings += 1
        self.q.put(inbox_module._SKIP)


def test_a_blocking_source_is_waited_in_and_its_items_come_in_order() -> None:
    import threading

    inbox, src = Inbox(), Waited()
    inbox.attach_blocking(src)
    threading.Timer(0.05, lambda: [src.q.put(x) for x in ("a", inbox_module._SKIP, "b")]).start()
    assert [inbox.get(timeout=5.0), inbox.get(timeout=5.0)] == ["a", "b"]
    assert src.blocks >= 1 and src.rings == 0  # woken by the item itself, not by the bell
    inbox.detach_blocking(src)


def test_the_bell_ends_a_blocking_wait_on_timeout_and_on_a_pushed_sample() -> None:
    import threading

    inbox, src = Inbox(), Waited()
    inbox.attach_blocking(src)
    t0 = time.monotonic()
    with pytest.raises(queue.Empty):
        inbox.get(timeout=0.1)
    assert 0.1 <= time.monotonic() - t0 < 5.0 and src.rings == 1
    threading.Timer(0.05, lambda: inbox.push(lambda raw: raw, "pushed")).start()
    assert inbox.get(timeout=5.0) == "pushed"
    assert src.rings == 2
    # A bell that rang after the wait ended is a skip the next pass drops.
    src.q.put(inbox_module._SKIP)
    src.q.put("late")
    assert inbox.get(timeout=5.0) == "late"
    inbox.detach_blocking(src)


def test_waits_with_the_same_timeout_do_not_wake_the_bell_each_time() -> None:
    import threading

    class Counting(threading.Condition):
        notified = 0

        def notify_all(self) -> None:
            Counting.notified += 1
            super().notify_all()

    inbox, src = Inbox(), Waited()
    inbox._wake = Counting(threading.Lock())  # before the bell starts: it waits on this one

    def feed() -> None:
        for i in range(40):
            time.sleep(0.002)
            src.q.put(i)

    inbox.attach_blocking(src)
    threading.Thread(target=feed, daemon=True).start()
    assert [inbox.get(timeout=5.0) for _ in range(40)] == list(range(40))
    # The first wait woke the bell (it slept without a deadline); later waits had later
    # deadlines, which it reads when it wakes by itself.
    assert Counting.notified <= 1 and src.blocks > 10 and src.rings == 0
    inbox.detach_blocking(src)


def test_a_shorter_timeout_after_a_longer_one_still_ends_on_time() -> None:
    import threading

    inbox, src = Inbox(), Waited()
    inbox.attach_blocking(src)
    threading.Timer(0.05, src.q.put, args=("x",)).start()
    assert inbox.get(timeout=30.0) == "x"  # the bell now sleeps toward that 30 s deadline
    t0 = time.monotonic()
    with pytest.raises(queue.Empty):
        inbox.get(timeout=0.1)
    assert 0.1 <= time.monotonic() - t0 < 2.0 and src.rings == 1
    inbox.detach_blocking(src)


def test_a_blocking_source_excludes_streams_and_a_second_one() -> None:
    inbox = Inbox()
    inbox.attach_blocking(src := Waited())
    with pytest.raises(BusError, match="one blocking source"):
        inbox.attach_blocking(Waited())
    with pytest.raises(BusError, match="no streams"):
        inbox.attach(Source([]))
    inbox.detach_blocking(src)
    inbox.attach(Source(["s"]))  # detached: streams are fine again
    assert inbox.get(timeout=1.0) == "s"
