"""Event-VLC frames, protocol version 1: fields <-> bytes, CRC-32C, optional MAC, replay window.

ROS-free. The byte layout (big-endian, see docs/protocol.md):

    offset   size  field
    0        1     header: version (3 bits, = 1) | auth (1 bit) | payload flags (4 bits)
                   payload flags: bit 0 = Swing payload present, bit 1 = bytes present;
                   0 = a beacon: sender and sequence number only (a step's frame 1, which
                   only identifies the sender, docs/loop.md)
    1        N     sender ID, N = id_bytes (FrameFormat, default 1: 256 robots)
    1+N      2     sequence number
    3+N      4     Swing payload (if flagged): SwingMessage.to_bits(), 28 bits used
    ...      1+L   bytes payload (if flagged): length L (0..255), then the L bytes
    ...      4     MAC (if auth): first 4 bytes of HMAC-SHA256(key, everything before it)
    end-4    4     CRC-32C of everything before it

The line code (linecode.py) turns these bytes into LED edges; the decoder turns events back
into bytes and calls :func:`unpack` on every candidate.
"""

from __future__ import annotations

import enum
import hashlib
import hmac
from dataclasses import dataclass, field
from pathlib import Path

from evlc_ros.link.crc import crc32c
from evlc_ros.swing.layout import SwingMessage

PROTOCOL_VERSION = 1
SEQ_BITS = 16
SEQ_MOD = 1 << SEQ_BITS
MAC_BYTES = 4
CRC_BYTES = 4
SWING_BYTES = 4
MAX_DATA_BYTES = 255
#: A buffer for one frame (the decoder's per track, the M5Stick firmware's kMaxFrameBytes): the
#: longest frame, 2-byte IDs with Swing, 255 data bytes and a MAC, is 273 bytes.
MAX_FRAME_BYTES = 320

_FLAG_SWING = 0x1
_FLAG_BYTES = 0x2
_AUTH_BIT = 0x10


class Reason(enum.StrEnum):
    """Why a candidate was rejected: the decoder's counter names."""

    SHORT = 'short'
    VERSION = 'version'
    FLAGS = 'flags'
    LENGTH = 'length'
    CRC = 'crc'
    PAYLOAD = 'payload'
    NO_KEY = 'no_key'
    MAC = 'mac'
    REPLAY = 'replay'


class FrameError(ValueError):
    """A candidate is not a valid frame; ``reason`` is a short counter name."""

    def __init__(self, reason: Reason, detail: str = '') -> None:
        super().__init__(f'{reason}: {detail}' if detail else str(reason))
        self.reason = str(reason)


@dataclass(frozen=True, slots=True)
class FrameFormat:
    """Parameters both ends must share.

    Attributes:
        id_bytes: width of the sender ID field in bytes (1: 256 robots, 2: 65,536).
    """

    id_bytes: int = 1

    def __post_init__(self) -> None:
        if not 1 <= self.id_bytes <= 4:
            raise ValueError(f'id_bytes must be 1..4, got {self.id_bytes}')

    @property
    def max_sender(self) -> int:
        """Largest sender ID this format carries."""
        return (1 << (8 * self.id_bytes)) - 1


@dataclass(frozen=True, slots=True)
class Frame:
    """The fields of one frame.

    Attributes:
        sender: sender ID.
        seq: sequence number, 0 .. 2^16 - 1.
        swing: the typed Simple Swing payload, or None.
        data: generic bytes (0..255 of them). Neither: a beacon (sender and seq only).
        authenticated: set by :func:`unpack` when a MAC was present and valid; ignored by
            :func:`pack`, which adds a MAC whenever it is given a key.
    """

    sender: int
    seq: int
    swing: SwingMessage | None = None
    data: bytes = b''
    authenticated: bool = field(default=False, compare=False)

    @property
    def beacon(self) -> bool:
        """Whether the frame carries no payload: it only says who sends it."""
        return self.swing is None and not self.data


def _mac(key: bytes, body: bytes) -> bytes:
    return hmac.new(key, body, hashlib.sha256).digest()[:MAC_BYTES]


def pack(frame: Frame, fmt: FrameFormat = FrameFormat(), key: bytes | None = None) -> bytes:
    """Encode ``frame`` into its bytes (with a MAC when ``key`` is given).

    Raises:
        ValueError: a field does not fit the format.
    """
    if not 0 <= frame.sender <= fmt.max_sender:
        raise ValueError(f'sender {frame.sender} does not fit {fmt.id_bytes} ID byte(s)')
    if not 0 <= frame.seq < SEQ_MOD:
        raise ValueError(f'seq must be 0..{SEQ_MOD - 1}, got {frame.seq}')
    if len(frame.data) > MAX_DATA_BYTES:
        raise ValueError(f'at most {MAX_DATA_BYTES} data bytes, got {len(frame.data)}')
    flags = (_FLAG_SWING if frame.swing is not None else 0) | (_FLAG_BYTES if frame.data else 0)
    header = (PROTOCOL_VERSION << 5) | (_AUTH_BIT if key is not None else 0) | flags
    body = bytearray([header])
    body += frame.sender.to_bytes(fmt.id_bytes, 'big')
    body += frame.seq.to_bytes(2, 'big')
    if frame.swing is not None:
        body += frame.swing.to_bits().to_bytes(SWING_BYTES, 'big')
    if frame.data:
        body.append(len(frame.data))
        body += frame.data
    if key is not None:
        body += _mac(key, bytes(body))
    return bytes(body) + crc32c(body).to_bytes(CRC_BYTES, 'big')


def is_beacon(raw: bytes | bytearray | memoryview) -> bool:
    """Whether ``raw`` starts with a beacon's header (version 1, no payload flags).

    The header only: no CRC or MAC check (a transmitter's own bytes, not a candidate).
    """
    return len(raw) > 0 and raw[0] >> 5 == PROTOCOL_VERSION and raw[0] & 0x0F == 0


def frame_length(head: bytes, fmt: FrameFormat = FrameFormat()) -> int | None:
    """Total length of the frame that starts with ``head``, or None until enough is known.

    The decoder calls this while bytes arrive, to know where a frame ends. A header that no
    valid frame has raises :class:`FrameError` at once, so a stream resynchronises early.
    """
    if not head:
        return None
    header = head[0]
    if header >> 5 != PROTOCOL_VERSION:
        raise FrameError(Reason.VERSION, f'header 0x{header:02x}')
    flags = header & 0x0F
    if flags & ~(_FLAG_SWING | _FLAG_BYTES):
        raise FrameError(Reason.FLAGS, f'header 0x{header:02x}')
    n = 1 + fmt.id_bytes + 2
    if flags & _FLAG_SWING:
        n += SWING_BYTES
    if flags & _FLAG_BYTES:
        if len(head) <= n:
            return None
        n += 1 + head[n]
    if header & _AUTH_BIT:
        n += MAC_BYTES
    return n + CRC_BYTES


def unpack(
    raw: bytes | bytearray | memoryview, fmt: FrameFormat = FrameFormat(), key: bytes | None = None
) -> Frame:
    """Decode and check one frame's bytes.

    Args:
        raw: exactly one frame's bytes.
        fmt: the shared format.
        key: the pre-shared key; frames with a MAC are refused without it.

    Returns:
        The frame; ``authenticated`` tells whether a valid MAC was present.

    Raises:
        FrameError: with ``reason`` one of :class:`Reason` (the CRC is checked first, so a
            random candidate is refused for its CRC, not for a field).
    """
    raw = bytes(raw)
    try:
        need = frame_length(raw, fmt)
    except FrameError:
        # The CRC decides first where it can: a bad header is most often a corrupted frame.
        if len(raw) > CRC_BYTES and crc32c(raw[:-CRC_BYTES]) != int.from_bytes(raw[-4:], 'big'):
            raise FrameError(Reason.CRC) from None
        raise
    if need is None or len(raw) < need:
        raise FrameError(Reason.SHORT, f'{len(raw)} bytes')
    if len(raw) != need:
        raise FrameError(Reason.LENGTH, f'{len(raw)} bytes, header says {need}')
    body, crc = raw[:-CRC_BYTES], int.from_bytes(raw[-CRC_BYTES:], 'big')
    if crc32c(body) != crc:
        raise FrameError(Reason.CRC)
    header = body[0]
    authenticated = bool(header & _AUTH_BIT)
    if authenticated:
        if key is None:
            raise FrameError(Reason.NO_KEY, 'frame has a MAC and no key is configured')
        body, mac = body[:-MAC_BYTES], body[-MAC_BYTES:]
        if not hmac.compare_digest(_mac(key, body), mac):
            raise FrameError(Reason.MAC)
    pos = 1
    sender = int.from_bytes(body[pos : pos + fmt.id_bytes], 'big')
    pos += fmt.id_bytes
    seq = int.from_bytes(body[pos : pos + 2], 'big')
    pos += 2
    swing = None
    if header & _FLAG_SWING:
        try:
            swing = SwingMessage.from_bits(int.from_bytes(body[pos : pos + SWING_BYTES], 'big'))
        except ValueError as exc:
            raise FrameError(Reason.PAYLOAD, str(exc)) from None
        pos += SWING_BYTES
    data = b''
    if header & _FLAG_BYTES:
        length = body[pos]
        data = body[pos + 1 : pos + 1 + length]
    return Frame(sender, seq, swing, data, authenticated)


def load_key(path: str | Path) -> bytes:
    """Read a pre-shared key file (raw bytes, or hex text); never log what it holds.

    Raises:
        ValueError: the file is empty or shorter than 16 bytes of key.
    """
    blob = Path(path).read_bytes()
    text = blob.strip()
    try:
        key = bytes.fromhex(text.decode('ascii'))
    except (UnicodeDecodeError, ValueError):
        key = blob
    if len(key) < 16:
        raise ValueError(f'key in {path} is {len(key)} bytes; at least 16 are needed')
    return key


class ReplayWindow:
    """Per-sender replay protection over the sequence number (authenticated mode).

    A transmitter repeats its latest frame, so the newest sequence number seen is accepted
    again (a repeat); newer ones advance the window; older ones are accepted once if inside
    the window and never seen, else refused as replays. Serial-number arithmetic handles the
    16-bit wrap.
    """

    def __init__(self, size: int = 64) -> None:
        if not 1 <= size < SEQ_MOD // 2:
            raise ValueError(f'window size must be 1..{SEQ_MOD // 2 - 1}')
        self.size = size
        self._newest: dict[int, int] = {}
        self._seen: dict[int, int] = {}  # bit k: newest - k seen

    def check(self, sender: int, seq: int) -> bool:
        """Whether a frame of ``sender`` with ``seq`` is fresh; records it if so."""
        if sender not in self._newest:
            self._newest[sender], self._seen[sender] = seq, 1
            return True
        ahead = (seq - self._newest[sender]) % SEQ_MOD
        if ahead == 0:
            return True
        if ahead < SEQ_MOD // 2:
            self._newest[sender] = seq
            self._seen[sender] = ((self._seen[sender] << ahead) | 1) & ((1 << self.size) - 1)
            return True
        behind = SEQ_MOD - ahead
        if behind >= self.size or self._seen[sender] >> behind & 1:
            return False
        self._seen[sender] |= 1 << behind
        return True
