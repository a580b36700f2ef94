"""A bug in drivers/links/pty.py, for the lead (the FC path found it; the links are not ours).

`PtyLink._send` returns False when `os.write` took only part of the chunk (the
terminal's buffer was nearly full), but the part it took is on the wire: the far end
receives a packet's head with no tail, while the sender counts the whole chunk as
dropped. A stream link must send a chunk whole or not at all (drivers/links/base.py:
"What has been handed over goes out in order"). Strict xfail: it fails once fixed, so
the mark comes off with the fix. Instant.
"""

from __future__ import annotations

import asyncio
import os
from pathlib import Path

import pytest

from drivers.links.pty import PtyLink


@pytest.mark.xfail(strict=True, reason="PtyLink._send drops a partially written chunk's count "
                   "but not its bytes (drivers/links/pty.py)")  # fmt: skip
def test_a_chunk_the_pty_link_refused_never_reaches_the_far_end(tmp_path: Path) -> None:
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
            while True:
                try:
                    data = os.read(far, 65536)
                except BlockingIOError:
                    break
                if not data:
                    break
                received += data
        finally:
            os.close(far)
            link.close()
        return accepted, received

    accepted, received = asyncio.run(scenario())
    assert received == accepted
