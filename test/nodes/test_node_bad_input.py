"""Bad input to the nodes' callbacks: each is refused or used with a reason, none ends a node.

The nodes are built in this process and their callbacks called directly with the messages a
broken driver or a fault could send (no spinning needed: the callbacks are what an executor
would run, and an exception escaping one would end the node).
"""

from __future__ import annotations

import array
from typing import Any

import numpy as np
import pytest

from evlc_ros.events.evt3 import Evt3Encoder
from evlc_ros.events.types import EVENT_DTYPE

pytestmark = pytest.mark.ros


def _packet(width: int, height: int, seq: int, events: np.ndarray | None = None) -> Any:
    from event_camera_msgs.msg import EventPacket

    msg = EventPacket()
    msg.width, msg.height, msg.seq, msg.encoding = width, height, seq, 'evt3'
    enc = Evt3Encoder(64, 64)
    msg.events = array.array('B', enc.encode(events if events is not None else _events()))
    return msg


def _events() -> np.ndarray:
    ev = np.zeros(40, EVENT_DTYPE)
    ev['t'] = 1000 + np.arange(40) * 10
    ev['x'] = np.arange(40) % 64
    ev['y'] = 7
    ev['p'] = 1
    return ev


def test_decoder_packets_without_or_beyond_a_sensor_size(rclpy_context: Any) -> None:
    from sensor_msgs.msg import CameraInfo

    from evlc_ros.nodes.decoder import DecoderNode

    node = DecoderNode(context=rclpy_context)
    try:
        node._on_packet(_packet(0, 0, 0))  # no size, none known: refused and reported
        assert node._stats['refused_packets'] == 1
        assert 'no size is known' in node._last_error
        info = CameraInfo()
        info.width, info.height = 64, 64
        node._on_info(info)
        node._on_packet(_packet(0, 0, 1))  # no size: the CameraInfo's
        assert node._stats['events'] == 40
        assert (node._link.config.width, node._link.config.height) == (64, 64)
        node._on_packet(_packet(65535, 65535, 2))  # beyond EVT 3.0: refused, no 128 GiB
        node._on_packet(_packet(2**32 - 1, 2**32 - 1, 3))
        assert node._stats['refused_packets'] == 3
        assert node._stats['events'] == 40
        node._on_packet(_packet(64, 64, 4))  # and it goes on
        assert node._stats['events'] == 80
        assert node._recent_events
        node._on_packet(_packet(128, 96, 5))  # a new sensor: the old debug events go
        assert len(node._recent_events) == 1  # this packet's only
        assert (node._link.config.width, node._link.config.height) == (128, 96)
        assert node._stats['refused_packets'] == 3
    finally:
        node.destroy_node()


def test_landmark_images_opencv_cannot_take_and_bad_camera_info(rclpy_context: Any) -> None:
    from sensor_msgs.msg import CameraInfo

    from evlc_ros.nodes.landmark import LandmarkNode
    from evlc_ros.ros.image import numpy_to_image

    node = LandmarkNode(context=rclpy_context)
    try:
        empty = numpy_to_image(np.zeros((0, 4, 3), np.uint8), 'rgb8')
        node._on_image(empty)
        assert node._stats['refused_images'] == 1
        assert 'empty image' in node._last_error
        # a wide strip: resized to max_width its height rounded to 0 before (cv2.error)
        strip = numpy_to_image(np.full((1, 2000, 3), 90, np.uint8), 'rgb8')
        node._on_image(strip)
        assert node._stats['refused_images'] == 1
        assert node._stats['frames'] == 1
        info = CameraInfo()
        info.width, info.height = 640, 480
        info.k = [500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0]
        info.d = [0.1, 0.0, 0.0]  # 3 coefficients: OpenCV takes none of that length
        node._on_info(info)
        assert node._stats['refused_camera_info'] == 1
        assert node._camera is None  # the camera in use stays
        info.d = [0.1, 0.0, 0.0, 0.0, 0.0]
        node._on_info(info)
        assert node._camera is not None
        assert node._camera.distortion == (0.1, 0.0, 0.0, 0.0, 0.0)
        node._on_image(numpy_to_image(np.full((480, 640, 3), 90, np.uint8), 'rgb8'))
        assert node._stats['frames'] == 2
    finally:
        node.destroy_node()
