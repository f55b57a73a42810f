"""The shared observation / payload layout and its builder, on hand-made inputs."""

from __future__ import annotations

import numpy as np
import pytest

from evlc_ros.swing import layout as lay
from evlc_ros.swing.layout import (
    FRAME_SIZE,
    MESSAGE_SIZE,
    MESSAGES,
    OBS_SIZE,
    SIGHTINGS,
    Mode,
    ObservationHistory,
    Received,
    Sighting,
    SwingMessage,
    swing_frame,
)


def test_sizes_add_up() -> None:
    assert lay.OWN_SIZE == 4
    assert lay.MESSAGE_SIZE == 8
    assert FRAME_SIZE == 4 + 2 * 2 + 2 * 8 == 24
    assert OBS_SIZE == 6 * 24
    assert lay.PAYLOAD_BITS == 28
    assert lay.LAYOUT_VERSION == 3
    assert lay.LAYOUT_FRAMES == {1: 3, 3: 6}
    assert [lay.obs_size(v) for v in (1, 3)] == [72, OBS_SIZE]
    with pytest.raises(ValueError, match=r'unknown observation layout v2 \(known: v1, v3\)'):
        lay.obs_size(2)
    assert [lay.version_of_size(w) for w in (72, OBS_SIZE, 100, 0)] == [1, 3, None, None]
    # (policy's layout, observation's layout): older policies run on newer observations only
    assert [lay.reads(p, o) for p, o in ((1, 1), (1, 3), (3, 3), (3, 1))] == [1, 1, 1, 0]
    assert not any(lay.reads(p, o) for p, o in ((2, 3), (1, 2), ('1', 3), (True, 3), (None, 3)))


def test_older_layout_is_the_newest_frames() -> None:
    # A v1 policy on a robot that builds v3 reads the three newest frames: exactly the
    # observation a v1 robot would have built from the same frames.
    frames = [swing_frame('radio', 1, 10.0 * k, k % 8) for k in range(8)]
    v3 = lay.build_observation(frames)
    v1 = np.concatenate(frames[:-4:-1])
    assert np.array_equal(lay.observation_for(v3, 1), v1)
    assert np.array_equal(lay.observation_for(v3[None], 3), v3[None])
    assert np.array_equal(lay.observation_for(v1, 1), v1)
    with pytest.raises(ValueError, match='72 values are not an observation that holds layout v3'):
        lay.observation_for(v1, 3)
    with pytest.raises(ValueError, match='100 values'):
        lay.observation_for(np.zeros(100, np.float32), 1)


def test_payload_bits_round_trip_and_quantise() -> None:
    msg = SwingMessage(angle_deg=90.4, landmarks=0b101, robots=0b110)
    bits = msg.to_bits()
    assert bits == (90 << 20) | (0b101 << 16) | 0b110
    back = SwingMessage.from_bits(bits)
    assert back == SwingMessage(90.0, 0b101, 0b110)
    assert SwingMessage(179.6, 0).to_bits() >> 20 == 180
    assert SwingMessage(-3.0, 0).to_bits() >> 20 == 0


@pytest.mark.parametrize(
    'msg', [SwingMessage(10.0, 1 << 4), SwingMessage(10.0, 0, 1 << 16), SwingMessage(1.0, -1)]
)
def test_payload_rejects_out_of_range_fields(msg: SwingMessage) -> None:
    with pytest.raises(ValueError, match='out of range'):
        msg.to_bits()


def test_payload_rejects_impossible_angle() -> None:
    with pytest.raises(ValueError, match='angle'):
        SwingMessage.from_bits(200 << 20)
    with pytest.raises(ValueError, match='payload'):
        SwingMessage.from_bits(1 << 28)


def test_own_block() -> None:
    f = swing_frame('none', 0, 45.0, 0b110)
    assert f.dtype == np.float32
    assert f.shape == (FRAME_SIZE,)
    assert f[0] == pytest.approx(0.25)
    assert f[1:4].tolist() == [0.0, 1.0, 1.0]
    assert not f[4:].any()


def test_identifying_modes_put_slots_by_sender_id() -> None:
    # Robot 1's others are [0, 2]: robot 2 goes in slot 1 even when it is the only one.
    rec = [Received(SwingMessage(180.0, 0b001, 0b010), sender=2, bearing_deg=-20.0)]
    sight = [Sighting(-20.0, robot=2)]
    for mode in ('event-vlc', 'radio-id'):
        f = swing_frame(mode, 1, 0.0, 0, sight, rec)
        assert f[SIGHTINGS : SIGHTINGS + 2].tolist() == [0.0, 0.0]
        assert f[SIGHTINGS + 2 : SIGHTINGS + 4].tolist() == [1.0, -0.5]
        assert not f[MESSAGES : MESSAGES + MESSAGE_SIZE].any()
        slot = f[MESSAGES + MESSAGE_SIZE : MESSAGES + 2 * MESSAGE_SIZE].tolist()
        assert slot == [1.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0]


def test_radio_keeps_given_order_and_drops_identity() -> None:
    rec = [
        Received(SwingMessage(180.0, 0b100, 0b001), sender=2, bearing_deg=5.0),
        Received(SwingMessage(0.0, 0b001, 0b001), sender=0),
    ]
    f = swing_frame(Mode.RADIO, 1, 90.0, 0, (), rec)
    s0 = f[MESSAGES : MESSAGES + MESSAGE_SIZE].tolist()
    s1 = f[MESSAGES + MESSAGE_SIZE : MESSAGES + 2 * MESSAGE_SIZE].tolist()
    assert s0 == [1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]  # robot bits dropped
    assert s1 == [1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0]


def test_anonymous_sightings_sorted_left_first() -> None:
    sight = [Sighting(-30.0), Sighting(10.0)]
    f = swing_frame('none', 0, 90.0, 0, sight)
    assert f[SIGHTINGS : SIGHTINGS + 4].tolist() == [1.0, 0.25, 1.0, -0.75]


def test_none_ignores_messages() -> None:
    rec = [Received(SwingMessage(90.0, 0b111), sender=1)]
    assert not swing_frame('none', 0, 0.0, 0, (), rec)[MESSAGES:].any()


def test_message_angle_quantised_like_the_wire() -> None:
    exact = Received(SwingMessage(37.3, 0), sender=1)
    wire = Received(SwingMessage.from_bits(exact.message.to_bits()), sender=1)
    assert np.array_equal(
        swing_frame('radio-id', 0, 0.0, 0, (), [exact]),
        swing_frame('radio-id', 0, 0.0, 0, (), [wire]),
    )


def test_builder_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match='ID'):
        swing_frame('event-vlc', 0, 0.0, 0, [Sighting(0.0)])
    with pytest.raises(ValueError, match='ID'):
        swing_frame('radio-id', 0, 0.0, 0, (), [Received(SwingMessage(0.0, 0), sender=0)])
    with pytest.raises(ValueError, match='more'):
        swing_frame('radio', 0, 0.0, 0, [Sighting(0.0)] * 3)
    with pytest.raises(ValueError, match='not a valid Mode'):
        swing_frame('lidar', 0, 0.0, 0)


def test_history_newest_first_zero_padded() -> None:
    h = ObservationHistory()
    f1 = swing_frame('none', 0, 18.0, 1)
    obs = h.push(f1)
    assert obs.shape == (OBS_SIZE,)
    assert np.array_equal(obs[:FRAME_SIZE], f1)
    assert not obs[FRAME_SIZE:].any()
    later = [swing_frame('none', 0, a, 2) for a in (36.0, 54.0, 72.0, 90.0, 108.0, 126.0)]
    for f in later[:-1]:
        h.push(f)
    obs = h.push(later[-1])
    # HISTORY frames, newest first: f1 has dropped out
    assert np.array_equal(obs, np.concatenate(later[::-1]))
    assert lay.own_angle_of(obs) == pytest.approx(126.0)
    assert lay.own_angle_of(obs, step=5) == pytest.approx(36.0)
    assert lay.own_angle_of(obs, 2) == pytest.approx(90.0)
    assert np.array_equal(lay.build_observation([f1, *later]), obs)
    h.clear()
    assert not h.observation().any()
    with pytest.raises(ValueError, match='shape'):
        h.push(np.zeros(3, dtype=np.float32))


def test_obs_readers() -> None:
    rec = [
        Received(SwingMessage(0.0, 0b001), sender=1),
        Received(SwingMessage(0.0, 0b100), sender=2),
    ]
    obs = lay.build_observation([swing_frame('radio-id', 0, 90.0, 0b010, (), rec)])
    assert lay.own_landmarks_of(obs) == 0b010
    assert lay.received_landmarks_of(obs) == 0b101
    assert lay.received_landmarks_of(obs, 1) == 0
