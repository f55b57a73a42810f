"""Random message contents and a neutral form to compare messages from any library.

Driven by the rosbags field definitions, which the suite proves equal to the rosidl ones, so
one walker builds and reads rclpy, rosbags and mcap_ros2 messages alike.
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np
from rosbags.interfaces import Nodetype

_INT_RANGES = {
    'int8': (-(2**7), 2**7 - 1),
    'uint8': (0, 2**8 - 1),
    'byte': (0, 2**8 - 1),
    'char': (0, 2**8 - 1),
    'int16': (-(2**15), 2**15 - 1),
    'uint16': (0, 2**16 - 1),
    'int32': (-(2**31), 2**31 - 1),
    'uint32': (0, 2**32 - 1),
    'int64': (-(2**63), 2**63 - 1),
    'uint64': (0, 2**64 - 1),
}
_ALPHABET = list('abcdefghijklmnopqrstuvwxyz_/0123456789 µé')


def _random_base(kind: str, rng: np.random.Generator) -> Any:
    if kind in _INT_RANGES:
        lo, hi = _INT_RANGES[kind]
        # Mostly the extremes' neighbourhood and zero: where codecs get widths wrong.
        pick = rng.integers(4)
        if pick == 0:
            return lo
        if pick == 1:
            return hi
        return int(rng.integers(lo, hi, endpoint=True, dtype=np.int64 if lo < 0 else np.uint64))
    if kind == 'float32':
        return float(np.float32(rng.uniform(-1e6, 1e6)))
    if kind == 'float64':
        return float(rng.uniform(-1e12, 1e12))
    if kind == 'bool':
        return bool(rng.integers(2))
    if kind == 'string':
        return ''.join(rng.choice(_ALPHABET, size=int(rng.integers(0, 16))))
    raise ValueError(f'unsupported base type {kind}')


def _random_node(store: Any, node: tuple[Any, Any], rng: np.random.Generator) -> Any:
    kind, args = node
    if kind == Nodetype.BASE:
        return _random_base(args[0], rng)
    if kind == Nodetype.NAME:
        return random_values(store, args, rng)
    if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        sub, size = args
        length = size if kind == Nodetype.ARRAY else int(rng.integers(0, 6))
        if kind == Nodetype.SEQUENCE and sub == (Nodetype.BASE, ('uint8', 0)):
            length = int(rng.integers(0, 300))  # byte payloads: exercise real lengths
        return [_random_node(store, sub, rng) for _ in range(length)]
    raise ValueError(f'unsupported node {node}')


def random_values(store: Any, msgtype: str, rng: np.random.Generator) -> dict[str, Any]:
    """Random field values of ``msgtype`` as nested dicts and lists."""
    _, fields = store.fielddefs[msgtype]
    return {name: _random_node(store, node, rng) for name, node in fields}


def _read_node(store: Any, node: tuple[Any, Any], value: Any) -> Any:
    kind, args = node
    if kind == Nodetype.BASE:
        if args[0] == 'float32':
            return float(np.float32(value))
        if args[0] == 'float64':
            return float(value)
        if args[0] == 'bool':
            return bool(value)
        if args[0] == 'string':
            return str(value)
        return int(value)
    if kind == Nodetype.NAME:
        return values_of(store, args, value)
    return [_read_node(store, args[0], v) for v in list(value)]


def values_of(store: Any, msgtype: str, msg: Any) -> dict[str, Any]:
    """Neutral form of a message object of any library (rclpy, rosbags, mcap_ros2)."""
    _, fields = store.fielddefs[msgtype]
    return {name: _read_node(store, node, getattr(msg, name)) for name, node in fields}


def _build_node(store: Any, node: tuple[Any, Any], value: Any, factory: Any) -> Any:
    kind, args = node
    if kind == Nodetype.BASE:
        return value
    if kind == Nodetype.NAME:
        return factory(store, args, value)
    sub = args[0]
    items = [_build_node(store, sub, v, factory) for v in value]
    if sub[0] == Nodetype.BASE and sub[1][0] not in ('string', 'bool'):
        return np.array(items, dtype=_numpy_dtype(sub[1][0]))
    return items


def _numpy_dtype(kind: str) -> Any:
    return {'float32': np.float32, 'float64': np.float64, 'byte': np.uint8, 'char': np.uint8}.get(
        kind, np.dtype(kind)
    )


def to_rosbags(store: Any, msgtype: str, values: dict[str, Any]) -> Any:
    """Build the rosbags message of ``msgtype`` holding ``values``."""
    _, fields = store.fielddefs[msgtype]
    kwargs = {name: _build_node(store, node, values[name], to_rosbags) for name, node in fields}
    return store.types[msgtype](**kwargs)


def rclpy_class(msgtype: str) -> Any:
    """The rclpy message class of ``pkg/msg/Name``."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def to_rclpy(store: Any, msgtype: str, values: dict[str, Any]) -> Any:
    """Build the rclpy message of ``msgtype`` holding ``values``."""
    _, fields = store.fielddefs[msgtype]
    msg = rclpy_class(msgtype)()
    for name, node in fields:
        value = _build_node(store, node, values[name], to_rclpy)
        if isinstance(value, np.ndarray):
            value = value.tolist()
        setattr(msg, name, value)
    return msg
