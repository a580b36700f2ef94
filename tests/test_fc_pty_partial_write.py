"""A pty link hands over whole chunks or none (drivers/links/base.py: "What has been
handed over goes out in order").

`os.write` on the master may take only part of a chunk when the terminal's buffer is
nearly full. The link then keeps the tail and writes it first once there is room, and
refuses whole chunks while that backlog is past its bound: the far end never sees a
packet's head without its tail. Instant.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

from drivers.links.pty import PtyLink


def test_a_pty_link_delivers_every_chunk_it_took_whole_and_none_it_refused(
    tmp_path: Path,
) -> None:
    async def scenario() -> tuple[bytes, bytes]:
        path = tmp_path / "tty"
        link = await PtyLink.open(f"pty:{path}")
        far = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # the far end, not reading yet
        accepted = b""
        try:
            for i in range(200):  # past the terminal's buffer: some chunks are refused
                chunk = bytes([i]) * 1000
                if link.send(chunk):
                    accepted += chunk
            received = b""
            for _ in range(10_000):  # the far end reads; the link writes its backlog
                try:
                    received += os.read(far, 65536)
                except BlockingIOError:
                    if not link.pending_bytes:
                        break
                await asyncio.sleep(0)
        finally:
            os.close(far)
            link.close()
        return accepted, received

    accepted, received = asyncio.run(scenario())
    assert received == accepted
