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
from collections import Counter
from collections.abc import Callable
from typing import Any

import serial

from evlc_ros.hw import m5stick_proto as proto
from evlc_ros.hw.serial_port import OPEN_ERRORS, close_port, open_port, port_fileno


class M5StickLink:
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
        self.url = url
        self.baudrate = baudrate
        self.ack_timeout_s = ack_timeout_s
        self.tries = tries
        self._clock = clock
        self._port: Any = None
        self._seq = 0
        self._last_sent = -1e9
        self._next_open = 0.0
        self._backoff = 0.1
        self.stats: Counter[str] = Counter()
        self._lines = proto.LineReader(self.stats)
        self.last_error = ''
        self.device_state: tuple[str, ...] = ()

    # -- connection -------------------------------------------------------------------------
    @property
    def connected(self) -> bool:
        """Whether the port is open."""
        return self._port is not None

    def fileno(self) -> int | None:
        """The open port's file descriptor (None when closed or a URL without one)."""
        return port_fileno(self._port)

    def open(self) -> bool:
        """Open the port if it is closed and the backoff allows; True when open."""
        if self._port is not None:
            return True
        now = self._clock()
        if now < self._next_open:
            return False
        try:
            port = open_port(self.url, self.baudrate)
        except OPEN_ERRORS as exc:
            self._failed_open(str(exc))
            return False
        self._port = port
        self._lines.clear()
        self._backoff = 0.1
        self.stats['opens'] += 1
        return True

    def _failed_open(self, why: str) -> None:
        self.last_error = f'cannot open {self.url}: {why}'
        self.stats['open_failures'] += 1
        self._next_open = self._clock() + self._backoff
        self._backoff = min(self._backoff * 2, 5.0)

    def close(self) -> None:
        """Close the port (the next call reopens it)."""
        if self._port is not None:
            close_port(self._port)
        self._port = None

    def _lost(self, exc: Exception) -> None:
        self.last_error = f'{self.url}: {exc}'
        self.stats['disconnects'] += 1
        self.close()
        self._next_open = self._clock() + self._backoff

    # -- lines ------------------------------------------------------------------------------
    def _read_messages(self) -> list[proto.Message]:
        """Every complete message waiting on the line (garbage counted and dropped)."""
        try:
            chunk = self._port.read(self._port.in_waiting or 1)
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return []
        return self._lines.feed(chunk)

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
