"""`pty:PATH`: the far end of a serial cable, as a pseudo-terminal (POSIX only).

Opening it makes a pseudo-terminal pair, keeps the master side and points a
symbolic link at `PATH` to the slave side, so that whatever would open a real
serial port opens `PATH:BAUD` instead: the simulator plays a flight
controller on one end and the autopilot's serial link reads the other, with
no socat and no hardware. The slave is raw (no echo, no line editing), as a
USB serial adapter is. Closing the link removes the symbolic link and closes
the master, which the other end sees as the device going away.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import termios
import tty
from pathlib import Path

from drivers.links.base import Link
from drivers.links.url import ConnectionUrl, LinkError

READ_BYTES = 4096
# What the master holds back when the terminal's buffer is full: past it, chunks are refused.
HIGH_WATER_BYTES = 16 * 1024


class PtyLink(Link):
    stream = True

    def __init__(self, url: ConnectionUrl, queue_chunks: int = 1024) -> None:
        super().__init__(url, queue_chunks)
        if url.scheme != "pty":
            raise LinkError(f"{url}: not a pty link")
        self.path = Path(url.device)
        self._master = -1
        self._slave = -1
        self._loop: asyncio.AbstractEventLoop | None = None
        # The tail of a chunk the terminal took only part of: it goes out first, when the
        # terminal has room again, so every chunk handed over arrives whole and in order.
        self._pending = bytearray()

    @property
    def slave_name(self) -> str:
        return os.ttyname(self._slave)

    async def _open(self) -> None:
        if self.path.exists() and not self.path.is_symlink():
            raise LinkError(f"{self.url}: {self.path} exists and is not a symbolic link")
        try:
            self._master, self._slave = os.openpty()
            tty.setraw(self._slave, termios.TCSANOW)
            os.set_blocking(self._master, False)
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
            self.path.symlink_to(os.ttyname(self._slave))
        except OSError as exc:
            self._close()
            raise LinkError(f"{self.url}: cannot make a pseudo-terminal: {exc.strerror}") from None
        self._loop = asyncio.get_running_loop()
        self._loop.add_reader(self._master, self._read_ready)
        self._up = True

    def _read_ready(self) -> None:
        try:
            data = os.read(self._master, READ_BYTES)
        except BlockingIOError:
            return
        except OSError:
            # EIO: nobody holds the slave open right now (the other end closed it). The
            # slave fd we keep makes that rare; keep reading once somebody opens it again.
            return
        if data:
            self._deliver(data)

    def _send(self, data: bytes) -> bool:
        if self._pending:
            if len(self._pending) + len(data) > HIGH_WATER_BYTES:
                return False  # nobody is reading: refuse whole chunks, never a chunk's part
            self._pending += data
            return True
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            return False  # the terminal's buffer is full: nobody is reading
        except OSError as exc:
            self._error(exc)
            return False
        if written < len(data):
            self._pending += data[written:]
            if self._loop is not None:
                self._loop.add_writer(self._master, self._write_ready)
        return True

    @property
    def pending_bytes(self) -> int:
        return len(self._pending)

    def _write_ready(self) -> None:
        try:
            written = os.write(self._master, self._pending)
        except BlockingIOError:
            return
        except OSError as exc:
            self._error(exc)
            written = len(self._pending)  # the far end is gone: what is left is lost
        del self._pending[:written]
        if not self._pending and self._loop is not None:
            self._loop.remove_writer(self._master)

    def _close(self) -> None:
        if self._loop is not None and self._master >= 0:
            self._loop.remove_reader(self._master)
            self._loop.remove_writer(self._master)
        with contextlib.suppress(OSError):
            if self.path.is_symlink():
                self.path.unlink()
        for fd in (self._master, self._slave):
            if fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self._master = self._slave = -1
