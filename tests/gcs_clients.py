"""Real ground-station software against the real processes: a launcher and MAVProxy, headless.

`Boat` starts `python -m autopilot` and then `python -m sitl` in real time (or
sped up, another boat with `sim_args=["--config", FILE]`), as `sitl.run` does:
the simulator only once the autopilot listens.
`MavProxy` runs `.venv/bin/mavproxy.py` with its console on pipes: commands go
to its stdin, a thread collects its stdout, and `expect` waits for a line
matching a pattern, always with a deadline. Every process is stopped on the way
out (SIGINT, then SIGKILL after a bound).
"""

from __future__ import annotations

import contextlib
import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

from autopilot_harness import REPO, free_udp_port

from sitl.run import udp_port_bound

MAVPROXY = Path(sys.executable).with_name("mavproxy.py")
STOP_TIMEOUT_S = 10.0


def _stop(process: subprocess.Popen[str]) -> int:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(STOP_TIMEOUT_S)
    return int(process.returncode)


class Boat:
    """The autopilot and the simulator, as two processes over UDP on 127.0.0.1."""

    def __init__(
        self,
        work: Path,
        gcs: Sequence[str],
        *,
        speedup: float = 1.0,
        autopilot_args: Sequence[str] = (),
        config_text: str | None = None,
        sim_args: Sequence[str] = (),
    ) -> None:
        self.work = work
        work.mkdir(parents=True, exist_ok=True)
        self.sim_port = free_udp_port()
        self.log_dir = work / "logs"
        self.state_dir = work / "state"
        args = [
            sys.executable, "-m", "autopilot", "--sim", f"udpin:127.0.0.1:{self.sim_port}",
            "--log-dir", str(self.log_dir), "--state-dir", str(self.state_dir),
        ]  # fmt: skip
        for url in gcs:
            args += ["--gcs", url]
        if config_text is not None:
            config = work / "autopilot.toml"
            config.write_text(config_text, encoding="utf-8")
            args += ["--config", str(config)]
        self.autopilot_out = (work / "autopilot.out").open("w")
        self.autopilot = subprocess.Popen(
            [*args, *autopilot_args], cwd=REPO, stdout=self.autopilot_out,
            stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        deadline = time.monotonic() + 20.0
        while not udp_port_bound(self.sim_port):
            assert self.autopilot.poll() is None, self.output()
            assert time.monotonic() < deadline, "the autopilot never bound its HIL port"
            time.sleep(0.05)
        self.sim_out = (work / "sitl.out").open("w")
        self.sim = subprocess.Popen(
            [
                sys.executable, "-m", "sitl", "--connect", f"udpout:127.0.0.1:{self.sim_port}",
                "--speedup", repr(speedup), *sim_args,
            ],
            cwd=REPO, stdout=self.sim_out, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip

    def output(self) -> str:
        if not self.autopilot_out.closed:
            self.autopilot_out.flush()
        return (self.work / "autopilot.out").read_text()

    def tlogs(self) -> list[Path]:
        return sorted(self.log_dir.glob("*.tlog"))

    def stop(self) -> tuple[int, int]:
        codes = (_stop(self.sim), _stop(self.autopilot))
        self.sim_out.close()
        self.autopilot_out.close()
        return codes

    def __enter__(self) -> Boat:
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.sim.poll() is None or self.autopilot.poll() is None:
            self.stop()


class MavProxy:
    """MAVProxy with its console on pipes (no GUI, no state on disk)."""

    def __init__(self, master: str, work: Path, *, modules: str = "") -> None:
        default = "param,wp,mode,arm,rc,cmdlong,signing,misc,link"
        self.lines: list[str] = []
        self._queue: queue.Queue[str] = queue.Queue()
        self.process = subprocess.Popen(
            [
                sys.executable, str(MAVPROXY), f"--master={master}", "--no-state",
                f"--default-modules={modules or default}", "--source-system=255",
            ],
            cwd=work, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True, bufsize=1, env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )  # fmt: skip
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._seen = 0

    def _read(self) -> None:
        assert self.process.stdout is not None
        for line in self.process.stdout:
            self._queue.put(line.rstrip("\n"))

    def send(self, command: str) -> int:
        """Type a command; returns a mark: `expect(..., since=mark)` looks only after it."""
        self._collect()
        mark = len(self.lines)
        assert self.process.stdin is not None
        self.process.stdin.write(command + "\n")
        self.process.stdin.flush()
        return mark

    def _collect(self) -> None:
        while True:
            try:
                self.lines.append(self._queue.get_nowait())
            except queue.Empty:
                return

    def expect(self, pattern: str, since: int = 0, timeout_s: float = 10.0) -> re.Match[str]:
        """The first line from `since` on matching `pattern`; fails after the deadline."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        index = since
        while True:
            self._collect()
            while index < len(self.lines):
                match = regex.search(self.lines[index])
                index += 1
                if match:
                    return match
            left = deadline - time.monotonic()
            if left <= 0:
                tail = "\n".join(self.lines[-30:])
                raise AssertionError(
                    f"MAVProxy never printed /{pattern}/ in {timeout_s} s:\n{tail}"
                )
            with contextlib.suppress(queue.Empty):
                self.lines.append(self._queue.get(timeout=min(left, 0.2)))

    def poll(self, command: str, pattern: str, timeout_s: float = 10.0) -> re.Match[str]:
        """Type `command` again and again (a status, a `param show`) until its answer
        matches `pattern`; fails after the deadline."""
        deadline = time.monotonic() + timeout_s
        while True:
            mark = self.send(command)
            with contextlib.suppress(AssertionError):
                # The answer's lines come on the reader's queue: waited on, one second each.
                return self.expect(pattern, mark, timeout_s=1.0)
            if time.monotonic() > deadline:
                raise AssertionError(f"`{command}` never showed /{pattern}/:\n{self.text(mark)}")

    def text(self, since: int = 0) -> str:
        self._collect()
        return "\n".join(self.lines[since:])

    def stop(self) -> int:
        if self.process.poll() is None:
            # MAVProxy's own way out; _stop's signals after the bound when it does not take it.
            with contextlib.suppress(BrokenPipeError, subprocess.TimeoutExpired, AssertionError):
                self.send("exit")
                self.process.wait(3.0)
        return _stop(self.process)

    def __enter__(self) -> MavProxy:
        return self

    def __exit__(
        self,
        _type: type[BaseException] | None,
        _exc: BaseException | None,
        _tb: TracebackType | None,
    ) -> None:
        self.stop()
