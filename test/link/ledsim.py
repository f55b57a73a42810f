"""A deliberately plain LED-to-events model for the link tests.

The real sensor model is evlc_ros.events.sim; here each rising edge makes every pixel of a
blob fire ON events after a jittered latency, each falling edge OFF events; plus uniform
background noise.
"""

from __future__ import annotations

import numpy as np

from evlc_ros.events.types import EVENT_DTYPE, EventArray


def led_events(
    t_us: np.ndarray,
    level: np.ndarray,
    x0: float,
    y0: float,
    rng: np.random.Generator,
    radius: float = 2.0,
    latency_us: float = 60.0,
    jitter_us: float = 8.0,
    events_per_edge: int = 2,
    speed_px_s: tuple[float, float] = (0.0, 0.0),
    keep: float = 1.0,
) -> EventArray:
    """Events of one LED blob driven by an edge schedule."""
    r = int(np.ceil(radius))
    gy, gx = np.mgrid[-r : r + 1, -r : r + 1]
    inside = gx**2 + gy**2 <= radius**2 + 1e-9
    px, py = gx[inside].ravel(), gy[inside].ravel()
    chunks = []
    for t, lv in zip(t_us.tolist(), level.tolist(), strict=True):
        n = px.size * events_per_edge
        tt = t + latency_us + np.abs(rng.normal(0.0, jitter_us, n))
        cx = x0 + speed_px_s[0] * t * 1e-6
        cy = y0 + speed_px_s[1] * t * 1e-6
        xs = np.repeat(px, events_per_edge) + np.rint(cx)
        ys = np.repeat(py, events_per_edge) + np.rint(cy)
        sel = rng.random(n) < keep
        e = np.zeros(int(sel.sum()), EVENT_DTYPE)
        e['x'], e['y'], e['t'], e['p'] = xs[sel], ys[sel], tt[sel], lv
        chunks.append(e)
    out = np.concatenate(chunks)
    return out[np.argsort(out['t'], kind='stable')]


def noise_events(
    t0: int, t1: int, rate_hz_px: float, width: int, height: int, rng: np.random.Generator
) -> EventArray:
    """Uniform background activity."""
    n = rng.poisson(rate_hz_px * width * height * (t1 - t0) * 1e-6)
    e = np.zeros(n, EVENT_DTYPE)
    e['x'] = rng.integers(0, width, n)
    e['y'] = rng.integers(0, height, n)
    e['t'] = rng.integers(t0, t1, n)
    e['p'] = rng.integers(0, 2, n)
    return e


def merge(*arrays: EventArray) -> EventArray:
    """Time-ordered union."""
    e = np.concatenate(arrays)
    return e[np.argsort(e['t'], kind='stable')]
