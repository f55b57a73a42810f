"""sensor_msgs/Image <-> numpy, in one place (no cv_bridge wheel exists for the venv)."""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import Image

# encoding -> (channels, dtype)
ENCODINGS: dict[str, tuple[int, Any]] = {
    'mono8': (1, np.uint8),
    'mono16': (1, np.uint16),
    'rgb8': (3, np.uint8),
    'bgr8': (3, np.uint8),
    'rgba8': (4, np.uint8),
    'bgra8': (4, np.uint8),
    '8UC1': (1, np.uint8),
    '8UC3': (3, np.uint8),
    '16UC1': (1, np.uint16),
    '32FC1': (1, np.float32),
}


def image_to_numpy(msg: Image) -> npt.NDArray[Any]:
    """The pixels of ``msg`` as an (h, w) or (h, w, c) array (a copy, native byte order).

    Raises:
        ValueError: unknown encoding, an empty image, or a data size that does not match the
            header.
    """
    if msg.encoding not in ENCODINGS:
        raise ValueError(f'unsupported image encoding {msg.encoding!r}')
    channels, dtype = ENCODINGS[msg.encoding]
    if msg.width == 0 or msg.height == 0:
        raise ValueError(f'empty image: {msg.width}x{msg.height}')
    dt = np.dtype(dtype).newbyteorder('>' if msg.is_bigendian else '<')
    row = msg.width * channels * dt.itemsize
    if msg.step < row or len(msg.data) < msg.step * msg.height:
        raise ValueError(
            f'image data of {len(msg.data)} bytes does not fit {msg.width}x{msg.height} '
            f'{msg.encoding} with step {msg.step}'
        )
    buf = np.frombuffer(bytes(msg.data), np.uint8, msg.step * msg.height).reshape(
        msg.height, msg.step
    )
    arr = buf[:, :row].copy().view(dt).reshape(msg.height, msg.width, channels)
    arr = arr.astype(dt.newbyteorder('='), copy=False)
    return arr[:, :, 0] if channels == 1 else arr


def numpy_to_image(arr: npt.NDArray[Any], encoding: str, header: Any = None) -> Image:
    """An Image message holding ``arr`` (h, w) or (h, w, c) in ``encoding``.

    Raises:
        ValueError: the array's shape or dtype does not match the encoding.
    """
    if encoding not in ENCODINGS:
        raise ValueError(f'unsupported image encoding {encoding!r}')
    channels, dtype = ENCODINGS[encoding]
    a = np.ascontiguousarray(arr)
    shape_ok = a.ndim == 2 if channels == 1 else a.ndim == 3 and a.shape[2] == channels
    if not shape_ok or a.dtype != np.dtype(dtype):
        raise ValueError(f'array {a.shape} {a.dtype} is not {encoding}')
    msg = Image()
    if header is not None:
        msg.header = header
    msg.height, msg.width = int(a.shape[0]), int(a.shape[1])
    msg.encoding = encoding
    msg.is_bigendian = False
    msg.step = int(a.shape[1] * channels * a.dtype.itemsize)
    msg.data = a.astype(a.dtype.newbyteorder('<'), copy=False).tobytes()
    return msg
