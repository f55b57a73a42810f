"""The line code: symbols, intervals, schedules, and the committed protocol vectors."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evlc_ros.link.frame import Frame, FrameFormat, pack, unpack
from evlc_ros.link.linecode import (
    SYNC_UNITS,
    LineCode,
    bytes_to_symbols,
    edge_schedule,
    frame_duration_us,
    frame_units,
    quantize_intervals,
    symbols_to_bytes,
)
from evlc_ros.link.vectors import TEST_KEY, build, load
from evlc_ros.swing.layout import SwingMessage


@given(st.binary(max_size=300))
def test_symbols_round_trip(data: bytes) -> None:
    sym = bytes_to_symbols(data)
    assert sym.size == 4 * len(data)
    assert sym.max(initial=0) <= 3
    assert symbols_to_bytes(sym) == data


def test_symbol_order_is_msb_first() -> None:
    assert bytes_to_symbols(b'\x1b').tolist() == [0, 1, 2, 3]
    assert frame_units(b'\x1b').tolist() == [SYNC_UNITS, 2, 3, 4, 5]


@settings(max_examples=50, deadline=None)
@given(data=st.binary(min_size=1, max_size=40), period=st.sampled_from([50, 100, 250, 4000]))
def test_schedule_rises_carry_the_symbols(data: bytes, period: int) -> None:
    code = LineCode(period)
    s = edge_schedule([data], code, t0_us=1234, repeat=3)
    rises = s.t_us[s.level == 1]
    falls = s.t_us[s.level == 0]
    assert np.all(np.diff(s.t_us) > 0)
    assert np.all(falls - rises == period)
    units = np.diff(rises) // period
    assert np.all(np.diff(rises) % period == 0)
    one = frame_units(data)
    assert units.tolist() == np.tile(one, 3).tolist()
    assert s.frame_ends_us.tolist() == [
        1234 + k * frame_duration_us(data, code) for k in (1, 2, 3)
    ]


def test_quantize_intervals() -> None:
    q = quantize_intervals([200, 270, 330, 400, 570, 600, 630, 640, 700, 150], 100, tolerance=0.35)
    assert q.tolist() == [2, 3, 3, 4, 6, 6, 6, -1, -1, -1]


def test_line_code_refuses_bad_timing() -> None:
    with pytest.raises(ValueError, match='base period'):
        LineCode(5)
    with pytest.raises(ValueError, match='pulse'):
        LineCode(100, pulse_us=200)


def test_committed_vectors_are_what_the_encoder_makes() -> None:
    assert build() == load()


def test_vectors_decode_back_to_their_fields() -> None:
    for case in load()['cases']:
        f = case['fields']
        frame = unpack(bytes.fromhex(case['bytes_hex']), FrameFormat(f['id_bytes']), TEST_KEY)
        assert (frame.sender, frame.seq, frame.data.hex()) == (
            f['sender'],
            f['seq'],
            f['data_hex'],
        )
        assert frame.authenticated == f['authenticated']
        if f['swing'] is None:
            assert frame.swing is None
        else:
            assert frame.swing == SwingMessage(
                f['swing']['angle_deg'], f['swing']['landmark_bits'], f['swing']['robot_bits']
            )
        sched = case['schedule']
        rises = np.array(sched['t_us'])[np.array(sched['level']) == 1]
        units = (np.diff(rises) // case['base_period_us']).tolist()
        assert units[0] == SYNC_UNITS
        assert ''.join(str(u - 2) for u in units[1:]) == case['symbols']


def test_hand_computed_vector() -> None:
    # Header 0x21, sender 3, seq 0x0201, Swing payload (95 << 20 | 0b101 << 16 | 0b10).
    raw = pack(Frame(3, 513, SwingMessage(95.0, 0b101, 0b10)))
    assert raw[:8].hex() == '2103020105f50002'
    assert bytes_to_symbols(raw[:1]).tolist() == [0, 2, 0, 1]
