"""The simulated RGB camera against the env's sensing: landmark bits, bearings, occlusion."""

from __future__ import annotations

import numpy as np
import pytest

from evlc_ros.perception.landmarks import LandmarkDetector
from evlc_ros.swing import geometry
from evlc_ros.world.occlusion import env_view
from evlc_ros.world.rgbcam import SimRgbCamera
from evlc_ros.world.state import Disc, Phase, WorldState, from_env_layout


def _state(robots: tuple[Disc, ...], landmarks: tuple[Disc, ...]) -> WorldState:
    return WorldState(0, 0, Phase.SENSE, 0, 0, 1, robots, landmarks)


def test_random_layouts_agree_with_the_env() -> None:
    rng = np.random.default_rng(5)
    det = LandmarkDetector()
    cams = {n: SimRgbCamera(n) for n in (1, 2, 3)}
    agree = total = 0
    for _ in range(6):
        st = _state(*from_env_layout(geometry.sample_layout(rng), rng.uniform(0, 180, 3)))
        for r in st.robots:
            img = cams[r.id].render(st, rng)
            assert img.shape == (480, 640, 3)
            assert img.dtype == np.uint8
            d = det.detect(img, cams[r.id].camera())
            v = env_view(st, r.id)
            total += 1
            agree += d.visible_bits == v.landmark_bits
            for lm in d.landmarks:
                if lm.id in v.landmarks and lm.area_px < 2e4:  # near posts: see the docs
                    assert lm.bearing_deg == pytest.approx(v.landmarks[lm.id], abs=2.0)
    assert agree >= total - 1


def test_nearer_disc_hides_the_farther_one_and_own_disc_is_ignored() -> None:
    me = Disc(1, 0.0, 0.0, yaw_deg=0.0)
    red = Disc(0, 0.6, 0.0)
    green = Disc(1, 0.3, 0.0)  # right in front of the red one: hides it
    blue = Disc(2, 0.4, 0.2)
    cam = SimRgbCamera(1)
    st = _state((me,), (red, green, blue))
    d = LandmarkDetector().detect(cam.render(st, np.random.default_rng(0)), cam.camera())
    assert d.visible_bits == 0b110 == env_view(st, 1).landmark_bits
    bearing = {lm.id: lm.bearing_deg for lm in d.landmarks}
    assert bearing[1] == pytest.approx(0.0, abs=0.5)
    assert bearing[2] == pytest.approx(np.degrees(np.arctan2(0.2, 0.4)), abs=1.0)


def test_a_robot_in_front_hides_a_landmark_and_calibration_matches() -> None:
    me = Disc(1, 0.0, 0.0, yaw_deg=90.0)
    other = Disc(2, 0.0, 0.25, yaw_deg=-90.0)
    cam = SimRgbCamera(1, 320, 240)
    st = _state((me, other), (Disc(0, 0.0, 0.5),))
    img = cam.render(st, np.random.default_rng(0))
    assert LandmarkDetector().detect(img, cam.camera()).visible_bits == 0
    cal = cam.calibration()
    assert (cal.width, cal.height) == (320, 240)
    assert cal.k[2] == pytest.approx(159.5)
    assert cal.fx == pytest.approx(160 / np.tan(np.radians(40)))
