"""The pseudo-terminal an emulated bus sits on: the device and its link, the line's speed, bytes in and out.

A driver opens the pty's slave as its serial port; the emulator reads and writes the master. The slave
stays open and raw here: a pty whose slave fds are all closed reads EIO, and a cooked slave rewrites bytes
(CR into LF), buffers lines and echoes. ``link`` is a symlink to the current slave, like a udev
``/dev/serial/by-id`` name: unplugging closes the pty and removes the link, replugging opens a new pty and
points the link at it.

**The line's speed** is the one the client set on its side (:meth:`Pty.line_baud`): servos answer only at
their own Baud Rate. **Timing on the line:** replies are queued and written together (back-to-back, as
replies follow each other on a real bus); :meth:`Pty.pause` writes what is queued and waits (a servo's
Return Delay Time, a late reply). A pty carries bytes at once; with ``wire_baud`` each write first waits
for the time the instructions heard since the last write and the replies would take on a UART at that
rate (:func:`kinrig.servo.protocol.wire_ms`).
"""

from __future__ import annotations

import array
import contextlib
import fcntl
import os
import sys
import termios
import time
import tty
from pathlib import Path

from kinrig.servo import protocol as p

#: termios speed code → bits per second: every ``B<rate>`` constant of this platform's termios module
_SPEEDS = {getattr(termios, name): int(name[1:]) for name in dir(termios) if name[0] == "B" and name[1:].isdigit()}
#: where speed codes are the rates themselves (BSD, macOS) any speed read is the rate
_SPEED_IS_RATE = all(code == bps for code, bps in _SPEEDS.items())
#: Linux: the code of a speed set by number (``BOTHER``, as pyserial sets 250,000 or 4.5 Mbps), whose rate
#: only ``ioctl(TCGETS2)`` reads (``struct termios2``: c_ospeed is its 11th 32-bit word; the asm-generic
#: request number, as x86 and ARM have it)
_BOTHER, _TCGETS2 = (0o010000, 0x802C542A) if sys.platform.startswith("linux") else (None, None)


class Pty:
    """A pseudo-terminal (once :meth:`open`), its ``link`` if any, and the replies queued for it."""

    def __init__(self, link: Path | None = None, wire_baud: int | None = None) -> None:
        self.link = link
        #: if set, writes wait for the time the instructions and replies would take on a wire at this rate
        self.wire_baud = wire_baud
        self.path = ""  # the slave's path
        self.master = self.slave = -1
        self._parser = p.PacketParser()
        self._out = bytearray()
        self._wire_bytes = 0  # bytes of instructions heard, not yet "transmitted"

    @property
    def plugged(self) -> bool:
        return self.master >= 0

    def open(self) -> None:
        """A new pty (raw), the link pointed at it."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self.master, self.slave = master, slave
        self.path = os.ttyname(slave)
        self._parser = p.PacketParser()
        if self.link:
            tmp = self.link.with_name(self.link.name + ".new")
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
            os.symlink(self.path, tmp)
            os.replace(tmp, self.link)

    def close(self) -> None:
        """The link removed, the pty closed (a driver's open fds read EIO)."""
        if self.link:
            with contextlib.suppress(FileNotFoundError):
                self.link.unlink()
        for fd in (self.master, self.slave):
            if fd >= 0:
                os.close(fd)
        self.master = self.slave = -1

    def line_baud(self) -> int | None:
        """The baud rate the client set on the pty: every speed termios names (``B19200``, ``B230400``, …
        ``B4000000``), and on Linux one set by number (``BOTHER``) too.

        None only when the speed cannot be read: no pty (unplugged: nothing is read then either), or a code
        this platform's termios does not name and no termios2 to ask. The servos then answer at any speed:
        silencing them all would make a bus the emulator cannot read look like one with no servos on it.
        """
        try:
            code = termios.tcgetattr(self.slave)[5]  # ospeed: the speed the client transmits at
            if code in _SPEEDS:
                return _SPEEDS[code]
            if _SPEED_IS_RATE:
                return int(code)
            if code == _BOTHER and _TCGETS2 is not None:
                words = array.array("I", [0] * 11)
                fcntl.ioctl(self.slave, _TCGETS2, words)
                return int(words[10])
        except (termios.error, OSError, ValueError):  # ValueError: no pty (unplugged)
            pass
        return None

    def receive(self) -> list[p.Packet]:
        """The packets completed by what is waiting on the master (call when it is readable)."""
        try:
            data = os.read(self.master, 4096)
        except OSError:
            data = b""
        return self._parser.feed(data)

    def heard(self, num_bytes: int) -> None:
        """An instruction of ``num_bytes`` came in: with ``wire_baud`` the next write waits for it too."""
        self._wire_bytes += num_bytes

    def queue(self, packet: bytes) -> None:
        self._out += packet

    def flush(self) -> None:
        """Write the queued replies (after their wire time, with ``wire_baud``)."""
        if self._out and self.wire_baud:
            time.sleep(p.wire_ms(self._wire_bytes + len(self._out), self.wire_baud) / 1000.0)
            self._wire_bytes = 0
        if self._out and self.master >= 0:
            with contextlib.suppress(OSError):
                os.write(self.master, bytes(self._out))
        self._out.clear()

    def pause(self, seconds: float) -> None:
        """Write what is queued, then let ``seconds`` pass on the line."""
        self.flush()
        time.sleep(seconds)
