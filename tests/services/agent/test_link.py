"""LinkWatch: when an agent reports its plant lost and back (times passed in by hand)."""

from __future__ import annotations

from dqpid.services.agent.link import LinkWatch


def test_nothing_is_lost_before_the_start() -> None:
    watch = LinkWatch(stale_s=1.0)
    assert watch.check(100.0) is None and not watch.lost


def test_loss_reported_once_then_back_with_the_whole_silence() -> None:
    watch = LinkWatch(stale_s=1.0)
    watch.started(10.0)
    assert watch.check(11.0) is None  # exactly stale_s: not yet
    assert watch.check(11.5) == 1.5
    assert watch.lost
    assert watch.check(20.0) is None  # still the same loss
    assert watch.heard(24.0) == 14.0  # from the last StepResult (the start) to now
    assert not watch.lost
    assert watch.check(24.9) is None


def test_steady_results_never_report() -> None:
    watch = LinkWatch(stale_s=0.75)
    watch.started(0.0)
    for k in range(1, 20):
        assert watch.heard(0.25 * k) is None
        assert watch.check(0.25 * k + 0.7) is None


def test_started_twice_keeps_the_first_time() -> None:
    watch = LinkWatch(stale_s=1.0)
    watch.started(5.0)
    watch.started(9.0)
    assert watch.check(6.5) == 1.5
