"""The one reconnection rule of every device link (evlc_ros.hw.backoff)."""

from __future__ import annotations

import pytest

from evlc_ros.hw.backoff import Backoff


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_waits_double_to_the_cap_and_reset_on_success() -> None:
    clock = Clock()
    b = Backoff(0.1, 0.5, clock)
    assert b.ready()  # the first attempt is at once
    assert b.retry_in_s == 0.0
    waits = []
    for _ in range(5):
        b.failed()
        waits.append(b.retry_in_s)
        assert not b.ready()
        clock.t += b.retry_in_s
        assert b.ready()
    assert waits == pytest.approx([0.1, 0.2, 0.4, 0.5, 0.5])
    b.succeeded()
    b.failed()
    assert b.retry_in_s == pytest.approx(0.1)


def test_a_lost_connection_is_retried_after_the_shortest_wait() -> None:
    clock = Clock()
    b = Backoff(0.5, 8.0, clock)
    for _ in range(4):
        b.failed()
    assert b.wait_s == 8.0
    b.lost()  # it had worked, then broke: no long wait first
    assert b.retry_in_s == pytest.approx(0.5)
    clock.t += 0.5
    b.failed()
    assert b.retry_in_s == pytest.approx(1.0)


def test_refuses_an_empty_or_inverted_range() -> None:
    with pytest.raises(ValueError, match='min_s'):
        Backoff(0.0, 1.0)
    with pytest.raises(ValueError, match='min_s'):
        Backoff(2.0, 1.0)
