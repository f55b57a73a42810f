"""A node's health on /diagnostics, the way a robot engineer's tools expect it."""

from __future__ import annotations

from collections.abc import Callable, Mapping

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

# Levels as the message defines them (single bytes).
OK: bytes = DiagnosticStatus.OK
WARN: bytes = DiagnosticStatus.WARN
ERROR: bytes = DiagnosticStatus.ERROR


def warn_once(node: Node, text: str, last: str) -> str:
    """Log ``text`` as a warning unless it repeats ``last``; return it, the new last error.

    The one rule of every node for input it refuses: count it (the caller's counter), say why
    once while the same reason repeats, and keep the reason for ``last_error`` on /diagnostics.
    """
    if text != last:
        node.get_logger().warning(text)
    return text


class Diagnostics:
    """Publishes one DiagnosticStatus for the node every ``period_s`` seconds.

    ``report`` returns (level, message, values) when called; the values are shown as key/value
    pairs (counters, rates, the last error).
    """

    def __init__(
        self,
        node: Node,
        report: Callable[[], tuple[bytes, str, Mapping[str, object]]],
        period_s: float = 1.0,
        hardware_id: str = '',
    ) -> None:
        self._node = node
        self._report = report
        self._hardware_id = hardware_id
        self._pub = node.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self._timer = node.create_timer(period_s, self.publish)

    def publish(self) -> None:
        """Publish the current status now."""
        level, message, values = self._report()
        status = DiagnosticStatus(
            level=level,
            name=f'{self._node.get_namespace().rstrip("/")}/{self._node.get_name()}',
            message=message,
            hardware_id=self._hardware_id,
            values=[KeyValue(key=str(k), value=str(v)) for k, v in values.items()],
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self._node.get_clock().now().to_msg()
        self._pub.publish(arr)
