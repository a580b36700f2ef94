"""The ground-station link under load: command latency and the packets it answers per second.

The real autopilot and the real simulator in real time (as `make run`), a
ground station on a UDP socket with the project's own codec (so the figures
are the autopilot's, not a slow client's). Two configurations in the same run:

- baseline: the default stream rates, the boat holding;
- candidate: every stream at its highest rate (SET_MESSAGE_INTERVAL of 1 us,
  which the link keeps at its 30 ms tick) and a mission running in AUTO.

In each: COMMAND_LONG -> COMMAND_ACK latency (MAV_CMD_GET_MESSAGE_INTERVAL, a
command that changes nothing), p50 and p99 over COMMANDS sends, 20 ms apart,
against the goal p99 < 5 ms; then TIMESYNC requests sent as fast as the answers
come back (a window of WINDOW in flight), for the packets per second the link
decodes and answers. Printed with the candidate's ratio to the baseline.

    .venv/bin/python bench/gcs.py [--commands N] [--seconds S]
"""

from __future__ import annotations

import argparse
import socket
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # bench/sitl.py would shadow the sitl package

import numpy as np  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

from autopilot.gcs.telemetry import DEFAULT_RATES_HZ  # noqa: E402
from drivers.mavlink import Encoder, Parser  # noqa: E402
from sitl.launch import Process, free_udp_port  # noqa: E402
from sitl.run import udp_port_bound  # noqa: E402

GOAL_P99_MS = 5.0
WINDOW = 32  # TIMESYNC requests in flight at once
HOME_E7 = (379838000, 237275000)


class Station:
    """A ground station on a UDP socket, with the project's codec."""

    def __init__(self, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.encoder = Encoder(255, 190)
        self.parser = Parser()
        self.vehicle: tuple[str, int] | None = None
        self.heartbeat: mav.MAVLink_heartbeat_message | None = None
        self.sys_status: mav.MAVLink_sys_status_message | None = None
        self._next_beat = 0.0  # our own heartbeat once a second: the GCS failsafe stays quiet

    def send(self, *messages: object) -> None:
        assert self.vehicle is not None
        self.sock.sendto(b"".join(self.encoder.encode(m) for m in messages), self.vehicle)

    def read(self, timeout_s: float) -> list[object]:
        if self.vehicle is not None and time.monotonic() >= self._next_beat:
            self._next_beat = time.monotonic() + 1.0
            self.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        self.sock.settimeout(max(timeout_s, 1e-4))
        try:
            data, self.vehicle = self.sock.recvfrom(65535)
        except TimeoutError:
            return []
        messages = self.parser.feed(data)
        for msg in messages:
            if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
                self.heartbeat = msg
            elif msg.get_type() == "SYS_STATUS":
                self.sys_status = msg
        return messages

    def until(self, done, timeout_s: float, what: str) -> object:  # type: ignore[no-untyped-def]
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            for msg in self.read(left):
                if done(msg):
                    return msg
        raise SystemExit(f"bench/gcs.py: no {what} within {timeout_s:g} s")

    def command(self, number: int, *params: float, timeout_s: float = 5.0) -> object:
        values = (list(params) + [0.0] * 7)[:7]
        self.send(mav.MAVLink_command_long_message(1, 1, number, 0, *values))
        return self.until(
            lambda m: m.get_type() == "COMMAND_ACK" and m.command == number, timeout_s, "ack"
        )


def start(work: Path, gcs_port: int) -> tuple[Process, Process]:
    sim_port = free_udp_port()
    autopilot = Process(
        "autopilot",
        ["-m", "autopilot", "--sim", f"udpin:127.0.0.1:{sim_port}", "--gcs",
         f"udpout:127.0.0.1:{gcs_port}", "--log-dir", str(work / "logs"), "--state-dir",
         str(work / "state")],
        work / "autopilot.out",
    )  # fmt: skip
    deadline = time.monotonic() + 20.0
    while not udp_port_bound(sim_port):
        if time.monotonic() > deadline or autopilot.returncode is not None:
            raise SystemExit("bench/gcs.py: the autopilot did not start: " + autopilot.tail())
        time.sleep(0.05)
    sim = Process(
        "sitl", ["-m", "sitl", "--connect", f"udpout:127.0.0.1:{sim_port}"], work / "sitl.out"
    )
    return autopilot, sim


def latencies_ms(station: Station, commands: int) -> np.ndarray:
    out = []
    for _ in range(commands):
        sent = time.perf_counter()
        station.command(mav.MAV_CMD_GET_MESSAGE_INTERVAL, float(mav.MAVLINK_MSG_ID_ATTITUDE))
        out.append((time.perf_counter() - sent) * 1e3)
        pause_until = time.monotonic() + 0.02
        while (left := pause_until - time.monotonic()) > 0:
            station.read(left)  # keep the socket drained: telemetry keeps coming
    return np.array(out)


def answered_per_s(station: Station, seconds: float) -> float:
    """TIMESYNC requests answered per second, WINDOW in flight."""
    next_token = 1
    in_flight: set[int] = set()
    answered = 0
    started = time.monotonic()
    while (now := time.monotonic()) < started + seconds:
        while len(in_flight) < WINDOW:
            station.send(mav.MAVLink_timesync_message(0, next_token))
            in_flight.add(next_token)
            next_token += 1
        for msg in station.read(0.05):
            if msg.get_type() == "TIMESYNC" and msg.ts1 in in_flight:
                in_flight.discard(msg.ts1)
                answered += 1
        del now
    return answered / seconds


def fly(station: Station) -> None:
    """Every stream at its fastest, a mission uploaded, armed, AUTO."""
    for msg_id in DEFAULT_RATES_HZ:
        station.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, float(msg_id), 1.0)
    legs = [(0, 0), (5400, 0), (5400, 6800), (0, 6800), (0, 0)]  # a 60 m square, deg e7
    items = [
        mav.MAVLink_mission_item_int_message(
            1,
            1,
            seq,
            0 if seq == 0 else 3,
            16,
            0,
            1,
            0,
            0,
            0,
            0,
            HOME_E7[0] + dn,
            HOME_E7[1] + de,
            0,
            0,
        )
        for seq, (dn, de) in enumerate(legs)
    ]
    station.send(mav.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        msg = station.until(
            lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0, "mission"
        )
        if msg.get_type() == "MISSION_ACK":  # type: ignore[attr-defined]
            break
        station.send(items[msg.seq])  # type: ignore[attr-defined]
    station.until(
        lambda _m: (
            station.sys_status is not None
            and station.sys_status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        ),
        30.0,
        "armable vehicle",
    )
    ack = station.command(400, 1.0)
    assert ack.result == 0, ack  # type: ignore[attr-defined]
    ack = station.command(176, 1.0, 10.0)
    assert ack.result == 0, ack  # type: ignore[attr-defined]


def measure(label: str, station: Station, commands: int, seconds: float) -> dict[str, float]:
    lat = latencies_ms(station, commands)
    rate = answered_per_s(station, seconds)
    figures = {
        "p50": float(np.percentile(lat, 50)),
        "p99": float(np.percentile(lat, 99)),
        "max": float(lat.max()),
        "rate": rate,
    }
    print(
        f"{label:>9}: COMMAND_LONG -> COMMAND_ACK p50 {figures['p50']:.2f} ms, "
        f"p99 {figures['p99']:.2f} ms, max {figures['max']:.2f} ms ({commands} commands); "
        f"{rate:,.0f} packets/s decoded and answered"
    )
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--commands", type=int, default=500, help="commands per configuration")
    parser.add_argument("--seconds", type=float, default=3.0, help="throughput window, s")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="jetpilot-bench-gcs-") as work_dir:
        work = Path(work_dir)
        gcs_port = free_udp_port()
        station = Station(gcs_port)
        autopilot, sim = start(work, gcs_port)
        try:
            station.until(lambda m: m.get_type() == "HEARTBEAT", 30.0, "heartbeat")
            station.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            station.until(
                lambda m: m.get_type() == "STATUSTEXT" and b"Home set" in bytes(m.text, "ascii"),
                30.0, "home",
            )  # fmt: skip
            baseline = measure("baseline", station, args.commands, args.seconds)
            fly(station)
            station.until(
                lambda _m: station.heartbeat is not None and station.heartbeat.custom_mode == 10,
                5.0, "AUTO",
            )  # fmt: skip
            candidate = measure("candidate", station, args.commands, args.seconds)
            moving = station.heartbeat is not None and station.heartbeat.custom_mode == 10
        finally:
            sim.stop()
            autopilot.stop()
    ratio = candidate["p99"] / baseline["p99"]
    throughput = candidate["rate"] / baseline["rate"]
    verdict = "meets" if candidate["p99"] < GOAL_P99_MS else "misses"
    print(
        f"candidate/baseline: p99 x{ratio:.2f}, throughput x{throughput:.2f}"
        f"; p99 {candidate['p99']:.2f} ms {verdict} the goal of {GOAL_P99_MS:g} ms"
        f"{'' if moving else ' (the mission had ended before the measurement did)'}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
