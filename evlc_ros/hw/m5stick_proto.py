r"""The host <-> M5Stick serial line protocol, version 1 (docs/m5stick.md): one definition.

ROS-free, shared by the host link (:mod:`evlc_ros.hw.m5stick`), the simulated M5Stick on a
pseudo-terminal (:mod:`evlc_ros.hw.m5stick_sim`) and, in C++, the firmware sketch.

A message is one ASCII line: ``$<seq>,<verb>[,<arg>...]*<crc>\n``, where ``seq`` is a decimal
0..65535 chosen by the sender, ``crc`` two hex digits of CRC-8/SMBUS (polynomial 0x07, init 0)
over the bytes between ``$`` and ``*``. Anything else on the line (a boot banner, line noise)
is not a message and is ignored, so a device can print freely before it speaks.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

from evlc_ros.link.frame import MAX_FRAME_BYTES

PROTO_VERSION = 1
BAUD = 115200
MAX_LINE = 1024

# Host -> device verbs.
TX = 'TX'  # TX,<period_us>,<pulse_us>,<frame hex>: play this frame, repeated until replaced
OFF = 'OFF'  # LEDs off until the next TX
HB = 'HB'  # heartbeat: the host is alive
HELLO = 'HELLO'  # ask for the device's protocol version and state
# Device -> host verbs.
ACK = 'ACK'  # ACK,<seq of the command>
NAK = 'NAK'  # NAK,<seq of the command>,<reason>
STATE = 'STATE'  # STATE,<version>,<playing 0/1>,<plays since TX>

#: Device: LEDs go dark when no valid message came for this long (host silent or gone).
HEARTBEAT_TIMEOUT_S = 1.0
#: Host: a heartbeat at least this often when nothing else is sent.
HEARTBEAT_PERIOD_S = 0.25
#: Host: how long to wait for an ACK before a retry, and how many tries.
ACK_TIMEOUT_S = 0.1
TRIES = 3


class ProtocolError(ValueError):
    """A line that looks like a message but is not a valid one."""


def crc8(data: bytes) -> int:
    """CRC-8/SMBUS: polynomial 0x07, init 0, no reflection, no final XOR."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


@dataclass(frozen=True, slots=True)
class Message:
    """One protocol message."""

    seq: int
    verb: str
    args: tuple[str, ...] = ()

    def encode(self) -> bytes:
        """The message as one line, with its checksum and newline."""
        if not 0 <= self.seq <= 0xFFFF:
            raise ValueError(f'seq must be 0..65535, got {self.seq}')
        body = ','.join((str(self.seq), self.verb, *self.args)).encode('ascii')
        return b'$' + body + f'*{crc8(body):02X}\n'.encode('ascii')


def parse_line(line: bytes) -> Message | None:
    """The message on ``line``, or None when the line holds none (banner, noise).

    Raises:
        ProtocolError: the line has the shape of a message but a bad checksum or fields.
    """
    start = line.rfind(b'$')
    if start < 0:
        return None
    frame = line[start + 1 :].rstrip(b'\r\n')
    star = frame.rfind(b'*')
    if star < 0 or len(frame) - star != 3:
        return None
    body, crc_text = frame[:star], frame[star + 1 :]
    try:
        crc = int(crc_text, 16)
        text = body.decode('ascii')
    except (ValueError, UnicodeDecodeError):
        return None
    if crc8(body) != crc:
        raise ProtocolError(f'bad checksum on {line[:60]!r}')
    fields = text.split(',')
    if len(fields) < 2 or not fields[0].isdigit() or not fields[1].isalpha():
        raise ProtocolError(f'malformed message {text[:60]!r}')
    seq = int(fields[0])
    if seq > 0xFFFF:
        raise ProtocolError(f'seq out of range in {text[:60]!r}')
    return Message(seq, fields[1], tuple(fields[2:]))


def tx_message(seq: int, frame: bytes, period_us: int, pulse_us: int) -> Message:
    """The TX command for a frame (bytes from evlc_ros.link.frame.pack) and its timing."""
    return Message(seq, TX, (str(period_us), str(pulse_us), frame.hex()))


def parse_tx(msg: Message) -> tuple[bytes, int, int]:
    """(frame, period_us, pulse_us) of a TX command.

    Raises:
        ProtocolError: missing or invalid arguments.
    """
    if msg.verb != TX or len(msg.args) != 3:
        raise ProtocolError('TX needs period_us, pulse_us and the frame')
    # As strict as the firmware's evlc::parse_tx: digits and hex only (int() would take ' 1',
    # '+1' and '1_0', bytes.fromhex spaces).
    digits, hexes = '0123456789', '0123456789abcdefABCDEF'
    period_s, pulse_s, frame_s = msg.args
    if not (
        0 < len(period_s) <= 7
        and 0 < len(pulse_s) <= 7
        and set(period_s + pulse_s) <= set(digits)
        and set(frame_s) <= set(hexes)
        and len(frame_s) % 2 == 0
    ):
        raise ProtocolError(f'bad TX arguments {msg.args!r}'[:80])
    period, pulse, frame = int(period_s), int(pulse_s), bytes.fromhex(frame_s)
    if not 10 <= period <= 1_000_000 or not 1 <= pulse < 2 * period or not frame:
        raise ProtocolError(f'TX timing or frame out of range: {period} us, {pulse} us')
    if len(frame) > MAX_FRAME_BYTES:  # the stick has room for no more
        raise ProtocolError(f'TX frame of {len(frame)} bytes, at most {MAX_FRAME_BYTES}')
    return frame, period, pulse


class LineReader:
    """Host side: bytes read off the line -> complete messages; noise counted and dropped.

    Shared by every host link that speaks this framing (the M5Stick's, the servo's).

    Args:
        stats: where ``bad_lines`` (message-shaped, bad checksum) and ``garbage_lines``
            (anything else not blank, and lines that never end) are counted.
    """

    def __init__(self, stats: Counter[str]) -> None:
        self.stats = stats
        self._buf = b''

    def clear(self) -> None:
        """Forget a partial line (a reopened port)."""
        self._buf = b''

    def feed(self, chunk: bytes) -> list[Message]:
        """Take the next bytes; return the messages they complete."""
        self._buf += chunk
        out = []
        while b'\n' in self._buf:
            line, self._buf = self._buf.split(b'\n', 1)
            if len(line) > MAX_LINE:  # too long for any message, however it arrived
                self.stats['garbage_lines'] += 1
                continue
            try:
                msg = parse_line(line)
            except ProtocolError:
                self.stats['bad_lines'] += 1
                continue
            if msg is None:
                if line.strip():
                    self.stats['garbage_lines'] += 1
                continue
            out.append(msg)
        if len(self._buf) > MAX_LINE:  # a line that never ends: noise
            self.stats['garbage_lines'] += 1
            self._buf = b''
        return out
