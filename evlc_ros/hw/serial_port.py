"""Opening and closing the host's USB serial ports, the same way for every device link.

Shared by the M5Stick's link (evlc_ros.hw.m5stick) and the servo's (evlc_ros.hw.servo):
``serial.serial_for_url`` so that a device path, a pty or ``loop://`` works; non-blocking
reads; DTR and RTS held low *before* the port opens, because on ESP32 boards (the M5StickC
among them) they drive EN and GPIO0, the auto-reset, and opening with them high reboots the
device.
"""

from __future__ import annotations

import contextlib
from typing import Any, Final

import serial

#: What opening a port raises: a missing device, a refused pty, a malformed URL.
OPEN_ERRORS: Final = (serial.SerialException, OSError, ValueError)


def open_port(url: str, baudrate: int) -> Any:
    """Open ``url`` non-blocking with DTR and RTS held low; raises one of OPEN_ERRORS."""
    port = serial.serial_for_url(url, do_not_open=True, baudrate=baudrate, timeout=0,
                                 write_timeout=0.5)  # fmt: skip
    port.dtr = False
    port.rts = False
    port.open()
    return port


def close_port(port: Any) -> None:
    """Close ``port``, ignoring a device already gone."""
    with contextlib.suppress(serial.SerialException, OSError):
        port.close()


def port_fileno(port: Any) -> int | None:
    """The open port's file descriptor (None when closed or a URL without one)."""
    if port is None:
        return None
    try:
        return int(port.fileno())
    except (AttributeError, OSError, ValueError):  # loop:// and other URL handlers
        return None
