"""Drive the real `python -m autopilot` process: a fake lockstep simulator and a ground station.

The test is the clock: every frame advances `time_usec` by FRAME_USEC with
IMU_PER_FRAME HIL_SENSOR samples of a boat at rest, level, heading true north,
and a HIL_GPS 3D fix every GPS_PERIOD_USEC. Each frame is one UDP datagram to
the autopilot's simulator port; the reply is HIL_ACTUATOR_CONTROLS for the
frame's last HIL_SENSOR. The ground station is a UDP socket the autopilot's
`udpout:` link sends to; it answers to whatever address the autopilot sends from.

Every wait is a loop on a socket timeout until a condition or a deadline.
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink import mavutil

from drivers.hil import HIL_ACTUATOR_CONTROLS, decode_actuators, encode_gps, encode_sensor
from drivers.mavlink import Encoder, MAVLinkMessage, Parser
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample
from sitl.run import udp_port_bound

REPO = Path(__file__).resolve().parents[1]
HOST = "127.0.0.1"
FRAME_USEC = 30_000
IMU_PER_FRAME = 3
GPS_PERIOD_USEC = 200_000
GCS_SYSID, GCS_COMPID = 255, 190
STATUSTEXT_LEN = 50
SIM_SYSID, SIM_COMPID = 1, 51

HOME_LAT_DEG, HOME_LON_DEG = 37.9838, 23.7275
GRAVITY_MPS2 = 9.81
# configs/autopilot.toml's [estimator]: the estimator adds the declination and removes the
# hard-iron offset, so a field pointing at magnetic north reads as a true heading of 0.
MAG_DECLINATION_DEG = 5.0
MAG_OFFSET_GAUSS = (0.02, -0.01, 0.005)
MAG_HORIZONTAL_GAUSS, MAG_DOWN_GAUSS = 0.2, 0.4

# A config for tests that need `--config`: the default file's estimator, a quick watchdog.
QUICK_WATCHDOG_TOML = f"""
[links]
sim_timeout_s = 0.5

[estimator]
mag_declination_deg = {MAG_DECLINATION_DEG}
mag_offset_gauss = [{", ".join(str(v) for v in MAG_OFFSET_GAUSS)}]
"""


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind((HOST, 0))
        port: int = sock.getsockname()[1]
        return port


def north_field_gauss() -> tuple[float, float, float]:
    """Body-frame field of a level boat heading true north, as the magnetometer reads it."""
    declination = math.radians(MAG_DECLINATION_DEG)
    x = MAG_HORIZONTAL_GAUSS * math.cos(declination)
    y = MAG_HORIZONTAL_GAUSS * math.sin(declination)
    ox, oy, oz = MAG_OFFSET_GAUSS
    return (x + ox, y + oy, MAG_DOWN_GAUSS + oz)


def still_imu(time_usec: int) -> ImuSample:
    return ImuSample(time_usec, (0.0, 0.0, -GRAVITY_MPS2), (0.0, 0.0, 0.0))


def home_fix(time_usec: int, lat_deg: float = HOME_LAT_DEG) -> GpsFix:
    return GpsFix(time_usec, lat_deg, HOME_LON_DEG, 0.0, 0.0, 0.0, 0.0, 0.8, 1.2, 3, 10)


@dataclass
class Frame:
    """One datagram's samples; `packets` are extra raw packets appended after them."""

    imu: list[ImuSample]
    gps: list[GpsFix] = field(default_factory=list)
    with_mag: bool = True
    packets: list[bytes] = field(default_factory=list)

    @property
    def last_sensor_usec(self) -> int:
        return self.imu[-1].time_usec


def recv_until(
    sock: socket.socket, parser: Parser, done: Callable[[MAVLinkMessage], bool], timeout_s: float
) -> tuple[MAVLinkMessage | None, list[MAVLinkMessage]]:
    """Read messages until one satisfies `done` or `timeout_s` passes: (match, all read)."""
    deadline = time.monotonic() + timeout_s
    seen: list[MAVLinkMessage] = []
    while (left := deadline - time.monotonic()) > 0:
        sock.settimeout(left)
        try:
            data = sock.recv(65535)
        except TimeoutError:
            break
        except ConnectionRefusedError:
            continue  # an ICMP from before the autopilot bound its port
        for msg in parser.feed(data):
            seen.append(msg)
            if done(msg):
                return msg, seen
    return None, seen


class Autopilot:
    """The autopilot process with a simulator peer and a ground station, as a context manager."""

    def __init__(
        self,
        log_dir: Path,
        extra_args: Sequence[str] = (),
        config_text: str | None = None,
        *,
        lockstep: bool = True,
        gcs_url: str | None = None,
        python_code: str | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        """`lockstep` False runs the autopilot as against a real-time simulator; `gcs_url`
        replaces the UDP ground station (the test then talks to that link itself);
        `python_code` runs instead of `-m autopilot` (to inject a fault into a real process);
        `env` adds to the environment (JETPILOT_* variables)."""
        self.log_dir = log_dir
        self.sim_port = free_udp_port()
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.bind((HOST, 0))
        self.gcs_port = self.gcs.getsockname()[1]
        self.sim = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim.bind((HOST, 0))
        self.sim_encoder = Encoder(SIM_SYSID, SIM_COMPID)
        self.sim_parser = Parser()
        self.gcs_encoder = Encoder(GCS_SYSID, GCS_COMPID)
        self.gcs_parser = Parser()
        self.vehicle_addr: tuple[str, int] | None = None
        self.time_usec = 0
        self.gps_on = True  # whether still frames carry the fixes that are due
        self.gcs_inbox: list[MAVLinkMessage] = []
        self.last_command: ActuatorCommand | None = None
        entry = ["-c", python_code] if python_code is not None else ["-m", "autopilot"]
        args = [
            sys.executable, *entry,
            "--sim", f"udpin:{HOST}:{self.sim_port}",
            "--gcs", gcs_url or f"udpout:{HOST}:{self.gcs_port}",
            "--log-dir", str(log_dir),
        ]  # fmt: skip
        if "--state-dir" not in extra_args and "JETPILOT_STATE_DIR" not in (env or {}):
            # Never the repository's state/: a test's parameters must not reach the next run.
            args += ["--state-dir", str(log_dir / "state")]
        if lockstep:
            args.append("--lockstep")  # the test steps the frames, as a lockstep simulator does
        if config_text is not None:
            config = log_dir / "autopilot-test.toml"
            log_dir.mkdir(parents=True, exist_ok=True)
            config.write_text(config_text, encoding="utf-8")
            args += ["--config", str(config)]
        self.process = subprocess.Popen(
            [*args, *extra_args],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env={**os.environ, **(env or {})},
        )
        self.stderr = ""

    def __enter__(self) -> Autopilot:
        return self

    def __exit__(self, *_exc: object) -> None:
        if self.process.poll() is None:
            self.process.kill()
            self.process.wait(timeout=10)
        self.gcs.close()
        self.sim.close()

    # --- the simulator peer -------------------------------------------------------------------

    def still_frame(self, *, gps: bool | None = None, with_mag: bool = True) -> Frame:
        """The next frame of the boat at rest (GPS as `gps_on` unless told); advances the
        test's clock."""
        gps = self.gps_on if gps is None else gps
        start = self.time_usec
        step = FRAME_USEC // IMU_PER_FRAME
        imu = [still_imu(start + step * (i + 1)) for i in range(IMU_PER_FRAME)]
        self.time_usec = end = imu[-1].time_usec
        fixes = [home_fix(end)] if gps and end // GPS_PERIOD_USEC > start // GPS_PERIOD_USEC else []
        return Frame(imu, fixes, with_mag)

    def encode_frame(self, frame: Frame) -> bytes:
        field_gauss = north_field_gauss()
        parts = []
        for sample in frame.imu:
            mag = MagSample(sample.time_usec, field_gauss) if frame.with_mag else None
            parts.append(encode_sensor(self.sim_encoder, sample, mag))
        parts.extend(encode_gps(self.sim_encoder, fix) for fix in frame.gps)
        return b"".join(parts) + b"".join(frame.packets)

    def send_frame(self, frame: Frame) -> None:
        self.sim.sendto(self.encode_frame(frame), (HOST, self.sim_port))

    def send_sim_raw(self, data: bytes) -> None:
        self.sim.sendto(data, (HOST, self.sim_port))

    def await_actuators(self, time_usec: int, timeout_s: float = 2.0) -> ActuatorCommand | None:
        """The HIL_ACTUATOR_CONTROLS answering `time_usec`; earlier answers are skipped."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            self.sim.settimeout(left)
            try:
                data = self.sim.recv(65535)
            except TimeoutError:
                return None
            except ConnectionRefusedError:
                continue
            for raw in self.sim_parser.feed_raw(data):
                if raw.spec.msgid != HIL_ACTUATOR_CONTROLS.msgid:
                    continue
                decoded = decode_actuators(raw)
                if decoded.command.time_usec == time_usec:
                    self.last_command = decoded.command
                    return decoded.command
        return None

    def step(self, frame: Frame | None = None, timeout_s: float = 2.0) -> ActuatorCommand:
        """Send a frame (the next still one by default) and wait for its lockstep answer."""
        frame = frame or self.still_frame()
        self.send_frame(frame)
        command = self.await_actuators(frame.last_sensor_usec, timeout_s)
        assert command is not None, f"no HIL_ACTUATOR_CONTROLS for {frame.last_sensor_usec} us"
        self.drain_gcs()
        return command

    def sync(self, timeout_s: float = 15.0) -> None:
        """Frames until the first answer: frames sent before the port was bound are lost,
        each probe is a new time so none reads as a repeat. The probes start once the
        port is bound (on Linux, where that can be read): on a loaded machine the start
        takes seconds, which would otherwise be seconds of lost simulated time."""
        deadline = time.monotonic() + timeout_s
        while udp_port_bound(self.sim_port) is False and time.monotonic() < deadline:
            assert self.process.poll() is None, f"autopilot exited: {self.process.stderr}"
            time.sleep(0.02)
        while time.monotonic() < deadline:
            assert self.process.poll() is None, f"autopilot exited: {self.process.stderr}"
            frame = self.still_frame()
            self.send_frame(frame)
            if self.await_actuators(frame.last_sensor_usec, timeout_s=0.2) is not None:
                self.drain_gcs()
                return
        raise AssertionError("the autopilot never answered a simulator frame")

    def run(self, frames: int) -> None:
        for _ in range(frames):
            self.step()

    # --- the ground station -----------------------------------------------------------------

    def drain_gcs(self) -> list[MAVLinkMessage]:
        """Whatever the vehicle already sent the ground station, without waiting."""
        self.gcs.setblocking(False)
        got: list[MAVLinkMessage] = []
        try:
            while True:
                try:
                    data, addr = self.gcs.recvfrom(65535)
                except (BlockingIOError, ConnectionRefusedError):
                    break
                self.vehicle_addr = addr
                got.extend(self.gcs_parser.feed(data))
        finally:
            self.gcs.setblocking(True)
        self.gcs_inbox.extend(got)
        return got

    def send_gcs(self, msg: MAVLinkMessage) -> None:
        assert self.vehicle_addr is not None, "the vehicle has not sent the ground station yet"
        self.gcs.sendto(self.gcs_encoder.encode(msg), self.vehicle_addr)

    def send_gcs_raw(self, data: bytes) -> None:
        assert self.vehicle_addr is not None, "the vehicle has not sent the ground station yet"
        self.gcs.sendto(data, self.vehicle_addr)

    def mark(self) -> int:
        """An index into `gcs_inbox`: `expect(..., since=mark)` looks only at later messages."""
        self.drain_gcs()
        return len(self.gcs_inbox)

    def expect(
        self,
        done: Callable[[MAVLinkMessage], bool],
        since: int,
        timeout_s: float = 2.0,
        *,
        step: bool = True,
    ) -> MAVLinkMessage | None:
        """The first ground-station message from `since` on that satisfies `done`; while
        waiting, frames keep the vehicle's clock moving (or, without `step`, only listen)."""
        deadline = time.monotonic() + timeout_s
        index = since
        while True:
            while index < len(self.gcs_inbox):
                msg = self.gcs_inbox[index]
                index += 1
                if done(msg):
                    return msg
            if time.monotonic() >= deadline:
                return None
            if step:
                self.step()
            else:
                _match, fresh = recv_until(self.gcs, self.gcs_parser, done, 0.1)
                self.gcs_inbox.extend(fresh)

    def request(
        self, msg: MAVLinkMessage, done: Callable[[MAVLinkMessage], bool], timeout_s: float = 2.0
    ) -> tuple[MAVLinkMessage | None, int]:
        """Send `msg` from the ground station; (the first reply satisfying `done`, the mark
        taken before sending, for looking at everything the request caused)."""
        since = self.mark()
        self.send_gcs(msg)
        return self.expect(done, since, timeout_s), since

    def texts_since(self, since: int) -> list[str]:
        return statustexts(self.gcs_inbox[since:])

    # --- the end ------------------------------------------------------------------------------

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGINT, then the exit code (the process is killed if it does not stop)."""
        self.process.send_signal(signal.SIGINT)
        try:
            _out, self.stderr = self.process.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self.process.kill()
            _out, self.stderr = self.process.communicate(timeout=timeout_s)
            raise AssertionError(f"autopilot ignored SIGINT for {timeout_s} s") from None
        return self.process.returncode

    def summary(self) -> dict[str, Any]:
        (path,) = self.log_dir.glob("*.summary.json")
        data: dict[str, Any] = json.loads(path.read_text())
        return data


def statustexts(messages: Iterable[MAVLinkMessage]) -> list[str]:
    """STATUSTEXT texts with chunked ones joined (a chunk shorter than 50 ends its text)."""
    texts: list[str] = []
    pending: dict[int, list[str]] = {}
    for msg in messages:
        if msg.get_type() != "STATUSTEXT":
            continue
        if msg.id == 0:
            texts.append(msg.text)
            continue
        pending.setdefault(msg.id, []).append(msg.text)
        if len(msg.text.encode()) < STATUSTEXT_LEN:
            texts.append("".join(pending.pop(msg.id)))
    return texts


def read_tlog(path: Path) -> list[MAVLinkMessage]:
    """Every message of a .tlog, read by pymavlink as mavlogdump would."""
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    messages = []
    try:
        while (msg := log.recv_match()) is not None:
            messages.append(msg)
    finally:
        log.close()
    return messages


def is_type(name: str, **fields: Any) -> Callable[[MAVLinkMessage], bool]:
    def match(msg: MAVLinkMessage) -> bool:
        return msg.get_type() == name and all(getattr(msg, k) == v for k, v in fields.items())

    return match


def run_cli(
    args: Sequence[str], timeout_s: float = 20.0, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    """`python -m autopilot ARGS` from the repository; its state folder is a fresh temporary
    one unless `--state-dir` or JETPILOT_STATE_DIR says otherwise."""
    environment = dict(os.environ if env is None else env)
    with tempfile.TemporaryDirectory(prefix="jetpilot-state-") as state:
        environment.setdefault("JETPILOT_STATE_DIR", state)
        return subprocess.run(
            [sys.executable, "-m", "autopilot", *args],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=timeout_s,
            env=environment,
        )
