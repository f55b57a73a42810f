"""Host side of the turntable servo link (:mod:`evlc_ros.hw.servo_proto`): moves, acks, DONE.

ROS-free; the turntable node drives it from a steady-clock timer. The port is opened with
``serial.serial_for_url`` (a device path, a pty, ``loop://``) and greeted with HELLO, which
gives the device's travel and speed limit, then the speed is set. Every command waits for its
reply and is retried with the same ``seq`` (the device does not execute a retry twice);
garbage and boot banners are counted and skipped; a lost port is reopened with backoff and
greeted again (the controller rebooted, so its speed is set again). Nothing here raises on a
bad device: the state and the counters say what happened.

:class:`Servo` is what the node needs of a servo; :class:`ServoLink` (serial) and
:class:`evlc_ros.hw.servo_sim.LocalServo` (in-process model) implement it.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import serial

from evlc_ros.hw import servo_proto as proto
from evlc_ros.hw.serial_port import SerialLink

#: A reported angle this close to the target counts as arrived, degrees (the line's
#: resolution is 0.01).
SETTLE_TOL_DEG = 0.05


@dataclass(frozen=True, slots=True)
class ServoState:
    """What the servo last said about itself.

    Attributes:
        deg: position, degrees.
        moving: still on its way to ``target_deg``.
        target_deg: where it is going.
        t: host clock when it was read, seconds.
    """

    deg: float
    moving: bool
    target_deg: float
    t: float


class Servo(Protocol):
    """A turntable servo as the node drives it (serial link or in-process model)."""

    stats: Counter[str]
    last_error: str

    @property
    def connected(self) -> bool:
        """Whether the servo can be talked to now."""

    def fileno(self) -> int | None:
        """A file descriptor that is readable when the servo has spoken (None: poll)."""

    @property
    def info(self) -> proto.Info | None:
        """The device's limits (from HELLO), None before the first contact."""

    @property
    def target(self) -> float | None:
        """The target of the last accepted MOVE, degrees."""

    @property
    def state(self) -> ServoState | None:
        """The last known state."""

    def open(self) -> bool:
        """Connect if not connected (with backoff); True when connected."""

    def close(self) -> None:
        """Disconnect."""

    def clip(self, deg: float) -> float:
        """``deg`` clipped to the travel of both host and device."""

    def move(self, deg: float) -> bool:
        """Turn to ``deg`` (clipped); True when the servo accepted it."""

    def set_speed(self, dps: float) -> bool:
        """Speed for the following moves (clipped to the device's limit); True if accepted."""

    def set_limits(self, min_deg: float, max_deg: float) -> None:
        """The host's travel limits (within the protocol's 0..180)."""

    def query(self) -> ServoState | None:
        """Ask for the position now; None when the servo does not answer."""

    def poll(self) -> float | None:
        """Read what the servo reported; the angle once when the last MOVE has settled."""


class ServoLink(SerialLink):
    """One host <-> servo controller serial link.

    Args:
        url: port for ``serial.serial_for_url`` (``/dev/ttyUSB0``, a pty path, ``loop://``).
        baudrate: line speed.
        speed_dps: speed to set on every (re)connection (clipped to the device's limit).
        min_deg: host travel limit, degrees (clipped to the protocol's 0..180).
        max_deg: host travel limit, degrees.
        ack_timeout_s: how long to wait for each reply.
        tries: attempts per command before it counts as failed.
        backoff_max_s: longest wait between reconnection attempts.
        clock: monotonic clock, seconds (tests may pass their own).
    """

    def __init__(
        self,
        url: str,
        baudrate: int = proto.BAUD,
        *,
        speed_dps: float = proto.DEFAULT_SPEED_DPS,
        min_deg: float = proto.MIN_DEG,
        max_deg: float = proto.MAX_DEG,
        ack_timeout_s: float = proto.ACK_TIMEOUT_S,
        tries: int = proto.TRIES,
        backoff_max_s: float = 5.0,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(url, baudrate, backoff_max_s=backoff_max_s, clock=clock)
        self.speed_dps = speed_dps
        self.ack_timeout_s = ack_timeout_s
        self.tries = max(1, tries)
        self._min, self._max = proto.MIN_DEG, proto.MAX_DEG
        self.set_limits(min_deg, max_deg)
        self._seq = 0
        self._info: proto.Info | None = None
        self._target: float | None = None
        self._move_seq = -1
        self._settled_pending: float | None = None
        self._state: ServoState | None = None

    # -- what is known ----------------------------------------------------------------------
    @property
    def info(self) -> proto.Info | None:
        """The device's HELLO answer of the current (or last) connection."""
        return self._info

    @property
    def target(self) -> float | None:
        """The target of the last acknowledged MOVE, degrees."""
        return self._target

    @property
    def state(self) -> ServoState | None:
        """The last known state (from POS or DONE)."""
        return self._state

    def set_limits(self, min_deg: float, max_deg: float) -> None:
        """The host's travel limits, within the protocol's 0..180.

        Raises:
            ValueError: ``min_deg`` is not below ``max_deg``.
        """
        self._min, self._max = proto.travel_limits(min_deg, max_deg)

    def clip(self, deg: float) -> float:
        """``deg`` clipped to the host's limits and the device's, at the line's resolution."""
        lo, hi = self._min, self._max
        if self._info is not None:
            lo, hi = max(lo, self._info.min_deg), min(hi, self._info.max_deg)
        return proto.quantize(min(max(deg, lo), hi))

    # -- connection -------------------------------------------------------------------------
    def open(self) -> bool:
        """Open the port and greet the device, if closed and the backoff allows; True if open."""
        if self._port is not None:
            return True
        if not self._open_port():
            return False
        reply = self._exchange(proto.HELLO)
        if reply is None:
            lost = self._port is None  # the port failed under the HELLO: _lost set the wait
            self.close()
            if lost:
                self.stats['open_failures'] += 1
            else:
                self._failed(f'{self.url}: no answer to HELLO ({self.last_error})')
            return False
        try:
            info = proto.parse_info(reply)
        except proto.ProtocolError as exc:
            info = None
            self.last_error = f'{self.url}: {exc}'
        if info is None or info.version != proto.PROTO_VERSION:
            self.close()
            if info is not None:
                self.last_error = f'{self.url}: protocol version {info.version}, want 1'
            self._failed(self.last_error)
            return False
        self._info = info
        self._opened()
        # The controller may have rebooted: no move of ours is under way any more.
        self._move_seq = -1
        self._settled_pending = None
        self.set_speed(self.speed_dps)
        return True

    # -- lines ------------------------------------------------------------------------------
    def _handle(self, msg: proto.Message) -> None:
        """An unsolicited message, or a reply that came too late."""
        if msg.verb != proto.DONE:
            self.stats['stale_replies'] += 1
            return
        try:
            done = proto.parse_done(msg)
        except proto.ProtocolError:
            self.stats['bad_lines'] += 1
            return
        self.stats['dones'] += 1
        if done.move_seq == self._move_seq:
            self._arrived(done.deg)

    def _arrived(self, deg: float) -> None:
        self._state = ServoState(deg, False, deg, self._clock())
        if self._move_seq >= 0:
            self._settled_pending = deg
            self._move_seq = -1  # settles once

    def _exchange(self, verb: str, *args: str) -> proto.Message | None:
        """Send one command, retrying with the same seq; its reply, or None (NAK, silence)."""
        if self._port is None:
            return None
        self._seq = self._seq % 0xFFFF + 1
        msg = proto.Message(self._seq, verb, args)
        line = msg.encode()
        for attempt in range(self.tries):
            if self._port is None:
                return None
            try:
                self._port.write(line)
                self._port.flush()
            except (serial.SerialException, OSError) as exc:
                self._lost(exc)
                return None
            self.stats['sent'] += 1
            if attempt:
                self.stats['retries'] += 1
            deadline = self._clock() + self.ack_timeout_s
            while self._port is not None and self._clock() < deadline:
                replies = self._read_messages()
                for k, reply in enumerate(replies):
                    if reply.seq != msg.seq or reply.verb == proto.DONE:
                        self._handle(reply)
                        continue
                    # What came in the same read after the reply is the device's too: a
                    # MOVE's DONE can follow its ACK at once (a short move, the lockstep world).
                    for later in replies[k + 1 :]:
                        self._handle(later)
                    if reply.verb == proto.NAK:
                        self.stats['naks'] += 1
                        self.last_error = f'device refused {verb}: {",".join(reply.args)}'
                        return None
                    self.stats['replies'] += 1
                    return reply
                if self._port is not None and not self._port.in_waiting:
                    time.sleep(0.0005)  # the reply is a serial round trip away
        if self._port is not None:
            self.stats['failed'] += 1
            self.last_error = f'no reply to {verb} after {self.tries} tries'
        return None

    def command(self, verb: str, *args: str) -> proto.Message | None:
        """Send one command (opening the port if needed); its reply, or None."""
        if not self.open():
            return None
        return self._exchange(verb, *args)

    # -- the servo --------------------------------------------------------------------------
    def move(self, deg: float) -> bool:
        """Turn to ``deg``, clipped to the limits; True when acknowledged."""
        if not self.open():
            return False
        target = self.clip(deg)
        if target != proto.quantize(deg):
            self.stats['clipped'] += 1
        # A DONE may come before the ACK (a zero-length move): match it by the seq it will get.
        self._move_seq = self._seq % 0xFFFF + 1
        self._settled_pending = None
        reply = self._exchange(proto.MOVE, proto.fmt_deg(target))
        if reply is None or reply.verb != proto.ACK:
            self._move_seq = -1
            return False
        self._target = target
        self.stats['moves'] += 1
        if self._state is not None and self._state.target_deg != target:
            self._state = ServoState(self._state.deg, True, target, self._clock())
        return True

    def set_speed(self, dps: float) -> bool:
        """Speed for the following moves, clipped to the device's limit; True if acknowledged."""
        self.speed_dps = dps
        if not self.open():
            return False
        vmax = self._info.max_speed_dps if self._info is not None else dps
        if dps > vmax:
            self.stats['speed_clipped'] += 1
            self.last_error = f'speed {dps:g} deg/s above the device limit {vmax:g}'
        reply = self._exchange(proto.SPEED, proto.fmt_deg(min(dps, vmax)))
        return reply is not None and reply.verb == proto.ACK

    def query(self) -> ServoState | None:
        """Ask for the position now (and notice an arrival whose DONE was lost)."""
        reply = self.command(proto.POS)
        if reply is None:
            return None
        try:
            pos = proto.parse_pos(reply)
        except proto.ProtocolError as exc:
            self.stats['bad_lines'] += 1
            self.last_error = str(exc)
            return None
        self._state = ServoState(pos.deg, pos.moving, pos.target_deg, self._clock())
        if (
            self._move_seq >= 0
            and not pos.moving
            and self._target is not None
            and abs(pos.deg - self._target) <= SETTLE_TOL_DEG
        ):
            self.stats['settled_by_query'] += 1
            self._arrived(pos.deg)
        return self._state

    def poll(self) -> float | None:
        """Read what the device said unprompted; the angle once when the last MOVE settled."""
        if self._port is None:
            self.open()
        if self._port is not None:
            for msg in self._read_messages():
                self._handle(msg)
        settled, self._settled_pending = self._settled_pending, None
        return settled
