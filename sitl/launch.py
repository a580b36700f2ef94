"""Starting and stopping the two processes: the simulator and the autopilot.

Both run as real processes (`python -m sitl`, `python -m autopilot`) talking
over UDP on 127.0.0.1, exactly as a user starts them by hand. The simulator
never imports the autopilot: it only knows its command line.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import IO

STOP_TIMEOUT_S = 10.0


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 that nothing is bound to right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Process:
    """A child process with its output in a file, stopped by SIGINT (or `sig`) then SIGKILL.

    `own_group` starts it in a process group of its own, so a terminal's Ctrl-C (SIGINT
    to the foreground group) reaches only the launcher, which then stops it with one
    signal: a second one, arriving while the child shuts down, is what printed
    KeyboardInterrupt tracebacks.
    """

    def __init__(
        self, name: str, args: Sequence[str], output: Path | None = None, *, own_group: bool = False
    ) -> None:
        self.name = name
        self.args = [sys.executable, *args]
        self.output_path = output
        self._output: IO[bytes] | None = output.open("wb") if output is not None else None
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self.popen = subprocess.Popen(
            self.args,
            stdout=self._output if self._output is not None else None,
            stderr=subprocess.STDOUT if self._output is not None else None,
            env=env,
            process_group=0 if own_group else None,
        )

    @property
    def returncode(self) -> int | None:
        return self.popen.poll()

    def stop(self, timeout_s: float = STOP_TIMEOUT_S, sig: int = signal.SIGINT) -> int:
        """Ask the process to stop (`sig`), wait, kill it if it does not; its exit code."""
        if self.popen.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.popen.send_signal(sig)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(timeout_s)
        if self._output is not None:
            self._output.close()
        return int(self.popen.returncode)

    def tail(self, lines: int = 5) -> str:
        if self.output_path is None or not self.output_path.exists():
            return ""
        text = self.output_path.read_text(encoding="utf-8", errors="replace")
        return "\n".join(text.strip().splitlines()[-lines:])
