"""Exponential backoff between reconnection attempts: the one rule every device link follows.

ROS-free. The cameras (evlc_ros.hw.camera), the M5Stick's link and the servo's
(evlc_ros.hw.serial_port.SerialLink) reopen a lost device with it: after a connection that
worked breaks, the first retry comes after the shortest wait; each failed attempt doubles
the wait, up to a cap; a successful one resets it. So an unplugged device costs a few tries a
second at first and one every ``max_s`` once it stays away, and a replugged one is back
within that.
"""

from __future__ import annotations

import time
from collections.abc import Callable


class Backoff:
    """When the next attempt may be made.

    Args:
        min_s: the first wait, and the wait after a success.
        max_s: the longest wait.
        clock: monotonic clock, seconds (tests may pass their own).

    Raises:
        ValueError: ``min_s`` is not positive or ``max_s`` is below it.
    """

    def __init__(
        self, min_s: float, max_s: float, clock: Callable[[], float] = time.monotonic
    ) -> None:
        if not 0 < min_s <= max_s:
            raise ValueError(f'need 0 < min_s <= max_s, got {min_s} and {max_s}')
        self.min_s = min_s
        self.max_s = max_s
        self._clock = clock
        self.wait_s = min_s  # what the next failure waits
        self._next = float('-inf')

    def ready(self) -> bool:
        """Whether an attempt may be made now."""
        return self._clock() >= self._next

    @property
    def retry_in_s(self) -> float:
        """Seconds until the next attempt may be made (0 when it may be made now)."""
        return max(0.0, self._next - self._clock())

    def failed(self) -> None:
        """An attempt failed: wait the current interval, then double it (up to ``max_s``)."""
        self._next = self._clock() + self.wait_s
        self.wait_s = min(self.wait_s * 2, self.max_s)

    def lost(self) -> None:
        """A working connection broke: retry after the shortest wait, doubling from there."""
        self.wait_s = self.min_s
        self.failed()

    def succeeded(self) -> None:
        """An attempt worked: the next failure waits ``min_s`` again."""
        self.wait_s = self.min_s
