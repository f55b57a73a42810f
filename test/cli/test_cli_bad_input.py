"""The file tools on bad input: a one-line error and a non-zero status, never a traceback.

Each case was a traceback (or a hang, or a 284 PiB allocation) before; ``main`` is called in
this process, so an exception escaping it fails the test.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from evlc_ros.cli import decode, encode, events, record
from evlc_ros.events.types import make_events


@pytest.fixture
def good(tmp_path: Path) -> Path:
    path = tmp_path / 'good.npz'
    ev = make_events(np.arange(10) % 5, np.zeros(10), np.arange(10) * 100, np.ones(10))
    np.savez(path, x=ev['x'], y=ev['y'], t=ev['t'], p=ev['p'])
    return path


def _status(fn: object, argv: list[str]) -> int:
    try:
        return int(fn(argv))  # type: ignore[operator]
    except SystemExit as exc:  # argparse's usage errors
        return int(exc.code or 0)


def test_encode(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for angle in ('inf', 'nan', '500', '-5'):
        assert _status(encode.main, ['--sender', '3', '--angle', angle]) == 2
        assert 'is not an angle in 0..180' in capsys.readouterr().err
    out = tmp_path / 'missing' / 'x.csv'
    assert _status(encode.main, ['--sender', '3', '--angle', '90', '--out', str(out)]) == 2
    assert 'cannot write' in capsys.readouterr().err


def test_decode(tmp_path: Path, good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    empty = tmp_path / 'empty.npy'
    empty.write_bytes(b'')
    half = tmp_path / 'half.npz'
    np.savez(half, x=[1], y=[1], t=[1], p=[1], trigger_t=[5])
    wide = tmp_path / 'wide.npz'
    np.savez(wide, x=[1], y=[1], t=[1], p=[1], width=[1, 2], height=2)
    cases = [
        ([str(empty)], 'not a readable .npy'),
        ([str(half)], 'trigger_t but no trigger_p'),
        ([str(wide)], 'not a readable .npz'),
        ([str(good), '--hfov', '0'], 'field of view'),
        ([str(good), '--fx', 'nan'], 'focal lengths'),
        ([str(good), '--gate', '0'], 'gate'),
        ([str(good), '--width', '-5', '--height', '4'], 'sensor size'),
        ([str(good), '--width', '0', '--height', '4'], 'a sensor size is at least 1 pixel'),
        ([str(good), '--width', '99999999', '--height', '99999999'], 'sensor size'),
        ([str(good), '--out', str(tmp_path / 'no' / 'x.jsonl')], 'cannot write'),
    ]
    for argv, why in cases:
        assert _status(decode.main, [*argv, '--quiet']) == 2, argv
        assert why in capsys.readouterr().err, argv


def test_events(tmp_path: Path, good: Path, capsys: pytest.CaptureFixture[str]) -> None:
    neg = tmp_path / 'neg.npy'
    arr = np.zeros(3, [('x', 'i4'), ('y', 'i4'), ('t', 'i8'), ('p', 'u1')])
    arr['x'], arr['y'] = -5, -3
    np.save(neg, arr)
    gif = str(tmp_path / 'o.gif')
    cases = [
        (['render', str(good), gif, '--fps', '0'], '--fps must be'),
        (['render', str(good), gif, '--scale', '100000'], '--scale 1..16'),
        (['render', str(neg), str(tmp_path / 'o.png')], 'coordinates must be 0..65535'),
        (['info', str(tmp_path / 'none.npz')], 'no such file'),
        (['convert', str(good), str(tmp_path / 'out.txt')], "unknown output format '.txt'"),
        (['-q', 'simulate'], 'the following arguments are required: scene, out'),
    ]
    for argv, why in cases:
        assert _status(events.main, argv) == 2, argv
        assert why in capsys.readouterr().err, argv


@pytest.mark.ros
def test_record(tmp_path: Path, ros_domain: int, capsys: pytest.CaptureFixture[str]) -> None:
    bag = tmp_path / 'bag'
    cases = [
        (['bad topic!!', '-o', str(bag), '--duration', '1'], "topic 'bad topic!!'"),
        (['/x', '-o', str(bag), '--duration', '-1'], '--duration must be > 0'),
        (['/x', '-o', str(bag), '--max-messages', '0'], '--max-messages >= 1'),
        (['/x', '-o', str(bag), '--duration', '1', '--ros-args', '--bogus'], 'not ROS arguments'),
    ]
    for argv, why in cases:
        assert _status(record.main, argv) == 2, argv
        assert why in capsys.readouterr().err, argv
    assert not bag.exists()  # refused before the bag was made
