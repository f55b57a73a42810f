"""The turntable servo: protocol, speed-limited motion, and the host link on a real pty."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from evlc_ros.hw import servo_proto as proto
from evlc_ros.hw.servo import ServoLink
from evlc_ros.hw.servo_sim import LocalServo, ServoModel, SimServo
from evlc_ros.loop.step import MAX_TURN_DEG, NS_PER_S, SETTLE_NS, StepTiming


class FakeClock:
    """The simulated world's clock: moves only when told."""

    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


def _until(cond: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.002)  # polling a condition, not timing an event


def _settled(link: ServoLink, timeout: float = 2.0) -> float:
    """Poll the link like the node does until the last MOVE has settled."""
    deadline = time.monotonic() + timeout
    while (deg := link.poll()) is None:
        assert time.monotonic() < deadline, 'timed out waiting for the move to settle'
        time.sleep(0.002)
    return deg


@pytest.fixture
def clock() -> FakeClock:
    return FakeClock()


@pytest.fixture
def servo(tmp_path: Path, clock: FakeClock) -> Iterator[SimServo]:
    sim = SimServo(tmp_path / 'ttyServo', clock=clock, auto_poll=False)
    sim.plug()
    yield sim
    sim.unplug()


@pytest.fixture
def link(servo: SimServo) -> Iterator[ServoLink]:
    host = ServoLink(str(servo.path), ack_timeout_s=0.2)
    assert host.open(), host.last_error
    yield host
    host.close()


# -- protocol -------------------------------------------------------------------------------
def test_speed_limit_is_the_one_the_step_timing_assumes() -> None:
    timing = StepTiming()
    assert proto.DEFAULT_SPEED_DPS == timing.servo_speed_dps == 300.0
    # A full per-step turn at the limit ends by the step's sense time.
    model = ServoModel(60.0)
    model.move(60.0 + MAX_TURN_DEG, 5.0)
    assert not model.moving_at(5.0 + timing.turn_ns / NS_PER_S)
    # ... and not much earlier: the phase is the full turn plus the settle margin.
    assert model.moving_at(5.0 + (timing.turn_ns - SETTLE_NS) / NS_PER_S - 1e-4)


def test_messages_round_trip() -> None:
    info = proto.Info(1, 0.0, 180.0, 300.0, 150.0)
    pos = proto.Position(12.34, True, 90.0)
    done = proto.Done(179.99, 65535)
    for msg, parse, value in (
        (info.message(7), proto.parse_info, info),
        (pos.message(8), proto.parse_pos, pos),
        (done.message(9), proto.parse_done, done),
    ):
        line = msg.encode()
        assert line.startswith(b'$')
        assert line.endswith(b'\n')
        back = proto.parse_line(line)
        assert back == msg
        assert parse(back) == value
    move = proto.parse_line(proto.Message(3, proto.MOVE, (proto.fmt_deg(42.125),)).encode())
    assert move is not None
    assert proto.parse_move(move) == 42.12  # two decimals on the line (round half to even)
    assert proto.quantize(42.125) == 42.12


@pytest.mark.parametrize('arg', ['180.01', '-0.01', 'nan', 'inf', 'x', ''])
def test_device_side_limits_refuse_bad_angles(arg: str) -> None:
    with pytest.raises(proto.ProtocolError):
        proto.parse_move(proto.Message(1, proto.MOVE, (arg,)))
    assert proto.parse_move(proto.Message(1, proto.MOVE, ('180.00',))) == 180.0
    assert proto.parse_move(proto.Message(1, proto.MOVE, ('0',))) == 0.0


@pytest.mark.parametrize(
    ('pos', 'done'), [(('-500', '0', '90'), ('-500', '3')), (('90', '0', '1e300'), ('1e300', '3'))]
)
def test_reports_of_angles_no_servo_can_reach_are_refused(
    pos: tuple[str, str, str], done: tuple[str, str]
) -> None:
    # they would reach joint_states and the settle-time estimate as they are
    with pytest.raises(proto.ProtocolError, match=r'outside 0\.\.180'):
        proto.parse_pos(proto.Message(1, proto.POS, pos))
    with pytest.raises(proto.ProtocolError, match=r'outside 0\.\.180'):
        proto.parse_done(proto.Message(1, proto.DONE, done))
    assert proto.parse_done(proto.Message(1, proto.DONE, ('180.5', '3'))).deg == 180.5


def test_speed_limit_refuses_bad_speeds() -> None:
    for arg in ('0', '-5', '300.01', 'nan'):
        with pytest.raises(proto.ProtocolError):
            proto.parse_speed(proto.Message(1, proto.SPEED, (arg,)))
    assert proto.parse_speed(proto.Message(1, proto.SPEED, ('300',))) == 300.0
    with pytest.raises(proto.ProtocolError):
        proto.parse_pos(proto.Message(1, proto.POS, ('1.0', '2', '3.0')))
    with pytest.raises(proto.ProtocolError):
        proto.parse_info(proto.Message(1, proto.INFO, ('1', '10', '5', '300', '300')))


# -- the motion model -----------------------------------------------------------------------
def test_motion_is_speed_limited_from_when_the_move_arrives() -> None:
    m = ServoModel(90.0, speed_dps=300.0)
    m.move(120.0, 10.0)
    assert m.angle_at(9.0) == 90.0  # before the MOVE: where it was
    assert m.angle_at(10.05) == pytest.approx(105.0)
    assert m.moving_at(10.05)
    assert m.angle_at(10.1) == 120.0
    assert not m.moving_at(10.1)
    # Reversing mid-way starts from where it is, at the same speed.
    m.move(0.0, 10.0 + 1 / 30)  # at 100 deg
    assert m.angle_at(10.0 + 1 / 30 + 0.2) == pytest.approx(40.0)
    assert m.arrival() == pytest.approx(10.0 + 1 / 30 + 100 / 300)
    # A slower speed mid-move: the rest at the new speed.
    m.set_speed(100.0, 10.0 + 1 / 30 + 0.2)
    assert m.angle_at(10.0 + 1 / 30 + 0.3) == pytest.approx(30.0)
    m.set_angle(77.0, 11.0)
    assert (m.angle_at(11.0), m.target, m.moving_at(11.0)) == (77.0, 77.0, False)
    m.move(500.0, 12.0)
    assert m.target == 180.0  # the model's own travel limit


def test_random_moves_never_exceed_the_speed_limit() -> None:
    rng = np.random.default_rng(9)
    m = ServoModel(90.0)
    t = 0.0
    prev = m.angle_at(t)
    for _ in range(300):
        if rng.random() < 0.2:
            m.move(float(rng.uniform(-20, 200)), t)
        dt = float(rng.uniform(0.001, 0.05))
        t += dt
        angle = m.angle_at(t)
        assert abs(angle - prev) <= 300.0 * dt + 1e-9
        assert 0.0 <= angle <= 180.0
        prev = angle


# -- the link on a pty ----------------------------------------------------------------------
def test_hello_gives_the_device_limits(link: ServoLink, servo: SimServo) -> None:
    assert link.connected
    assert link.info == proto.Info(1, 0.0, 180.0, 300.0, 300.0)
    assert servo.log[0].verb == proto.HELLO
    assert servo.log[1] == proto.Message(servo.log[1].seq, proto.SPEED, ('300.00',))


def test_move_pos_and_done_once_on_the_world_clock(tmp_path: Path, clock: FakeClock) -> None:
    seen: list[float] = []
    sim = SimServo(tmp_path / 'ttyS', clock=clock, auto_poll=False, on_move=seen.append)
    sim.plug()
    link = ServoLink(str(sim.path), ack_timeout_s=0.2)
    try:
        assert link.move(120.0)
        _until(lambda: seen == [120.0], 2.0, 'the on_move callback')  # after the ACK went out
        assert (sim.moves, link.target) == (1, 120.0)
        state = link.query()
        assert state is not None
        assert (state.deg, state.moving, state.target_deg) == (90.0, True, 120.0)
        clock.t += 0.05
        state = link.query()
        assert state is not None
        assert (state.deg, state.moving) == (105.0, True)
        assert sim.angle == pytest.approx(105.0)
        assert not sim.poll()  # not there yet
        assert link.poll() is None
        clock.t += 0.05
        assert sim.poll()
        assert not sim.poll()  # DONE once
        assert _settled(link) == 120.0
        assert link.stats['dones'] == 1
        assert link.poll() is None  # settled once
        assert link.stats['settled_by_query'] == 0
        # A move to where it is (the step's command unchanged): DONE at once.
        assert link.move(120.0)
        assert sim.moves == 2
        assert sim.poll()
        assert _settled(link) == 120.0
        assert link.stats['dones'] == 2
    finally:
        link.close()
        sim.unplug()


class _DoneWithTheAck(SimServo):
    """A device that answers a MOVE with its ACK and, in the same write, its DONE.

    What the lockstep world does whenever the host reads late: the world's barrier sees the
    MOVE, advances its clock past the turn and polls the servo before the ACK is read.
    """

    def __init__(self, path: Path, clock: FakeClock) -> None:
        super().__init__(path, clock=clock, auto_poll=False)
        self._fake_clock = clock

    def _line(self, line: bytes) -> None:
        held: list[bytes] = []
        write = self._write
        self._write = held.append  # type: ignore[method-assign]
        try:
            super()._line(line)
            self._fake_clock.t += 1.0  # past any turn
            self.poll()
        finally:
            self._write = write  # type: ignore[method-assign]
        if held:
            with self._lock:
                write(b''.join(held))


def test_a_done_in_the_same_read_as_its_ack_settles_the_move(
    tmp_path: Path, clock: FakeClock
) -> None:
    sim = _DoneWithTheAck(tmp_path / 'ttyS', clock)
    sim.plug()
    link = ServoLink(str(sim.path), ack_timeout_s=0.2)
    try:
        for target in (120.0, 60.0):
            assert link.move(target)
            assert link.poll() == target  # the DONE that came with the ACK, not lost
        assert link.stats['dones'] == 2
        assert link.stats['settled_by_query'] == 0
    finally:
        link.close()
        sim.unplug()


def test_a_superseded_move_sends_no_done(
    link: ServoLink, servo: SimServo, clock: FakeClock
) -> None:
    assert link.move(150.0)
    clock.t += 0.1  # at 120
    assert link.move(60.0)
    clock.t += 0.1  # at 90
    assert not servo.poll()
    clock.t += 0.1
    assert servo.poll()
    assert servo.stats['dones'] == 1
    assert _settled(link) == 60.0
    assert link.stats['dones'] == 1


def test_set_angle_teleports_without_done(link: ServoLink, servo: SimServo) -> None:
    assert link.move(10.0)
    servo.set_angle(33.0)
    assert not servo.poll()
    state = link.query()
    assert state is not None
    assert (state.deg, state.moving, state.target_deg) == (33.0, False, 33.0)


def test_limits_on_both_ends(link: ServoLink, servo: SimServo) -> None:
    assert link.move(200.0)
    assert servo.target == 180.0
    assert link.move(-5.0)
    assert servo.target == 0.0
    assert link.stats['clipped'] == 2
    link.set_limits(20.0, 160.0)
    assert link.clip(10.0) == 20.0
    assert link.clip(170.0) == 160.0
    with pytest.raises(ValueError, match='below'):
        link.set_limits(100.0, 50.0)
    # The device refuses what a host that does not clip sends.
    assert link.command(proto.MOVE, '180.5') is None
    assert 'refused MOVE' in link.last_error
    assert servo.target == 0.0
    assert link.command(proto.SPEED, '301') is None
    # A host asking for more than the limit gets the limit.
    assert link.set_speed(500.0)
    assert servo.model.speed_dps == 300.0
    assert link.stats['speed_clipped'] == 1
    assert link.set_speed(150.0)
    assert servo.model.speed_dps == 150.0
    assert link.stats['naks'] == 2


def test_garbage_on_the_line_is_counted_and_skipped(link: ServoLink, servo: SimServo) -> None:
    rng = np.random.default_rng(4)
    noise = rng.integers(0, 256, 300, dtype=np.uint8).tobytes().replace(b'\n', b'')
    servo.send_garbage(noise + b'\r\nGuru Meditation\r\n$7,ACK*00\r\n$9,DONE,1.00*5A\n')
    assert link.move(100.0)
    assert servo.target == 100.0
    assert link.stats['garbage_lines'] >= 2
    assert link.stats['bad_lines'] >= 1  # message-shaped, wrong checksum
    servo.send_garbage(b'x' * 3000)  # a line that never ends
    _until(lambda: link.poll() is None and link.stats['garbage_lines'] >= 3, 2.0, 'overflow')
    assert link.query() is not None
    assert link.connected


def test_a_dropped_reply_is_retried_and_not_executed_twice(
    servo: SimServo, link: ServoLink
) -> None:
    seen: list[float] = []
    servo.on_move = seen.append
    link.ack_timeout_s = 0.05
    servo.drop_replies(1)
    assert link.move(45.0)
    assert link.stats['retries'] == 1
    assert servo.stats['duplicates'] == 1
    _until(lambda: seen == [45.0], 2.0, 'the on_move callback')
    assert servo.moves == 1
    servo.drop_replies(5)
    assert not link.move(50.0)
    assert 'no reply to MOVE' in link.last_error
    assert servo.moves == 2  # executed once, never acknowledged
    assert link.stats['failed'] == 1


def test_a_lost_done_is_noticed_by_asking(
    link: ServoLink, servo: SimServo, clock: FakeClock
) -> None:
    assert link.move(60.0)
    servo.drop_dones(1)
    clock.t += 0.2
    assert servo.poll()
    assert servo.stats['dones_dropped'] == 1
    assert link.poll() is None
    state = link.query()
    assert state is not None
    assert not state.moving
    assert link.poll() == 60.0
    assert link.stats['settled_by_query'] == 1


def test_unplug_and_replug(link: ServoLink, servo: SimServo, clock: FakeClock) -> None:
    assert link.set_speed(150.0)
    assert link.move(120.0)
    clock.t += 0.1  # half-way at 150 deg/s
    servo.unplug()
    assert not servo.connected
    assert not link.move(130.0)
    assert link.last_error
    assert not link.connected
    assert link.stats['disconnects'] == 1
    assert servo.angle == pytest.approx(105.0)  # power gone: it stopped where it was
    assert not link.move(130.0)  # still gone: backoff, no error raised
    servo.plug()
    assert servo.model.speed_dps == 300.0  # rebooted with its own speed
    _until(lambda: link.move(130.0), 10.0, 'the link to come back')
    assert link.stats['opens'] >= 2
    assert servo.model.speed_dps == 150.0  # the host set its speed again
    clock.t += 25 / 150
    assert servo.poll()
    assert _settled(link) == 130.0


def test_real_time_servo_reports_done_by_itself(tmp_path: Path) -> None:
    sim = SimServo(tmp_path / 'ttyRT', initial_deg=30.0, banner=True)
    sim.plug()
    link = ServoLink(str(sim.path))
    try:
        t0 = time.monotonic()
        assert link.move(60.0)
        done = None
        while done is None:
            assert time.monotonic() - t0 < 5.0, 'no DONE'
            done = link.poll()
            time.sleep(0.002)  # a host's poll period
        assert done == 60.0
        assert time.monotonic() - t0 >= 0.1 - 0.005  # 30 degrees at 300 deg/s
        assert sim.stats['dones'] == 1
    finally:
        link.close()
        sim.unplug()


def test_loop_url_and_missing_port_do_not_raise(tmp_path: Path) -> None:
    # loop:// echoes the HELLO back: not an answer from a servo.
    echo = ServoLink('loop://', ack_timeout_s=0.02)
    assert not echo.open()
    assert 'INFO' in echo.last_error
    assert echo.stats['open_failures'] == 1
    gone = ServoLink(str(tmp_path / 'nothing'))
    assert not gone.move(10.0)
    assert 'cannot open' in gone.last_error
    assert gone.backoff_s > 0


def test_local_servo_is_the_same_model() -> None:
    clock = FakeClock()
    servo = LocalServo(90.0, 500.0, clock=clock)
    assert servo.stats['speed_clipped'] == 0
    assert servo.info.max_speed_dps == 300.0
    assert servo.model.speed_dps == 300.0  # clipped to its limit
    assert servo.move(300.0)
    assert servo.target == 180.0
    assert servo.stats['clipped'] == 1
    assert servo.poll() is None
    clock.t += 0.15
    assert servo.query().deg == pytest.approx(135.0)
    clock.t += 0.15
    assert servo.poll() == 180.0
    assert servo.poll() is None


def test_a_slower_servo_limits_the_host(tmp_path: Path, clock: FakeClock) -> None:
    sim = SimServo(tmp_path / 'ttySlow', clock=clock, speed_dps=150.0, auto_poll=False)
    sim.plug()
    link = ServoLink(str(sim.path))  # asks for 300 deg/s
    try:
        assert link.open()
        assert link.info is not None
        assert link.info.max_speed_dps == 150.0
        assert link.stats['speed_clipped'] == 1
        assert 'above the device limit' in link.last_error
        assert link.move(120.0)
        clock.t += 0.1
        assert sim.angle == pytest.approx(105.0)
    finally:
        link.close()
        sim.unplug()
