"""Host side of the M5Stick serial link (docs/m5stick.md): frames out, acks back, reconnects.

ROS-free; the led_communication_node drives it from a timer. The port is opened with
``serial.serial_for_url`` (a device path, a pty, ``loop://``, ``socket://``), with DTR and RTS
held low before opening so the ESP32's auto-reset circuit does not reboot the stick. Every
command is acknowledged; a missing ACK is retried; garbage and boot banners on the line are
counted and skipped; an unplugged port is reopened with backoff. Nothing here raises on a bad
device: the state and the counters say what happened.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import serial

from evlc_ros.hw import m5stick_proto as proto
from evlc_ros.hw.serial_port import SerialLink


class M5StickLink(SerialLink):
    """One host <-> M5Stick serial link.

    Args:
        url: port for ``serial.serial_for_url`` (``/dev/ttyUSB0``, a pty path, ``loop://``).
        baudrate: line speed.
        ack_timeout_s: how long to wait for each ACK.
        tries: attempts per command before it counts as failed.
        clock: monotonic clock (tests may pass their own).
    """

    def __init__(
        self,
        url: str,
        baudrate: int = proto.BAUD,
        *,
        ack_timeout_s: float = proto.ACK_TIMEOUT_S,
        tries: int = proto.TRIES,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        super().__init__(url, baudrate, backoff_max_s=5.0, clock=clock)
        self.ack_timeout_s = ack_timeout_s
        self.tries = tries
        self._seq = 0
        self._last_sent = -1e9
        self.device_state: tuple[str, ...] = ()

    # -- connection -------------------------------------------------------------------------
    def open(self) -> bool:
        """Open the port if it is closed and the backoff allows; True when open."""
        if self._port is not None:
            return True
        if not self._open_port():
            return False
        self._opened()
        return True

    # -- lines ------------------------------------------------------------------------------
    def _handle(self, msg: proto.Message) -> None:
        if msg.verb == proto.STATE:
            self.device_state = msg.args
            self.stats['states'] += 1

    def command(self, verb: str, *args: str) -> bool:
        """Send one command and wait for its ACK, retrying; True when acknowledged."""
        for attempt in range(self.tries):
            if not self.open():
                return False
            self._seq = (self._seq + 1) % 65536
            msg = proto.Message(self._seq, verb, args)
            try:
                self._port.write(msg.encode())
                self._port.flush()
            except (serial.SerialException, OSError) as exc:
                self._lost(exc)
                continue
            self._last_sent = self._clock()
            self.stats['sent'] += 1
            if attempt:
                self.stats['retries'] += 1
            deadline = self._clock() + self.ack_timeout_s
            while self._port is not None and self._clock() < deadline:
                replies = self._read_messages()
                for k, reply in enumerate(replies):
                    ours = reply.args[:1] == (str(msg.seq),)
                    if not (ours and reply.verb in (proto.ACK, proto.NAK)):
                        self._handle(reply)
                        continue
                    for later in replies[k + 1 :]:  # the same read's rest is not dropped
                        self._handle(later)
                    if reply.verb == proto.ACK:
                        self.stats['acked'] += 1
                        return True
                    self.stats['naks'] += 1
                    self.last_error = f'device refused {verb}: {",".join(reply.args[1:])}'
                    return False
                if self._port is not None and not self._port.in_waiting:
                    time.sleep(0.001)  # the device's reply is a serial round trip away
        self.stats['failed'] += 1
        self.last_error = f'no ACK for {verb} after {self.tries} tries'
        return False

    def transmit(self, frame: bytes, period_us: int, pulse_us: int) -> bool:
        """Have the stick play ``frame`` (repeated until replaced)."""
        msg = proto.tx_message(0, frame, period_us, pulse_us)
        return self.command(proto.TX, *msg.args)

    def leds_off(self) -> bool:
        """Turn the LEDs off."""
        return self.command(proto.OFF)

    def heartbeat(self) -> bool:
        """Send a heartbeat if nothing was sent for a heartbeat period; True if alive."""
        if self._clock() - self._last_sent < proto.HEARTBEAT_PERIOD_S:
            return True
        return self.command(proto.HB)

    def poll(self) -> None:
        """Read what the device said unprompted (state reports, banners)."""
        if self._port is None:
            self.open()
            return
        for msg in self._read_messages():
            self._handle(msg)
