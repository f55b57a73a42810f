"""The step timing (docs/loop.md, "Timing"): window lengths from the frames each window plays."""

from __future__ import annotations

import pytest

from evlc_ros.link.frame import Frame, pack
from evlc_ros.link.linecode import LineCode, edge_schedule
from evlc_ros.loop.step import (
    BEACON_FRAME_BYTES,
    SWING_FRAME_BYTES,
    StepTiming,
    frame_sizes,
    worst_frame_us,
)
from evlc_ros.swing.layout import SwingMessage


def _air_us(raw: bytes, period_us: int = 100) -> int:
    """One play's length: SYNC start to the rising edge that starts the next SYNC."""
    sched = edge_schedule([raw, raw], LineCode(period_us))
    return int(sched.frame_ends_us[0] - sched.t_us[0])


def test_each_window_holds_two_plays_of_its_own_frames() -> None:
    t = StepTiming()
    assert len(pack(Frame(1, 0))) == BEACON_FRAME_BYTES == 8
    assert len(pack(Frame(1, 0, SwingMessage(90.0, 7, 3)))) == SWING_FRAME_BYTES == 12
    assert t.identify_window_ns == 2 * 16_600_000 + 5_000_000  # two beacons + 5 ms
    assert t.exchange_window_ns == 2 * 24_600_000 + 5_000_000  # two state frames + 5 ms
    assert t.period_ns == 101_000_000 + 38_200_000 + 54_200_000 + 25_000_000
    ph = t.phases(0)
    assert (ph.identify_end - ph.sense, ph.exchange_end - ph.identify_end) == (
        38_200_000,
        54_200_000,
    )
    assert t.first_phases(0) == t.phases(0, 0)


@pytest.mark.parametrize('n_bytes', [BEACON_FRAME_BYTES, SWING_FRAME_BYTES])
def test_the_worst_case_bounds_every_frame_and_is_reached(n_bytes: int) -> None:
    # every symbol at its longest: bytes of 0xff (symbol 3, 5 periods each)
    assert _air_us(b'\xff' * n_bytes) == worst_frame_us(100, n_bytes)
    assert _air_us(pack(Frame(3, 65535))) <= worst_frame_us(100, BEACON_FRAME_BYTES)


def test_signed_frames_get_windows_for_their_mac() -> None:
    assert frame_sizes(False) == (SWING_FRAME_BYTES, BEACON_FRAME_BYTES)
    assert frame_sizes(True) == (SWING_FRAME_BYTES + 4, BEACON_FRAME_BYTES + 4)
    key = bytes(range(16))
    assert len(pack(Frame(1, 0), key=key)) == frame_sizes(True)[1]
    assert len(pack(Frame(1, 0, SwingMessage(1.0, 1)), key=key)) == frame_sizes(True)[0]
    f, b = frame_sizes(True)
    signed = StepTiming(frame_bytes=f, beacon_bytes=b)
    assert signed.identify_window_ns == 2 * worst_frame_us(100, b) * 1000 + 5_000_000
    with pytest.raises(ValueError, match='beacon_bytes'):
        StepTiming(beacon_bytes=20)
