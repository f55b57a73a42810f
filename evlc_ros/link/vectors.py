"""Protocol test vectors: fields -> bytes -> symbols -> LED edge schedule.

The machine-readable file (``protocol_v1_vectors.json`` beside this module) is the contract
between the Python encoder and the firmware's C++ encoder: both must reproduce it exactly.
``python -m evlc_ros.link.vectors --write`` regenerates it from the Python encoder (only when
the protocol version changes); the test suite checks the encoder against the file.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from evlc_ros.link.frame import PROTOCOL_VERSION, Frame, FrameFormat, pack
from evlc_ros.link.linecode import LINE_CODE_VERSION, LineCode, bytes_to_symbols, edge_schedule
from evlc_ros.swing.layout import SwingMessage

VECTORS_PATH = Path(__file__).with_name(f'protocol_v{PROTOCOL_VERSION}_vectors.json')
# Test key only: never a key in use.
TEST_KEY = bytes(range(16))

# (name, sender, seq, swing (angle, landmarks, robots) or None, data, id_bytes, auth, period)
_CASES: list[tuple[str, int, int, tuple[float, int, int] | None, bytes, int, bool, int]] = [
    ('swing_basic', 3, 513, (95.0, 0b101, 0b10), b'', 1, False, 100),
    ('swing_zero', 0, 0, (0.0, 0, 0), b'', 1, False, 100),
    ('swing_max', 255, 65535, (180.0, 15, 0xFFFF), b'', 1, False, 100),
    ('swing_paper_period', 1, 7, (90.0, 0b111, 0b110), b'', 1, False, 4000),
    ('bytes_only', 42, 1000, None, b'hello, robots', 1, False, 100),
    ('swing_and_bytes', 9, 4242, (30.0, 0b010, 0b1), bytes(range(8)), 1, False, 50),
    ('wide_id', 4660, 77, (120.0, 0b001, 0), b'', 2, False, 100),
    ('authenticated', 5, 300, (45.0, 0b100, 0b1000), b'', 1, True, 100),
    ('beacon', 2, 4100, None, b'', 1, False, 100),
]


def build() -> dict[str, Any]:
    """All vectors as a JSON-ready dict."""
    cases = []
    for name, sender, seq, swing, data, id_bytes, auth, period in _CASES:
        msg = SwingMessage(*swing) if swing is not None else None
        raw = pack(
            Frame(sender, seq, msg, data), FrameFormat(id_bytes), TEST_KEY if auth else None
        )
        sched = edge_schedule([raw], LineCode(period))
        cases.append(
            {
                'name': name,
                'fields': {
                    'sender': sender,
                    'seq': seq,
                    'swing': None
                    if swing is None
                    else {
                        'angle_deg': swing[0],
                        'landmark_bits': swing[1],
                        'robot_bits': swing[2],
                    },
                    'data_hex': data.hex(),
                    'id_bytes': id_bytes,
                    'authenticated': auth,
                },
                'bytes_hex': raw.hex(),
                'symbols': ''.join(str(s) for s in bytes_to_symbols(raw).tolist()),
                'base_period_us': period,
                'schedule': {'t_us': sched.t_us.tolist(), 'level': sched.level.tolist()},
            }
        )
    return {
        'protocol_version': PROTOCOL_VERSION,
        'line_code_version': LINE_CODE_VERSION,
        'test_key_hex': TEST_KEY.hex(),
        'schedule_note': 'one play from t0 = 0: a rising edge at each interval boundary, a '
        'falling edge one base period after each rising edge',
        'cases': cases,
    }


def load() -> dict[str, Any]:
    """The committed vectors."""
    data: dict[str, Any] = json.loads(VECTORS_PATH.read_text(encoding='utf-8'))
    return data


def main(argv: list[str] | None = None) -> int:
    """Print the vectors, or write them with ``--write``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--write', action='store_true', help=f'write {VECTORS_PATH.name}')
    args = parser.parse_args(argv)
    text = json.dumps(build(), indent=1) + '\n'
    if args.write:
        VECTORS_PATH.write_text(text, encoding='utf-8')
    else:
        print(text, end='')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
