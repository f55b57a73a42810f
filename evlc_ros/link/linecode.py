"""The line code, version 1: 4-ary rising-edge pulse-interval modulation (4-PIM).

Every symbol is one LED pulse: the LED turns on (a rising edge, seen as ON events), stays on
for ``pulse`` (one base period p by default) and turns off until the next rising edge. The
interval between consecutive rising edges carries the symbol:

    interval   2p    3p    4p    5p    6p
    meaning    00    01    10    11    SYNC (frame start)

Longer intervals are idle and reset a receiver. A frame is SYNC followed by its bytes, most
significant bit pair first (4 symbols per byte); a transmitter repeats its latest frame back
to back, so the rising edge that ends a frame's last symbol starts the next SYNC.

Why this code: it decodes from ON events alone (only rising edges carry time), from a single
pixel (one pixel sees every edge), and its decisions are spaced a whole period apart, which is
what sensor latency jitter eats; at 3.5p per 2 bits on average it carries 1.43x the bits of the
Metavision binary scheme (2p/3p, 2.5p per bit) with the same decision margin. See
docs/protocol.md for the measurement behind the choice.
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

LINE_CODE_VERSION = 1
BITS_PER_SYMBOL = 2
SYMBOLS_PER_BYTE = 8 // BITS_PER_SYMBOL
SYMBOL_OFFSET_UNITS = 2  # symbol v is an interval of (v + 2) periods
SYNC_UNITS = 6
MAX_UNITS = SYNC_UNITS
DEFAULT_BASE_PERIOD_US = 100
PAPER_BASE_PERIOD_US = 4000

I64 = npt.NDArray[np.int64]
U8 = npt.NDArray[np.uint8]


@dataclass(frozen=True, slots=True)
class LineCode:
    """Timing of the line code.

    Attributes:
        base_period_us: the base period p in microseconds (4000 in the paper, 100 by default).
        pulse_us: how long the LED stays on after each rising edge; None means one period.
    """

    base_period_us: int = DEFAULT_BASE_PERIOD_US
    pulse_us: int | None = None

    def __post_init__(self) -> None:
        if not 10 <= self.base_period_us <= 1_000_000:
            raise ValueError(f'base period must be 10 us .. 1 s, got {self.base_period_us}')
        if self.pulse_us is not None and not 1 <= self.pulse_us < 2 * self.base_period_us:
            raise ValueError('the pulse must end before the shortest interval (2 periods)')

    @property
    def pulse(self) -> int:
        """LED on-time after each rising edge, microseconds."""
        return self.base_period_us if self.pulse_us is None else self.pulse_us


@dataclass(frozen=True, slots=True)
class EdgeSchedule:
    """LED edges: ``t_us`` (int64, increasing) and ``level`` (uint8, 1 = on, 0 = off).

    Attributes:
        t_us: edge times in microseconds.
        level: level after each edge.
        frame_ends_us: time of the last rising edge of each frame played (the frame's last
            LED edge that carries information), one per frame instance.
    """

    t_us: I64
    level: U8
    frame_ends_us: I64

    def to_csv(self) -> str:
        """CSV with the header ``t_us,level``, one row per edge."""
        out = io.StringIO()
        writer = csv.writer(out, lineterminator='\n')
        writer.writerow(['t_us', 'level'])
        writer.writerows(zip(self.t_us.tolist(), self.level.tolist(), strict=True))
        return out.getvalue()

    def to_json(self) -> str:
        """JSON: ``{"t_us": [...], "level": [...], "frame_ends_us": [...]}``."""
        return json.dumps(
            {
                't_us': self.t_us.tolist(),
                'level': self.level.tolist(),
                'frame_ends_us': self.frame_ends_us.tolist(),
            }
        )


def bytes_to_symbols(data: bytes) -> U8:
    """Symbols (0..3) of ``data``, most significant bit pair of each byte first."""
    b = np.frombuffer(data, dtype=np.uint8)
    shifts = np.array([6, 4, 2, 0], dtype=np.uint8)
    return ((b[:, None] >> shifts[None, :]) & 3).astype(np.uint8).ravel()


def symbols_to_bytes(symbols: npt.ArrayLike) -> bytes:
    """Inverse of :func:`bytes_to_symbols`; the length must be a multiple of 4."""
    s = np.asarray(symbols, dtype=np.uint8)
    if s.size % SYMBOLS_PER_BYTE:
        raise ValueError('symbol count must be a multiple of 4')
    s = s.reshape(-1, SYMBOLS_PER_BYTE)
    return bytes((s[:, 0] << 6 | s[:, 1] << 4 | s[:, 2] << 2 | s[:, 3]).astype(np.uint8))


def frame_units(frame: bytes) -> I64:
    """Intervals between rising edges for one frame, in periods: SYNC then its symbols."""
    units = bytes_to_symbols(frame).astype(np.int64) + SYMBOL_OFFSET_UNITS
    return np.concatenate([np.array([SYNC_UNITS], dtype=np.int64), units])


def frame_duration_us(frame: bytes, code: LineCode = LineCode()) -> int:
    """How long one play of ``frame`` takes, from its SYNC's rising edge to its last one."""
    return int(frame_units(frame).sum()) * code.base_period_us


def edge_schedule(
    frames: Sequence[bytes], code: LineCode = LineCode(), t0_us: int = 0, repeat: int = 1
) -> EdgeSchedule:
    """LED edges that play ``frames`` in order, each ``repeat`` times, back to back.

    Args:
        frames: encoded frames (frame.pack).
        code: timing.
        t0_us: time of the first rising edge (the first SYNC's start).
        repeat: plays of each frame.

    Returns:
        The schedule, ending with the off edge of the last pulse.
    """
    if repeat < 1 or not frames:
        raise ValueError('need at least one frame and one play')
    plays = [frame_units(f) for f in frames for _ in range(repeat)]
    units = np.concatenate(plays)
    rises = t0_us + code.base_period_us * np.concatenate([[0], np.cumsum(units)])
    falls = rises + code.pulse
    t = np.empty(2 * rises.size, dtype=np.int64)
    t[0::2], t[1::2] = rises, falls
    level = np.tile(np.array([1, 0], dtype=np.uint8), rises.size)
    ends_idx = np.cumsum([p.size for p in plays])
    return EdgeSchedule(t, level, rises[ends_idx].astype(np.int64))


def quantize_intervals(
    intervals_us: npt.ArrayLike, base_period_us: float, tolerance: float = 0.35
) -> I64:
    """Intervals in periods: 2..6 where within ``tolerance`` periods of one, else -1.

    A receiver's decision rule; -1 (an interval no transmitter sends) resets it.
    """
    x = np.asarray(intervals_us, dtype=np.float64) / base_period_us
    units = np.rint(x).astype(np.int64)
    ok = (np.abs(x - units) <= tolerance) & (units >= SYMBOL_OFFSET_UNITS) & (units <= MAX_UNITS)
    return np.where(ok, units, -1)
