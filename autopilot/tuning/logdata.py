"""Our own tlog turned into the `Series` identification needs.

A tlog is, for each packet, an 8-byte big-endian microsecond stamp and the raw
MAVLink 2 packet (autopilot/tlog.py). The autopilot's log holds the
simulator's (or flight controller's) HIL_SENSOR, HIL_GPS and RPM frames, its
own HIL_ACTUATOR_CONTROLS answers and its telemetry. What is taken:

| array | from |
|---|---|
| grid, throttle, nozzle, bucket | HIL_ACTUATOR_CONTROLS (decode_actuators), else SERVO_OUTPUT_RAW |
| yaw rate | HIL_SENSOR's gyro z (decode_sensor); without it ATTITUDE.yawspeed |
| heading | ATTITUDE.yaw, unwrapped |
| speed along the bow | GLOBAL_POSITION_INT vx, vy with ATTITUDE.yaw; without it HIL_GPS |
| RPM | RPM, dated by the HIL_SENSOR before it (decode_frame's rule) |
| engaged | the vehicle's HEARTBEAT: armed, and its loops steer (not MANUAL, ACRO, STEERING, HOLD) |
| params | PARAM_VALUE, the last value of each name |

A ground station's log (the live tune's, `python -m autopilot.tune --connect`)
has no HIL frames: the commands are the vehicle's SERVO_OUTPUT_RAW channels 1..3
(autopilot/servo_channels.py; the tune asks for it at CTRL_TS), the yaw rate its
ATTITUDE.yawspeed.

Times are the messages' own (time_usec, time_boot_ms): the autopilot's clock
is its source's, so both count on one clock; the tlog's stamps are when a
packet was written, up to a frame late. HIL_STATE_QUATERNION (the simulator's
ground truth) is never read: identification sees what a real boat would.

The records come from the replay's reader (autopilot.replay.reader: damaged
stretches skipped, counted and resynchronised after); every packet is then
checked by the project's decoders, and what they drop or clamp is counted and
said once in `Series.notes`. `Recorder` takes packets one at a time, so the
live manoeuvre can feed it what it receives as a ground station.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.mode_numbers import ACRO, HOLD, MANUAL, STEERING
from autopilot.replay.reader import TlogReader
from autopilot.servo_channels import command_of_servo_us
from autopilot.tuning.series import FloatArray, Series
from drivers.errors import JetpilotError
from drivers.hil import decode_actuators, decode_gps, decode_rpm, decode_sensor
from drivers.mavlink import RawPacket, real32_decimal, to_message
from drivers.samples import ActuatorCommand

MAX_GAP_S = 1.0  # a measurement further than this from a grid sample leaves it NaN
MIN_COMMANDS = 10
# Modes where the vehicle's own loops do not steer: its commands are the pilot's or idle.
NOT_ENGAGED_MODES = frozenset({MANUAL, ACRO, STEERING, HOLD})
USEC_WRAP = 1 << 32  # SERVO_OUTPUT_RAW's time_usec is a uint32


class LogDataError(JetpilotError):
    """The log cannot give a manoeuvre: unreadable, or without the messages needed."""


@dataclass(frozen=True)
class LogData:
    series: Series
    params: dict[str, float]  # the vehicle's parameters as the log last saw them
    packets: int
    bad_packets: int


class Recorder:
    """Takes packets one by one (from a log, or live from a link) and builds the Series.

    The live manoeuvre (`python -m autopilot.tune --connect`) records the packets it
    receives as a ground station to a tlog, which `read_tlog` then feeds it.
    """

    def __init__(self) -> None:
        self.commands: list[tuple[int, float, float, float]] = []
        self.servo: list[tuple[int, float, float, float]] = []  # SERVO_OUTPUT_RAW, the same
        self.gyro: list[tuple[int, float]] = []
        self.rpm: list[tuple[int, float]] = []
        self.gps: list[tuple[int, float, float]] = []
        self.attitude: list[tuple[int, float, float]] = []  # t, yaw, yawspeed
        self.position: list[tuple[int, float, float]] = []  # t, vn, ve
        self.armed: list[tuple[int, bool]] = []
        self.params: dict[str, float] = {}
        self.issues: dict[str, int] = {}
        self._last_sensor_usec = 0
        self._last_boot_usec = 0
        self._previous: ActuatorCommand | None = None

    def series(self, name: str = "log", notes: tuple[str, ...] = ()) -> Series:
        """What was taken so far, on the command grid (LogDataError: not enough of it)."""
        return _series(self, name, notes)

    def issue(self, kind: str) -> None:
        self.issues[kind] = self.issues.get(kind, 0) + 1

    def take(self, raw: RawPacket) -> None:
        name = raw.spec.name
        if name == "HIL_ACTUATOR_CONTROLS":
            decoded = decode_actuators(raw, self._previous)
            for issue in decoded.issues:
                self.issue(issue.kind)
            c = decoded.command
            self._previous = c
            self.commands.append((c.time_usec, c.throttle, c.nozzle, c.bucket))
        elif name == "HIL_SENSOR":
            sensor = decode_sensor(raw)
            for issue in sensor.issues:
                self.issue(issue.kind)
            self._last_sensor_usec = sensor.time_usec
            if sensor.imu is not None:
                self.gyro.append((sensor.time_usec, sensor.imu.gyro_radps[2]))
        elif name == "RPM":
            sample = decode_rpm(raw, self._last_sensor_usec)
            if sample is None:
                self.issue("rpm_nonfinite")
            else:
                self.rpm.append((sample.time_usec, sample.rpm))
        elif name == "HIL_GPS":
            fix = decode_gps(raw)
            if fix.fix_type >= 3:
                self.gps.append((fix.time_usec, fix.vel_north_mps, fix.vel_east_mps))
        elif name in (
            "ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT", "PARAM_VALUE", "SERVO_OUTPUT_RAW"
        ):  # fmt: skip
            self._telemetry(to_message(raw))

    def _telemetry(self, msg: mav.MAVLink_message) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type != mav.MAV_TYPE_GCS and msg.autopilot != mav.MAV_AUTOPILOT_INVALID:
                armed = bool(msg.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                custom = bool(msg.base_mode & mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
                steering = not custom or msg.custom_mode not in NOT_ENGAGED_MODES
                self.armed.append((self._last_boot_usec, armed and steering))
            return
        if kind == "SERVO_OUTPUT_RAW":
            self._servo(msg)
            return
        if kind == "PARAM_VALUE":
            name = str(msg.param_id).rstrip("\x00")
            if math.isfinite(msg.param_value):
                self.params[name] = real32_decimal(float(msg.param_value))
            return
        t = int(msg.time_boot_ms) * 1000
        self._last_boot_usec = max(self._last_boot_usec, t)
        if kind == "ATTITUDE":
            if math.isfinite(msg.yaw) and math.isfinite(msg.yawspeed):
                self.attitude.append((t, float(msg.yaw), float(msg.yawspeed)))
            else:
                self.issue("attitude_nonfinite")
        elif msg.lat != 0 or msg.lon != 0:  # GLOBAL_POSITION_INT, once there is a position
            self.position.append((t, msg.vx * 0.01, msg.vy * 0.01))

    def _servo(self, msg: mav.MAVLink_servo_output_raw_message) -> None:
        """Channels 1..3 of the vehicle's SERVO_OUTPUT_RAW, dated on its boot clock."""
        if msg.port != 0:
            return
        command = command_of_servo_us(msg.servo1_raw, msg.servo2_raw, msg.servo3_raw)
        if command is None:
            self.issue("servo_out_of_range")
            return
        # time_usec wraps every 71.6 minutes: of t + n 2^32 (n >= 0), the one nearest the
        # boot clock seen so far (time_boot_ms wraps only after 49 days).
        t = int(msg.time_usec)
        t += max(0, (self._last_boot_usec - t + USEC_WRAP // 2) // USEC_WRAP) * USEC_WRAP
        self._last_boot_usec = max(self._last_boot_usec, t)
        self.servo.append((t, *command))


def read_tlog(path: str | Path) -> LogData:
    """The manoeuvre in a tlog file; LogError (unreadable) or LogDataError (no manoeuvre).

    The records come from the replay's reader (autopilot.replay.reader), which skips and
    counts what is damaged and resynchronises after it.
    """
    reader = TlogReader(path)
    recorder = Recorder()
    for _, raw in reader:
        recorder.take(raw)
    stats = reader.stats
    notes = tuple(stats.notes)
    series = recorder.series(str(path), notes)
    bad = stats.bad_data + stats.unknown_id + (1 if stats.truncated_tail_bytes else 0)
    return LogData(series, dict(recorder.params), stats.records, bad)


def _sorted(rows: Sequence[tuple[float, ...]]) -> np.ndarray:
    """Rows as an array in time order, a time seen twice kept once (the later row)."""
    if not rows:
        return np.empty((0, 1))
    table = np.array(rows, dtype=float)
    table = table[np.argsort(table[:, 0], kind="stable")]
    keep = np.ones(len(table), dtype=bool)
    keep[:-1] = np.diff(table[:, 0]) > 0
    return table[keep]


def _interp(grid_usec: FloatArray, table: np.ndarray, column: int) -> FloatArray:
    """Linear interpolation of a measurement, NaN where it is further than MAX_GAP_S away."""
    if table.shape[0] < 2:
        return np.full(grid_usec.size, math.nan)
    t = table[:, 0]
    values = np.interp(grid_usec, t, table[:, column])
    after = np.clip(np.searchsorted(t, grid_usec), 0, t.size - 1)
    before = np.clip(after - 1, 0, t.size - 1)
    gap = np.minimum(np.abs(t[after] - grid_usec), np.abs(grid_usec - t[before]))
    values[gap > MAX_GAP_S * 1e6] = math.nan
    return values


def _series(recorder: Recorder, name: str, parse_notes: tuple[str, ...]) -> Series:
    """The arrays on the grid of the actuator commands; LogDataError without enough of them."""
    commands = _sorted(recorder.commands)
    notes = list(parse_notes)
    if commands.shape[0] < MIN_COMMANDS and len(recorder.servo) >= MIN_COMMANDS:
        commands = _sorted(recorder.servo)
        notes.append("commands from SERVO_OUTPUT_RAW (no HIL_ACTUATOR_CONTROLS)")
    if commands.shape[0] < MIN_COMMANDS:
        raise LogDataError(
            f"{name}: {commands.shape[0]} actuator commands (HIL_ACTUATOR_CONTROLS or "
            "SERVO_OUTPUT_RAW); a manoeuvre needs the autopilot's own log of a run, or a "
            "ground station's with SERVO_OUTPUT_RAW at the control rate"
        )
    h_usec = float(np.median(np.diff(commands[:, 0])))
    grid = np.arange(commands[0, 0], commands[-1, 0] + 0.5 * h_usec, h_usec)
    # Commands are held until the next one: the zero-order hold.
    held = np.clip(np.searchsorted(commands[:, 0], grid, side="right") - 1, 0, len(commands) - 1)
    fresh = (grid - commands[held, 0]) <= 2.0 * h_usec
    notes += [
        f"{kind}: {n} value(s) dropped or clamped" for kind, n in sorted(recorder.issues.items())
    ]
    attitude = _sorted(recorder.attitude)
    if attitude.shape[0] >= 2:
        attitude[:, 1] = np.unwrap(attitude[:, 1])
    gyro = _sorted(recorder.gyro)
    if gyro.shape[0] >= 2:
        yaw_rate = _interp(grid, gyro, 1)
    else:
        yaw_rate = _interp(grid, attitude, 2)
        notes.append("yaw rate from ATTITUDE.yawspeed (no HIL_SENSOR)")
    speed = _speed_along_bow(grid, recorder, attitude, notes)
    armed = _sorted([(t, float(a)) for t, a in recorder.armed])
    if armed.shape[0]:
        index = np.searchsorted(armed[:, 0], grid, side="right") - 1
        engaged = (index >= 0) & (armed[np.clip(index, 0, None), 1] > 0.5)
    else:
        engaged = np.ones(grid.size, dtype=bool)
        notes.append("no vehicle HEARTBEAT: every sample taken as engaged")
    return Series(
        t_s=grid * 1e-6,
        nozzle=commands[held, 2],
        bucket=commands[held, 3],
        throttle=commands[held, 1],
        yaw_rate_radps=yaw_rate,
        heading_rad=_interp(grid, attitude, 1),
        speed_mps=speed,
        rpm=_interp(grid, _sorted(recorder.rpm), 1),
        engaged=np.asarray(engaged & fresh),
        notes=tuple(notes),
    )


def _speed_along_bow(
    grid: FloatArray, collector: Recorder, attitude: np.ndarray, notes: list[str]
) -> FloatArray:
    velocity = _sorted(collector.position)
    if velocity.shape[0] < 2:
        velocity = _sorted(collector.gps)
        notes.append("speed from HIL_GPS (no GLOBAL_POSITION_INT)")
    if velocity.shape[0] < 2 or attitude.shape[0] < 2:
        notes.append("no speed: the log lacks velocities or the heading")
        return np.full(grid.size, math.nan)
    t = velocity[:, 0]
    cos_yaw = np.interp(t, attitude[:, 0], np.cos(attitude[:, 1]))
    sin_yaw = np.interp(t, attitude[:, 0], np.sin(attitude[:, 1]))
    along = velocity[:, 1] * cos_yaw + velocity[:, 2] * sin_yaw
    return _interp(grid, np.column_stack((t, along)), 1)
