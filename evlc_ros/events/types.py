"""The one event representation of evlc_ros: structured numpy dtypes for CD and trigger events.

Every layer (codec, bags, simulator, decoder, nodes) passes events as 1-D numpy arrays of
:data:`EVENT_DTYPE` and external triggers as arrays of :data:`TRIGGER_DTYPE`. Timestamps are
sensor time in microseconds as int64, already unwrapped across the 2^24 us EVT 3.0 TIME_HIGH
rollover, so they only grow (within a stream) and never wrap.
"""

from __future__ import annotations

from typing import Any, Final

import numpy as np
import numpy.typing as npt

#: A contrast-detection (CD) event: pixel column ``x``, row ``y``, time ``t`` in microseconds
#: (int64, unwrapped) and polarity ``p`` (0 = OFF, darker; 1 = ON, brighter). Packed, 13 bytes.
EVENT_DTYPE: Final = np.dtype([('x', '<u2'), ('y', '<u2'), ('t', '<i8'), ('p', 'u1')])

#: An external-trigger event: time ``t`` in microseconds (int64, unwrapped), edge ``p``
#: (0 = falling, 1 = rising, the EVT 3.0 value bit) and trigger channel ``id`` (0-15).
TRIGGER_DTYPE: Final = np.dtype([('t', '<i8'), ('p', 'u1'), ('id', 'u1')])

#: Polarity values.
OFF: Final = 0
ON: Final = 1

#: Sensor resolutions (width, height) of the cameras evlc_ros meets.
GEN4_RESOLUTION: Final = (1280, 720)  # IMX636 / EVK4
GEN3_RESOLUTION: Final = (640, 480)

#: The EVT 3.0 TIME_HIGH/TIME_LOW counter wraps after 2^24 microseconds (about 16.8 s).
TIME_WRAP_US: Final = 1 << 24

#: Arrays of the two dtypes (numpy has no way to type the fields; this documents intent).
EventArray = npt.NDArray[np.void]
TriggerArray = npt.NDArray[np.void]


def empty_events(n: int = 0) -> EventArray:
    """Return a zeroed event array of length ``n``."""
    return np.zeros(n, dtype=EVENT_DTYPE)


def empty_triggers(n: int = 0) -> TriggerArray:
    """Return a zeroed trigger array of length ``n``."""
    return np.zeros(n, dtype=TRIGGER_DTYPE)


def make_events(x: Any, y: Any, t: Any, p: Any) -> EventArray:
    """Build an event array from four array-likes of equal length.

    Args:
        x: Pixel columns.
        y: Pixel rows.
        t: Times in microseconds.
        p: Polarities, 0 (OFF) or 1 (ON); any non-zero value is taken as ON.

    Returns:
        A new array of :data:`EVENT_DTYPE`.

    Raises:
        ValueError: When the lengths differ, or a coordinate does not fit the dtype's uint16
            (a negative one would wrap to 65535 and below).
    """
    xs, ys, ts, ps = (np.asarray(a).ravel() for a in (x, y, t, p))
    n = xs.size
    if not ys.size == ts.size == ps.size == n:
        raise ValueError(f'x, y, t, p lengths differ: {xs.size}, {ys.size}, {ts.size}, {ps.size}')
    for name, c in (('x', xs), ('y', ys)):
        narrow = c.dtype.kind == 'u' and c.dtype.itemsize <= 2  # fits: no check to pay for
        if n and not narrow and not (c.min() >= 0 and c.max() <= 0xFFFF):
            raise ValueError(f'{name} coordinates must be 0..65535, got {c.min()}..{c.max()}')
    out = np.empty(n, dtype=EVENT_DTYPE)
    out['x'] = xs
    out['y'] = ys
    out['t'] = ts
    out['p'] = ps != 0
    return out


def make_triggers(t: Any, p: Any, trigger_id: Any = 0) -> TriggerArray:
    """Build a trigger array from times, edges and channel ids (``trigger_id`` may be scalar).

    Raises:
        ValueError: When the lengths differ.
    """
    ts = np.asarray(t).ravel()
    ps = np.asarray(p).ravel()
    ids = np.broadcast_to(np.asarray(trigger_id), ts.shape)
    if ps.size != ts.size:
        raise ValueError(f't and p lengths differ: {ts.size}, {ps.size}')
    out = np.empty(ts.size, dtype=TRIGGER_DTYPE)
    out['t'] = ts
    out['p'] = ps != 0
    out['id'] = ids
    return out


def as_events(a: Any) -> EventArray:
    """Return ``a`` as a 1-D array of :data:`EVENT_DTYPE`, converting field by field if needed.

    Accepts any structured array with fields ``x``, ``y``, ``t``, ``p`` (other dtypes and
    field orders, e.g. Metavision's ``EventCD``).

    Raises:
        TypeError: When ``a`` lacks one of the fields.
    """
    arr = np.asarray(a)
    if arr.dtype == EVENT_DTYPE:
        return arr.reshape(-1)
    names = arr.dtype.names or ()
    missing = [f for f in ('x', 'y', 't', 'p') if f not in names]
    if missing:
        raise TypeError(f'not an event array: fields {missing} missing from dtype {arr.dtype}')
    return make_events(arr['x'], arr['y'], arr['t'], arr['p'])


def as_triggers(a: Any) -> TriggerArray:
    """Return ``a`` as a 1-D array of :data:`TRIGGER_DTYPE` (``id`` defaults to 0).

    Raises:
        TypeError: When ``a`` lacks ``t`` or ``p``.
    """
    arr = np.asarray(a)
    if arr.dtype == TRIGGER_DTYPE:
        return arr.reshape(-1)
    names = arr.dtype.names or ()
    if 't' not in names or 'p' not in names:
        raise TypeError(f'not a trigger array: dtype {arr.dtype} needs fields t and p')
    return make_triggers(arr['t'], arr['p'], arr['id'] if 'id' in names else 0)
