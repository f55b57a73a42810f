"""The device end of a pseudo-terminal: how a simulated USB serial device plugs in and talks.

ROS-free. Shared by the simulated M5Stick (evlc_ros.hw.m5stick_sim) and the simulated servo
controller (evlc_ros.hw.servo_sim), so that the host's real serial path (pyserial on a
device path) runs against them: ``plug`` opens a pty, points a stable symlink at it (what
the host opens, as it would open ``/dev/ttyUSB0``), prints the device's boot banner and
starts the firmware's thread, which splits what the host writes into lines; ``unplug``
closes it (the host sees the error it would see when the cable is pulled).
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import select
import threading
import tty
from collections import Counter
from pathlib import Path
from typing import Any

from evlc_ros.hw.m5stick_proto import MAX_LINE  # both devices' line limit


class PtyDevice:
    """A device on the far end of a pty; subclasses give its firmware (:meth:`_line`).

    Args:
        path: where to put the symlink to the pty (stable across replugs).
        banner: what the device prints at power-up (b'': nothing).
        name: the firmware thread's name.
        poll_s: how long the firmware waits for input before :meth:`_tick` runs.
    """

    def __init__(self, path: str | Path, *, banner: bytes, name: str, poll_s: float) -> None:
        self.path = Path(path)
        self._banner = banner
        self._name = name
        self.poll_s = poll_s
        self._lock = threading.RLock()
        self._master = -1
        self._slave = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self.stats: Counter[str] = Counter()
        self.log: list[Any] = []

    @property
    def connected(self) -> bool:
        """Whether the cable is in."""
        return self._master >= 0

    # -- power and cable --------------------------------------------------------------------
    def plug(self) -> None:
        """Power up on a new pty (banner first) and point ``path`` at it."""
        master, slave = os.openpty()
        tty.setraw(slave)
        tty.setraw(master)
        # A host that does not read must not block the firmware: a full pty drops output.
        fcntl.fcntl(master, fcntl.F_SETFL, fcntl.fcntl(master, fcntl.F_GETFL) | os.O_NONBLOCK)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + '.new')
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        tmp.symlink_to(os.ttyname(slave))
        tmp.replace(self.path)
        with self._lock:
            self._master, self._slave = master, slave
            self._powered_up()
            if self._banner:
                self._write(self._banner)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()
        self.stats['plugs'] += 1

    def unplug(self) -> None:
        """Pull the cable: the pty goes away (the host sees an error)."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        with self._lock:
            for fd in (self._master, self._slave):
                if fd >= 0:
                    with contextlib.suppress(OSError):
                        os.close(fd)
            self._master = self._slave = -1
            self._powered_down()
        with contextlib.suppress(FileNotFoundError):
            self.path.unlink()

    def close(self) -> None:
        """The same as :meth:`unplug`."""
        self.unplug()

    # -- faults -----------------------------------------------------------------------------
    def send_garbage(self, data: bytes) -> None:
        """Write arbitrary bytes to the host (line noise, a crash dump)."""
        with self._lock:
            self._write(data)

    # -- the firmware -----------------------------------------------------------------------
    def _write(self, data: bytes) -> None:
        """Write to the host (lock held); a full pty buffer (nobody reading) drops it."""
        if self._master < 0:
            return
        try:
            os.write(self._master, data)
        except BlockingIOError:
            self.stats['tx_overflow'] += 1
        except OSError:
            self.stats['tx_errors'] += 1

    def _run(self) -> None:
        buf = b''
        master = self._master
        while not self._stop.is_set():
            try:
                ready, _, _ = select.select([master], [], [], self.poll_s)
                chunk = os.read(master, 4096) if ready else b''
            except BlockingIOError:
                chunk = b''
            except OSError:  # unplugged
                return
            buf += chunk
            while b'\n' in buf:
                line, buf = buf.split(b'\n', 1)
                self._line(line)
            if len(buf) > MAX_LINE:
                buf = b''
                self.stats['overlong'] += 1
            self._tick()

    def _powered_up(self) -> None:
        """Lock held: the device's state at power-up."""

    def _powered_down(self) -> None:
        """Lock held: what the device's state becomes when its power goes."""

    def _line(self, line: bytes) -> None:
        """One line from the host (without its newline); the firmware's reply goes out here."""
        raise NotImplementedError

    def _tick(self) -> None:
        """After every wait for input (at least every ``poll_s``): the firmware's timers."""
