"""EVT 3.0 codec: word-level semantics, round trips (hypothesis), streaming == whole buffer."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from evlc_ros.events import (
    EVENT_DTYPE,
    TRIGGER_DTYPE,
    Evt3Decoder,
    Evt3Encoder,
    Evt3Error,
    canonical_order,
    decode_evt3,
    encode_evt3,
    make_events,
    make_triggers,
)
from evlc_ros.events.evt3 import (
    ADDR_X,
    ADDR_Y,
    CONTINUED_4,
    CONTINUED_12,
    EXT_TRIGGER,
    OTHERS,
    TIME_HIGH,
    TIME_LOW,
    VECT_8,
    VECT_12,
    VECT_BASE_X,
)
from evlc_ros.events.synthetic import dense_stream


def w(code: int, payload: int) -> int:
    return (code << 12) | payload


def words(*ws: int) -> bytes:
    return np.array(ws, dtype='<u2').tobytes()


def time_words(t: int) -> list[int]:
    return [w(TIME_HIGH, (t >> 12) & 0xFFF), w(TIME_LOW, t & 0xFFF)]


def decode_split(data: bytes, cuts: list[int], **kw: int) -> tuple[np.ndarray, np.ndarray]:
    dec = Evt3Decoder(kw.get('width'), kw.get('height'))
    evs, trs = [], []
    prev = 0
    for c in [*sorted(cuts), len(data)]:
        ev, tr = dec.feed(data[prev:c])
        evs.append(ev)
        trs.append(tr)
        prev = c
    dec.finish()
    return np.concatenate(evs), np.concatenate(trs)


# ------------------------------------------------------------------------- word semantics


def test_single_events_and_time():
    data = words(
        *time_words(5000),
        w(ADDR_Y, 7),
        w(ADDR_X, (1 << 11) | 3),
        w(ADDR_X, 4),
        w(TIME_LOW, 5001 & 0xFFF),
        w(ADDR_X, 9),
    )
    ev, tr, stats = decode_evt3(data, 640, 480)
    assert ev.dtype == EVENT_DTYPE
    assert ev.tolist() == [(3, 7, 5000, 1), (4, 7, 5000, 0), (9, 7, 5001, 0)]
    assert tr.size == 0
    assert stats.words == 7
    assert stats.events_on == 1
    assert stats.events_off == 2


def test_vector_words():
    data = words(
        *time_words(100),
        w(ADDR_Y, 2),
        w(VECT_BASE_X, (1 << 11) | 10),
        w(VECT_12, 0b1000_0000_0101),  # x = 10, 12, 21
        w(VECT_8, 0b1000_0001),  # base is now 22: x = 22, 29
        w(VECT_BASE_X, 0 | 600),
        w(VECT_12, 0b11),  # OFF x = 600, 601
    )
    ev, _, _ = decode_evt3(data, 640, 480)
    assert ev['x'].tolist() == [10, 12, 21, 22, 29, 600, 601]
    assert ev['p'].tolist() == [1, 1, 1, 1, 1, 0, 0]
    assert set(ev['y'].tolist()) == {2}
    assert set(ev['t'].tolist()) == {100}


def test_triggers():
    data = words(*time_words(77), w(EXT_TRIGGER, (3 << 8) | 1), w(EXT_TRIGGER, 0))
    _, tr, stats = decode_evt3(data)
    assert tr.dtype == TRIGGER_DTYPE
    assert tr.tolist() == [(77, 1, 3), (77, 0, 0)]
    assert stats.triggers == 2


def test_words_before_time_are_dropped_and_counted():
    data = words(
        w(ADDR_Y, 1),
        w(ADDR_X, 5),
        w(EXT_TRIGGER, 1),
        w(TIME_LOW, 3),  # low before any high: time still unknown
        w(TIME_HIGH, 1),
        w(ADDR_X, 6),  # high without low yet: still invalid
        w(TIME_LOW, 2),
        w(ADDR_X, 7),  # row 1 was kept from before the time
    )
    ev, tr, stats = decode_evt3(data, 640, 480)
    assert ev.tolist() == [(7, 1, 4096 + 2, 0)]
    assert tr.size == 0
    assert stats.before_time == 4


def test_event_before_any_row_is_dropped():
    ev, _, stats = decode_evt3(words(*time_words(1), w(ADDR_X, 5), w(ADDR_Y, 3), w(ADDR_X, 5)))
    assert ev.tolist() == [(5, 3, 1, 0)]
    assert stats.no_y == 1


def test_unknown_and_housekeeping_words_are_skipped_and_counted():
    data = words(
        *time_words(1),
        w(ADDR_Y, 0),
        w(0x1, 0x123),
        w(0x9, 0),
        w(0xD, 5),
        w(OTHERS, 0x19),
        w(CONTINUED_12, 0xABC),
        w(CONTINUED_4, 0x3),
        w(ADDR_X, 1),
    )
    ev, _, stats = decode_evt3(data, 640, 480)
    assert ev.tolist() == [(1, 0, 1, 0)]
    assert stats.unknown == 3
    assert stats.unknown_by_code == {0x1: 1, 0x9: 1, 0xD: 1}
    assert stats.others == 1
    assert stats.continued == 2
    assert stats.skipped_words == 6


def test_out_of_sensor_events_are_dropped_and_counted():
    data = words(
        *time_words(1),
        w(ADDR_Y, 10),
        w(ADDR_X, 639),
        w(ADDR_X, 640),
        w(VECT_BASE_X, 636),
        w(VECT_12, 0xFFF),  # 636..647: 4 inside
        w(ADDR_Y, 480),
        w(ADDR_X, 5),
    )
    ev, _, stats = decode_evt3(data, 640, 480)
    assert ev['x'].tolist() == [639, 636, 637, 638, 639]
    assert stats.out_of_sensor == 1 + 8 + 1
    # with no geometry only the 11-bit limit applies
    ev, _, stats = decode_evt3(data)
    assert ev.size == 15
    assert stats.out_of_sensor == 0


def test_vector_without_base_is_counted():
    ev, _, stats = decode_evt3(words(*time_words(1), w(ADDR_Y, 0), w(VECT_12, 0xFFF)))
    assert ev.size == 0
    assert stats.no_base_x == 1


def test_rollover_and_tolerated_glitch():
    data = words(
        w(TIME_HIGH, 0xFFE),
        w(TIME_LOW, 5),
        w(ADDR_Y, 0),
        w(ADDR_X, 1),
        w(TIME_HIGH, 0xFF9),  # back by 5 units: a glitch, not a rollover
        w(TIME_LOW, 5),
        w(ADDR_X, 2),
        w(TIME_HIGH, 0x001),  # back by a lot: rollover
        w(TIME_LOW, 6),
        w(ADDR_X, 3),
    )
    ev, _, stats = decode_evt3(data)
    assert ev['t'].tolist() == [0xFFE005, 0xFF9005, (1 << 24) + 0x1006]
    assert stats.rollovers == 1
    assert stats.time_backwards == 1


def test_truncated_word_is_counted_at_finish():
    data = words(*time_words(1), w(ADDR_Y, 0), w(ADDR_X, 1)) + b'\x05'
    dec = Evt3Decoder()
    ev, _ = dec.feed(data)
    assert ev.size == 1
    assert dec.finish().truncated_bytes == 1


def test_big_endian_is_honoured():
    ev = make_events([1, 2, 300], [5, 5, 6], [10, 10, 20], [1, 0, 1])
    be = encode_evt3(ev, is_bigendian=True)
    le = encode_evt3(ev)
    assert be != le
    assert np.array_equal(decode_evt3(be, is_bigendian=True)[0], canonical_order(ev))

    class Packet:
        encoding = 'evt3'
        width, height = 1280, 720
        is_bigendian = True
        events = be

    assert np.array_equal(Evt3Decoder().feed(Packet()).events, canonical_order(ev))


@pytest.mark.parametrize('encoding', ['libcaer_cmp', 'evt2', 'mono', ''])
def test_other_encodings_are_refused(encoding: str):
    class Packet:
        width, height = 640, 480
        is_bigendian = False
        events = b'\x00\x00'

    Packet.encoding = encoding  # type: ignore[attr-defined]
    with pytest.raises(Evt3Error, match='unsupported event encoding'):
        Evt3Decoder().feed(Packet())


def test_any_buffer_type():
    ev = dense_stream(500, seed=3)
    data = encode_evt3(ev)
    ref = decode_evt3(data)[0]
    u16 = np.frombuffer(data, dtype='<u2')
    for buf in (bytearray(data), memoryview(data), np.frombuffer(data, np.uint8), u16):
        assert np.array_equal(decode_evt3(buf)[0], ref)
    # a buffer at an odd address is realigned, not misread
    odd = np.frombuffer(b'\x00' + data, np.uint8)[1:]
    assert np.array_equal(decode_evt3(odd)[0], ref)
    with pytest.raises(TypeError):
        Evt3Decoder().feed(12345)


def test_output_grows_for_vector_heavy_streams():
    # 12 events per word: far more events than the first output chunk holds
    vec = [w(VECT_BASE_X, 0)] + [w(VECT_12, 0xFFF)] * 100
    data = words(*time_words(1), w(ADDR_Y, 0), *(vec * 50), w(EXT_TRIGGER, 1) * 1)
    trig = words(*[w(EXT_TRIGGER, 1)] * 100)
    ev, tr, _stats = decode_evt3(data + trig)
    assert ev.size == 50 * 1200
    assert tr.size == 101


# --------------------------------------------------------------------------------- encoder


def test_encoder_uses_vectors_for_runs():
    x = np.arange(100, 132)
    ev = make_events(x, np.full(32, 4), np.full(32, 50), np.ones(32))
    ws = np.frombuffer(encode_evt3(ev), '<u2')
    codes = (ws >> 12).tolist()
    assert codes == [TIME_HIGH, TIME_LOW, ADDR_Y, VECT_BASE_X, VECT_12, VECT_12, VECT_8]
    single = np.frombuffer(encode_evt3(ev[:2]), '<u2') >> 12
    assert single.tolist() == [TIME_HIGH, TIME_LOW, ADDR_Y, ADDR_X, ADDR_X]


def test_encoder_writes_every_time_high_across_gaps():
    ev = make_events([1, 1], [1, 1], [0, 5 * 4096 + 3], [0, 0])
    ws = np.frombuffer(encode_evt3(ev), '<u2')
    highs = [int(v) & 0xFFF for v in ws if v >> 12 == TIME_HIGH]
    assert highs == [0, 1, 2, 3, 4, 5]


@pytest.mark.parametrize(
    ('x', 'y', 't', 'msg'),
    [
        ([1, 2], [0, 0], [5, 4], 'sorted'),
        ([1], [0], [-1], '>= 0'),
        ([1280], [0], [0], 'outside'),
        ([0], [720], [0], 'outside'),
    ],
)
def test_encoder_refuses_bad_input(x, y, t, msg):
    with pytest.raises(Evt3Error, match=msg):
        encode_evt3(make_events(x, y, t, [0] * len(x)))


def test_encoder_refuses_time_going_back_across_calls():
    enc = Evt3Encoder()
    enc.encode(make_events([1], [1], [100], [1]))
    with pytest.raises(Evt3Error, match='before the last'):
        enc.encode(make_events([1], [1], [99], [1]))


def test_streaming_encoder_equals_one_shot():
    ev = dense_stream(20_000, seed=5)
    tr = make_triggers(np.arange(0, 400, 7), np.arange(58) % 2, 1)
    whole = encode_evt3(ev, tr)
    enc = Evt3Encoder()
    parts = []
    for lo in range(0, 400, 50):
        sel_e = (ev['t'] >= lo) & (ev['t'] < lo + 50)
        sel_t = (tr['t'] >= lo) & (tr['t'] < lo + 50)
        parts.append(enc.encode(ev[sel_e], tr[sel_t]))
    assert b''.join(parts) == whole


def test_dense_stream_has_gen4_word_density():
    ev = dense_stream(200_000, seed=1)
    n_words = len(encode_evt3(ev)) // 2
    assert 1.3 < n_words / ev.size < 1.7


# ------------------------------------------------------------------------ property tests


@st.composite
def event_streams(
    draw: st.DrawFn, max_steps: int = 25, rollovers: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Events with row runs (vector words), gaps across TIME_HIGH rollovers, and triggers."""
    width, height = 1280, 720
    n_steps = draw(st.integers(1, max_steps))
    # a rollover gap costs 4096 TIME_HIGH words: the every-boundary test leaves it out
    long_gap = st.integers((1 << 24) - 5000, 1 << 25) if rollovers else st.integers(0, 3)
    t = draw(st.integers(0, (1 << 24) - 1))
    xs, ys, ts, ps = [], [], [], []
    trig = []
    for step in range(n_steps):
        t += (
            0
            if step == 0
            else draw(
                st.one_of(
                    st.integers(0, 3),
                    st.integers(4000, 9000),
                    long_gap,  # one or two rollovers
                )
            )
        )
        kind = draw(st.sampled_from(['run', 'single', 'trigger']))
        if kind == 'trigger':
            trig.append((t, draw(st.integers(0, 1)), draw(st.integers(0, 15))))
            continue
        y = draw(st.integers(0, height - 1))
        p = draw(st.integers(0, 1))
        if kind == 'run':
            x0 = draw(st.integers(0, width - 1))
            offs = draw(st.lists(st.integers(0, 40), min_size=1, max_size=40, unique=True))
            row = sorted({min(x0 + o, width - 1) for o in offs})
        else:
            row = [draw(st.integers(0, width - 1))]
        xs += row
        ys += [y] * len(row)
        ts += [t] * len(row)
        ps += [p] * len(row)
    ev = make_events(xs, ys, ts, ps)
    tr = make_triggers([a for a, _, _ in trig], [b for _, b, _ in trig], [c for _, _, c in trig])
    return ev, tr


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(event_streams())
def test_round_trip(stream):
    ev, tr = stream
    data = encode_evt3(ev, tr)
    dev, dtr, stats = decode_evt3(data, 1280, 720)
    assert np.array_equal(dev, canonical_order(ev))
    assert np.array_equal(dtr, tr)
    assert stats.skipped_words == 0
    assert stats.dropped_events == 0
    assert stats.time_backwards == 0


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(event_streams(max_steps=10, rollovers=False))
def test_split_at_every_word_boundary(stream):
    ev, tr = stream
    data = encode_evt3(ev, tr)
    whole = decode_evt3(data)
    assert len(data) < 2000
    for cut in range(0, len(data) + 1, 2):
        dev, dtr = decode_split(data, [cut])
        assert np.array_equal(dev, whole[0])
        assert np.array_equal(dtr, whole[1])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(event_streams(), st.lists(st.integers(0, 1 << 16), max_size=12))
def test_split_at_odd_byte_offsets(stream, raw_cuts):
    ev, tr = stream
    data = encode_evt3(ev, tr)
    cuts = [c % (len(data) + 1) for c in raw_cuts] + [1, len(data) - 1]
    dev, dtr = decode_split(data, cuts)
    assert np.array_equal(dev, canonical_order(ev))
    assert np.array_equal(dtr, tr)


def test_streaming_equals_whole_on_dense_stream():
    ev = dense_stream(100_000, seed=2)
    data = encode_evt3(ev)
    rng = np.random.default_rng(0)
    cuts = sorted(rng.integers(0, len(data), 200).tolist())
    dev, _ = decode_split(data, cuts)
    assert np.array_equal(dev, ev)  # dense_stream is already in canonical order


@pytest.mark.parametrize('polarity', [0, 1])
def test_polarity_filter_emits_one_polarity_and_counts_the_other(polarity: int) -> None:
    ev = dense_stream(100_000, seed=3)  # vectors and single events of both polarities
    data = encode_evt3(ev)
    dec = Evt3Decoder(polarity=polarity)
    rng = np.random.default_rng(1)
    cuts = sorted(rng.integers(0, len(data), 50).tolist())
    parts = zip([0, *cuts], [*cuts, None], strict=True)
    got = np.concatenate([dec.feed(data[a:b]).events for a, b in parts])
    assert np.array_equal(got, ev[ev['p'] == polarity])
    st = dec.finish()
    assert st.filtered == np.count_nonzero(ev['p'] != polarity)
    assert (st.events_on, st.events_off)[1 - polarity] == got.size
    assert (st.events_on, st.events_off)[polarity] == 0


def test_first_time_is_the_buffers_first_event_of_either_polarity() -> None:
    ev = make_events(x=[1, 2, 3], y=[0, 0, 0], t=[100, 150, 170], p=[0, 1, 1])
    dec = Evt3Decoder(polarity=1)
    assert dec.first_time is None
    out = dec.feed(encode_evt3(ev)).events
    assert out['t'].tolist() == [150, 170]
    assert dec.first_time == 100  # the OFF event's, though it was not emitted
    with pytest.raises(ValueError, match='polarity'):
        Evt3Decoder(polarity=2)
