"""Line-of-sight geometry of the simulated world's sensors, ROS-free (metres, degrees).

The env's own sensing (:func:`evlc_ros.swing.geometry.sense`, 90 rays with occlusion) is the
truth the simulated cameras are judged against; :func:`env_view` runs it on a
:class:`~evlc_ros.world.state.WorldState`. :func:`led_hidden` is what the env has no notion of:
how much of a small LED a robot's camera sees past the discs in between.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from evlc_ros.events.sim.rigs import SIDES
from evlc_ros.swing import geometry
from evlc_ros.swing.layout import FOV_DEG
from evlc_ros.world.state import CM, Disc, WorldState

F64 = npt.NDArray[np.float64]

#: Samples across an LED's apparent width for partial occlusion.
LED_SAMPLES = 33


@dataclass(frozen=True, slots=True)
class EnvView:
    """What the env's ray casting says one robot sees.

    Attributes:
        landmark_bits: bit i set: landmark i seen.
        landmarks: landmark id -> bearing (degrees, positive left) of its visible part.
        robots: robot number -> bearing of its visible part.
    """

    landmark_bits: int
    landmarks: dict[int, float]
    robots: dict[int, float]


def env_view(state: WorldState, robot: int, fov_deg: float = FOV_DEG) -> EnvView:
    """The env's sensing (evlc_ros.swing.geometry.sense) of ``robot`` in ``state``."""
    discs = state.robots + state.landmarks
    pos = np.array([[d.x / CM, d.y / CM] for d in discs], np.float64)
    heads = np.array([r.yaw_deg for r in state.robots], np.float64)
    radius = max(d.radius for d in discs) / CM
    seen, bearing = geometry.sense(pos, heads, fov_deg, geometry.PIXELS, radius)
    i = [r.id for r in state.robots].index(robot)
    n = len(state.robots)
    robots = {d.id: float(bearing[i, k]) for k, d in enumerate(state.robots) if seen[i, k]}
    lms = {d.id: float(bearing[i, n + k]) for k, d in enumerate(state.landmarks) if seen[i, n + k]}
    return EnvView(sum(1 << j for j in lms), lms, robots)


def bearing_deg(eye: Disc, x: float, y: float) -> float:
    """Bearing of point (x, y) from ``eye``'s view axis, degrees in (-180, 180], + left."""
    a = math.degrees(math.atan2(y - eye.y, x - eye.x)) - eye.yaw_deg
    return (a + 180.0) % 360.0 - 180.0


def led_layout(robot: Disc, radius: float) -> list[tuple[str, float, float, float]]:
    """The robot's four LEDs (rigs.SIDES order): side name, world x, y and facing (degrees)."""
    out = []
    for side, a in SIDES:
        face = robot.yaw_deg + a
        r = math.radians(face)
        out.append((side, robot.x + radius * math.cos(r), robot.y + radius * math.sin(r), face))
    return out


def _segment_blocked(ox: float, oy: float, px: F64, py: F64, cx: F64, cy: F64, r: F64) -> F64:
    """(samples,) bool as float: the segment O -> P_k passes inside some disc (cx, cy, r)."""
    wx = px[:, None] - ox
    wy = py[:, None] - oy
    vx = cx[None, :] - ox
    vy = cy[None, :] - oy
    ww = np.maximum(wx * wx + wy * wy, 1e-18)
    # Closest point of the segment to each centre (t in [0, 1], never past the LED itself).
    t = np.clip((vx * wx + vy * wy) / ww, 0.0, 1.0)
    dx = vx - t * wx
    dy = vy - t * wy
    inside = (dx * dx + dy * dy) < (r * r)[None, :]
    return np.asarray(inside.any(axis=1), np.float64)


def led_hidden(
    eye: Disc,
    led_x: float,
    led_y: float,
    facing_deg: float,
    led_radius_m: float,
    blockers: list[Disc],
) -> tuple[float, str]:
    """How much of an LED ``eye``'s camera cannot see past ``blockers``, and from which side.

    The LED is a small disc facing ``facing_deg``; seen from the eye it is foreshortened to a
    horizontal chord of half-width ``led_radius_m * |cos(emission angle)|``. Each of
    ``LED_SAMPLES`` points along that chord is hidden when its line of sight passes inside a
    blocker (its own robot's disc included: that is what hides the LEDs facing away); the
    hidden share is weighted by the disc's chord lengths, i.e. it is the hidden area.

    Returns:
        (fraction hidden in [0, 1], image side it is cut from: 'left' or 'right').
    """
    dx, dy = eye.x - led_x, eye.y - led_y
    d = math.hypot(dx, dy)
    if d < 1e-9 or not blockers:
        return 0.0, 'left'
    f = math.radians(facing_deg)
    cos_em = (dx * math.cos(f) + dy * math.sin(f)) / d
    half = max(led_radius_m * abs(cos_em), 1e-6)
    # Unit vector to the eye's left across the line of sight (image left = larger bearing).
    lx, ly = dy / d, -dx / d
    s = np.linspace(-1.0, 1.0, LED_SAMPLES)
    w = np.sqrt(np.maximum(1.0 - s * s, 0.0)) + 1e-3
    px = led_x - s * half * lx
    py = led_y - s * half * ly
    cx = np.array([b.x for b in blockers])
    cy = np.array([b.y for b in blockers])
    r = np.array([b.radius for b in blockers])
    hid = _segment_blocked(eye.x, eye.y, px, py, cx, cy, r)
    frac = float((w * hid).sum() / w.sum())
    # s > 0 lies to the eye's right (px moves along -left); weigh where the hidden part sits.
    side = 'right' if float((w * hid * s).sum()) > 0 else 'left'
    return frac, side
