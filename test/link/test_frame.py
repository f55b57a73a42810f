"""Frames: round trips of every field, CRC-32C, MAC, replay window, and refusals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from evlc_ros.link.crc import CHECK_VALUE, crc32c
from evlc_ros.link.frame import (
    MAX_DATA_BYTES,
    Frame,
    FrameError,
    FrameFormat,
    ReplayWindow,
    frame_length,
    is_beacon,
    load_key,
    pack,
    unpack,
)
from evlc_ros.swing.layout import SwingMessage

KEY = bytes(range(32))

swing_st = st.builds(
    SwingMessage,
    angle_deg=st.integers(0, 180).map(float),
    landmarks=st.integers(0, 15),
    robots=st.integers(0, 2**16 - 1),
)


def test_crc32c_check_value_and_known_vectors() -> None:
    assert crc32c(b'123456789') == CHECK_VALUE == 0xE3069283
    assert crc32c(b'') == 0
    # RFC 3720 (iSCSI) B.4: 32 bytes of zeros, of 0xff, and an increasing sequence.
    assert crc32c(bytes(32)) == 0x8A9136AA
    assert crc32c(b'\xff' * 32) == 0x62A8AB43
    assert crc32c(bytes(range(32))) == 0x46DD794E


@settings(max_examples=300, deadline=None)
@given(
    sender=st.integers(0, 65535),
    seq=st.integers(0, 65535),
    swing=st.none() | swing_st,
    data=st.binary(max_size=MAX_DATA_BYTES),
    id_bytes=st.sampled_from([2, 3]),
    auth=st.booleans(),
)
def test_round_trip(
    sender: int, seq: int, swing: SwingMessage | None, data: bytes, id_bytes: int, auth: bool
) -> None:
    fmt = FrameFormat(id_bytes)
    frame = Frame(sender, seq, swing, data)
    raw = pack(frame, fmt, KEY if auth else None)
    assert frame_length(raw[:8], fmt) in (None, len(raw))
    assert frame_length(raw, fmt) == len(raw)
    back = unpack(raw, fmt, KEY)
    assert back == frame
    assert back.authenticated == auth


def test_beacon_is_eight_bytes() -> None:
    frame = Frame(2, 4100)
    raw = pack(frame)
    assert raw[:4] == bytes([0x20, 2, 0x10, 0x04])  # version 1, no auth, no payload
    assert len(raw) == 8
    assert frame_length(raw[:1]) == 8
    back = unpack(raw)
    assert back == frame
    assert back.beacon
    assert not Frame(2, 4100, None, b'x').beacon
    assert is_beacon(raw)
    assert is_beacon(pack(frame, key=KEY))  # with a MAC: header 0x30
    assert not is_beacon(pack(Frame(2, 4100, SwingMessage(1.0, 1))))
    assert not is_beacon(b'')


def test_swing_frame_is_twelve_bytes() -> None:
    raw = pack(Frame(3, 513, SwingMessage(95.0, 0b101, 0b10)))
    assert len(raw) == 12
    assert raw[0] == 0x21  # version 1, no auth, Swing payload
    assert raw[1:4] == bytes([3, 0x02, 0x01])


@pytest.mark.parametrize(
    ('frame', 'fmt'),
    [
        (Frame(256, 0, SwingMessage(0.0, 0)), FrameFormat(1)),
        (Frame(0, 65536, SwingMessage(0.0, 0)), FrameFormat(1)),
        (Frame(0, 0, None, bytes(256)), FrameFormat(1)),
    ],
)
def test_pack_refuses_what_does_not_fit(frame: Frame, fmt: FrameFormat) -> None:
    with pytest.raises(ValueError):  # noqa: PT011 (each case has its own message)
        pack(frame, fmt)


def test_every_single_bit_flip_is_caught() -> None:
    raw = pack(Frame(7, 1234, SwingMessage(42.0, 3, 5), b'hello'))
    for i in range(len(raw) * 8):
        bad = bytearray(raw)
        bad[i // 8] ^= 1 << (i % 8)
        with pytest.raises(FrameError):
            unpack(bytes(bad))


def test_random_candidates_are_refused_for_their_crc() -> None:
    rng = np.random.default_rng(5)
    reasons: dict[str, int] = {}
    for _ in range(2000):
        raw = rng.integers(0, 256, int(rng.integers(1, 40)), dtype=np.uint8).tobytes()
        with pytest.raises(FrameError) as info:
            unpack(raw)
        reasons[info.value.reason] = reasons.get(info.value.reason, 0) + 1
    assert set(reasons) <= {'crc', 'short', 'version', 'flags', 'length'}
    assert reasons.get('crc', 0) > 1000


def test_mac_is_checked_and_needs_the_key() -> None:
    raw = pack(Frame(1, 2, SwingMessage(10.0, 1)), key=KEY)
    with pytest.raises(FrameError, match='no_key'):
        unpack(raw)
    with pytest.raises(FrameError, match='mac'):
        unpack(raw, key=bytes(32))
    # A forger without the key who recomputes the CRC still fails the MAC.
    from evlc_ros.link.crc import crc32c as crc

    body = bytearray(raw[:-4])
    body[5] ^= 0x40  # change the payload
    forged = bytes(body) + crc(body).to_bytes(4, 'big')
    with pytest.raises(FrameError, match='mac'):
        unpack(forged, key=KEY)
    assert unpack(raw, key=KEY).authenticated


def test_unauthenticated_frame_passes_without_mac_flag() -> None:
    raw = pack(Frame(1, 2, SwingMessage(10.0, 1)))
    assert not unpack(raw, key=KEY).authenticated


def test_replay_window() -> None:
    w = ReplayWindow(size=8)
    assert w.check(1, 100)
    assert w.check(1, 100)  # the transmitter repeats its latest frame
    assert w.check(1, 103)
    assert w.check(1, 101)  # late but unseen, inside the window
    assert not w.check(1, 101)  # seen: a replay
    assert not w.check(1, 90)  # older than the window
    assert w.check(2, 90)  # senders are independent
    assert w.check(1, 65535 + 0) is False  # far behind across the wrap
    w2 = ReplayWindow(size=8)
    assert w2.check(1, 65534)
    assert w2.check(1, 1)  # ahead across the 16-bit wrap
    assert not w2.check(1, 65534)


def test_load_key(tmp_path: pytest.TempPathFactory) -> None:
    path = tmp_path / 'key'  # type: ignore[operator]
    path.write_text(KEY.hex() + '\n')
    assert load_key(path) == KEY
    path.write_bytes(KEY)
    assert load_key(path) == KEY
    path.write_bytes(b'short')
    with pytest.raises(ValueError, match='at least 16'):
        load_key(path)
