"""`python -m sitl --as-fc`: the simulated boat behind an ArduPilot Rover flight controller.

To the companion on the other end of the link (a pseudo-terminal standing in
for the serial cable, or TCP/UDP) this is a flight controller, as hardware is:
in real time only, with its own clock since its boot.

- It heartbeats at 1 Hz as MAV_TYPE_SURFACE_BOAT / MAV_AUTOPILOT_ARDUPILOTMEGA in
  HOLD, disarmed, from its own system and component id.
- It streams nothing until asked, as with its SRn_ rates at 0: SET_MESSAGE_INTERVAL
  and REQUEST_DATA_STREAM start RAW_IMU, SCALED_IMU2 (the same simulated IMU),
  GPS_RAW_INT, SCALED_PRESSURE, SYS_STATUS, RPM and SERVO_OUTPUT_RAW in
  ArduPilot's units (mG, mrad/s, mgauss; 1e-7 deg, mm, cm/s, cdeg; hPa, cdegC).
  A rate is capped at 0.8 x its loop rate as ArduPilot caps it; the loop is the
  world's IMU period (100 Hz by default: 80 Hz at most).
- It answers PARAM_REQUEST_READ (by name or index), PARAM_REQUEST_LIST and
  PARAM_SET for its parameters (`FC_PARAMETERS`, set up as the README tells a
  user to: SYSID_MYGCS 255, RC_OVERRIDE_TIME 0.5, the jets on RC pass-through),
  TIMESYNC, and every COMMAND_LONG with a COMMAND_ACK. MAV_CMD_PREFLIGHT_REBOOT
  reboots it: a second of silence, then its time since boot starts again and
  every stream and override is forgotten.
- RC_CHANNELS_OVERRIDE is taken only from the system in SYSID_MYGCS, with
  ArduPilot's meanings (channels 1-8: 65535 ignore, 0 release; 9-18: 0 and
  65535 ignore, 65534 release); an override lapses RC_OVERRIDE_TIME after it
  was last sent (0: overrides ignored, -1: never). DO_SET_SERVO is taken on an
  output whose SERVOx_FUNCTION is 0, 1 or RCINn, as ArduPilot takes it.
- Outputs, each loop: SERVOx_FUNCTION 51..66 (RCINn) or 1 copies RC input n
  (the override; with no override and no radio, RCn_TRIM, as ArduPilot's RC
  failsafe does); 0 holds the DO_SET_SERVO pulse (none until one came); any
  other function sits at SERVOx_TRIM (HOLD). The jets are wired to fixed
  outputs (`JET_WIRING`: motor ESC on 3, nozzle servo on 1, bucket servo on 4)
  and the pulses become the world's command through SERVOx_MIN/TRIM/MAX/
  REVERSED, the inverse of `drivers.fc.servo`'s mapping. An ESC without pulses
  stops; a servo without pulses stays where it was.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, TextIO

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.links import Link
from drivers.mavlink import Encoder, MAVLinkMessage, Parser, RawPacket, spec, to_message
from drivers.samples import ActuatorCommand, BatterySample, GpsFix, ImuSample, MagSample
from sitl.world import World

GRAVITY_MPS2 = 9.80665
BOOT_USEC = 3_000_000  # the flight controller's uptime when the world starts
REBOOT_SILENCE_S = 1.0
MAX_RATE_OF_LOOP = 0.8  # ArduPilot's cap_message_interval
MAX_CATCH_UP_LOOPS = 500  # a later start than this (5 s at 100 Hz) is a stall: time resumes
RC_IGNORE = 0xFFFF
RC_RELEASE_HIGH = 0xFFFE  # channels 9-18: release
GPS_UERE_M = 1.5  # as drivers.fc.decode reads HDOP back
ROVER_HOLD = 4

# Which output drives which of the jet's actuators on this simulated boat.
JET_WIRING = {"motor": 3, "nozzle": 1, "bucket": 4}


def _default_parameters() -> dict[str, float]:
    p: dict[str, float] = {"SYSID_MYGCS": 255.0, "RC_OVERRIDE_TIME": 0.5, "SYSID_THISMAV": 1.0}
    travel = {"motor": (1000, 1000, 2000), "nozzle": (1100, 1500, 1900),
              "bucket": (1100, 1100, 1900)}  # fmt: skip
    for n in range(1, 17):
        p[f"SERVO{n}_FUNCTION"] = 0.0
        p[f"SERVO{n}_MIN"], p[f"SERVO{n}_TRIM"], p[f"SERVO{n}_MAX"] = 1100.0, 1500.0, 1900.0
        p[f"SERVO{n}_REVERSED"] = 0.0
        p[f"RC{n}_TRIM"] = 1500.0
    for name, n in JET_WIRING.items():
        lo, trim, hi = travel[name]
        p[f"SERVO{n}_FUNCTION"] = 50.0 + n  # RCINn: the RC input of the same number
        p[f"SERVO{n}_MIN"], p[f"SERVO{n}_TRIM"], p[f"SERVO{n}_MAX"] = lo, trim, hi
        p[f"RC{n}_TRIM"] = float(trim)  # a lapsed override outputs the safe pulse
    return p


FC_PARAMETERS: dict[str, float] = _default_parameters()

# Streams this flight controller can send, and REQUEST_DATA_STREAM's groups of them.
STREAMS = ("RAW_IMU", "SCALED_IMU2", "GPS_RAW_INT", "SCALED_PRESSURE", "SYS_STATUS", "RPM",
           "SERVO_OUTPUT_RAW")  # fmt: skip
STREAM_GROUPS = {
    mav.MAV_DATA_STREAM_RAW_SENSORS: ("RAW_IMU", "SCALED_IMU2", "SCALED_PRESSURE"),
    mav.MAV_DATA_STREAM_EXTENDED_STATUS: ("SYS_STATUS", "GPS_RAW_INT"),
    mav.MAV_DATA_STREAM_RC_CHANNELS: ("SERVO_OUTPUT_RAW",),
    mav.MAV_DATA_STREAM_EXTRA3: ("RPM",),
}
_BY_ID = {spec(name).msgid: name for name in STREAMS}


@dataclass
class Stream:
    interval_usec: int
    next_usec: int = 0


@dataclass
class FcStats:
    loops: int = 0
    sent: int = 0
    overrides: int = 0
    overrides_refused: int = 0  # from a system that is not SYSID_MYGCS
    set_servos: int = 0
    reboots: int = 0
    bad_packets: int = 0
    late_loops: int = 0  # loops that started more than a loop period late
    send_failures: int = 0  # packets the link would not take (nobody reading, buffer full)

    def summary(self) -> str:
        return (f"sitl --as-fc: loops={self.loops} sent={self.sent} overrides={self.overrides} "
                f"overrides_refused={self.overrides_refused} set_servos={self.set_servos} "
                f"reboots={self.reboots} bad_packets={self.bad_packets} "
                f"late_loops={self.late_loops} send_failures={self.send_failures}")  # fmt: skip


@dataclass
class _Override:
    pulse: int = 0
    at_s: float = -math.inf


@dataclass
class FcState:
    """What the flight controller holds between loops: overrides, set pulses, outputs."""

    overrides: dict[int, _Override] = field(default_factory=dict)  # RC channel -> override
    set_pulses: dict[int, int] = field(default_factory=dict)  # output -> DO_SET_SERVO pulse
    outputs: list[int] = field(default_factory=lambda: [0] * 16)
    command: ActuatorCommand = field(default_factory=lambda: ActuatorCommand(0, 0.0, 0.0, 0.0))


class FlightController:
    """The world behind an ArduPilot-like MAVLink face; `run()` until `stop()`."""

    def __init__(
        self,
        world: World,
        link: Link,
        *,
        sysid: int = 1,
        compid: int = 1,
        params: Mapping[str, float] | None = None,
        duration_s: float | None = None,
        on_step: Callable[[Any], None] | None = None,
        after_step: Callable[[], None] | None = None,
        log: TextIO | None = None,
    ) -> None:
        self.world = world
        self.link = link
        self.encoder = Encoder(sysid, compid)
        self.params = dict(FC_PARAMETERS)
        self.params["SYSID_THISMAV"] = float(sysid)
        self.params.update(params or {})
        self.duration_s = duration_s
        self.on_step = on_step
        self.after_step = after_step
        self.stats = FcStats()
        self.state = FcState()
        self.streams: dict[str, Stream] = {}
        self._parsers: dict[object, Parser] = {}
        # The world time it booted at: BOOT_USEC before it starts (a fresh power-up).
        self._boot_at_usec = world.time_usec - BOOT_USEC
        self._stop = asyncio.Event()
        self._silent_until = 0.0
        self._log = log if log is not None else sys.stderr
        self._said: set[str] = set()
        self._imu: ImuSample | None = None
        self._mag: MagSample | None = None
        self._gps: GpsFix | None = None
        self._gps_sent_usec = -1
        self._rpm = 0.0
        self._battery: BatterySample | None = None  # the power module's last reading
        self._next_heartbeat_usec = 0

    # --- time -------------------------------------------------------------------------------

    def boot_usec(self) -> int:
        """Time since this flight controller's boot (its clock)."""
        return self.world.time_usec - self._boot_at_usec

    def stop(self) -> None:
        self._stop.set()
        self.link.interrupt()

    # --- the loop -----------------------------------------------------------------------------

    async def run(self) -> FcStats:
        period_usec = self.world.imu_period_usec
        period_s = period_usec * 1e-6
        reader = asyncio.ensure_future(self._read())
        deadline = time.monotonic()
        try:
            while not self._stop.is_set():
                if self.duration_s is not None and self.world.time_usec >= self.duration_s * 1e6:
                    break
                # Hardware keeps real time whatever its loop does: after a late start (a
                # loaded machine) the world catches up, and only the last step's streams go
                # out, as a flight controller's scheduler sends its current values.
                now = time.monotonic()
                due = max(1, int((now - deadline) / period_s) + 1)
                if due > MAX_CATCH_UP_LOOPS:
                    self.stats.late_loops += 1
                    deadline, due = now, 1  # a stall (a paused process): no catching up
                elif due > 1:
                    self.stats.late_loops += 1
                for k in range(due):
                    self._step(period_usec, now, send=k == due - 1)
                deadline += due * period_s
                await asyncio.sleep(max(0.0, deadline - time.monotonic()))
        finally:
            reader.cancel()
        return self.stats

    def _step(self, period_usec: int, now_s: float, send: bool = True) -> None:
        self.stats.loops += 1
        self._update_outputs(now_s)
        frame = self.world.advance(self.state.command, period_usec, self.on_step)
        if self.after_step is not None:
            self.after_step()
        if frame.imu:
            self._imu = frame.imu[-1]
        if frame.mag:
            self._mag = frame.mag[-1]
        if frame.gps:
            self._gps = frame.gps[-1]
        if frame.rpm:
            self._rpm = frame.rpm[-1].rpm
        if frame.battery:
            self._battery = frame.battery[-1]
        if now_s < self._silent_until or not send:
            return  # rebooting, or catching up
        self._send_due(frame.time_usec)

    def _send_due(self, world_usec: int) -> None:
        if world_usec >= self._next_heartbeat_usec:
            self._next_heartbeat_usec = world_usec + 1_000_000
            self._send(mav.MAVLink_heartbeat_message(
                mav.MAV_TYPE_SURFACE_BOAT, mav.MAV_AUTOPILOT_ARDUPILOTMEGA,
                mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ROVER_HOLD, mav.MAV_STATE_STANDBY, 3))
        for name, stream in self.streams.items():
            if world_usec < stream.next_usec:
                continue
            stream.next_usec = max(stream.next_usec + stream.interval_usec, world_usec)
            msg = self._telemetry(name)
            if msg is not None:
                self._send(msg)

    # --- telemetry, in ArduPilot's units -----------------------------------------------------

    def _telemetry(self, name: str) -> MAVLinkMessage | None:
        boot_ms = self.boot_usec() // 1000
        imu, mag = self._imu, self._mag
        if name in ("RAW_IMU", "SCALED_IMU2"):
            if imu is None:
                return None
            a = [_i16(v * 1000.0 / GRAVITY_MPS2) for v in imu.accel_mps2]
            g = [_i16(v * 1000.0) for v in imu.gyro_radps]
            m = [_i16(v * 1000.0) for v in mag.field_gauss] if mag is not None else [0, 0, 0]
            sample_usec = imu.time_usec - self._boot_at_usec
            if name == "RAW_IMU":
                return mav.MAVLink_raw_imu_message(sample_usec, *a, *g, *m, 0, 4500)
            return mav.MAVLink_scaled_imu2_message(sample_usec // 1000, *a, *g, *m, 4500)
        if name == "GPS_RAW_INT":
            fix = self._gps
            if fix is None or fix.time_usec == self._gps_sent_usec:
                return None  # as ArduPilot: only new fixes
            self._gps_sent_usec = fix.time_usec
            speed = math.hypot(fix.vel_north_mps, fix.vel_east_mps)
            cog = round(math.degrees(math.atan2(fix.vel_east_mps, fix.vel_north_mps)) * 100) % 36000
            hdop = min(round(fix.eph_m / GPS_UERE_M * 100), 0xFFFE)
            return mav.MAVLink_gps_raw_int_message(
                fix.time_usec - self._boot_at_usec, fix.fix_type, round(fix.lat_deg * 1e7),
                round(fix.lon_deg * 1e7), round(fix.alt_m * 1000), hdop, hdop,
                round(speed * 100), cog, fix.satellites, 0, round(fix.eph_m * 1000),
                round(fix.epv_m * 1000), 300, 0, 0,
            )  # fmt: skip
        if name == "SCALED_PRESSURE":
            return mav.MAVLink_scaled_pressure_message(boot_ms, 1013.25, 0.0, 2500, 0)
        if name == "SYS_STATUS":
            sensors = 0x2F  # gyro, accel, mag, absolute pressure, GPS
            # The battery as ArduPilot reports its power module: mV, cA; remaining unknown
            # (the pack's capacity is the companion's BATT_CAPACITY, not this FC's).
            pack = self._battery
            millivolts = min(round(pack.voltage_v * 1000), 0xFFFE) if pack else 0xFFFF
            centiamps = max(0, min(round(pack.current_a * 100), 0x7FFF)) if pack else -1
            return mav.MAVLink_sys_status_message(sensors, sensors, sensors, 100, millivolts,
                                                  centiamps, -1, 0, 0, 0, 0, 0, 0)  # fmt: skip
        if name == "RPM":
            return mav.MAVLink_rpm_message(self._rpm, -1.0)
        if name == "SERVO_OUTPUT_RAW":
            return mav.MAVLink_servo_output_raw_message(
                self.boot_usec() & 0xFFFFFFFF, 0, *self.state.outputs)
        return None

    def _send(self, msg: MAVLinkMessage) -> None:
        if self.link.send(self.encoder.encode(msg)):
            self.stats.sent += 1
        else:
            self.stats.send_failures += 1

    # --- outputs ------------------------------------------------------------------------------

    def _update_outputs(self, now_s: float) -> None:
        p = self.params
        state = self.state
        timeout = p["RC_OVERRIDE_TIME"]
        for n in range(1, 17):
            function = round(p[f"SERVO{n}_FUNCTION"])
            if function == 0:
                pulse = state.set_pulses.get(n, 0)
            elif function == 1 or 51 <= function <= 66:
                rc = n if function == 1 else function - 50
                override = state.overrides.get(rc)
                live = override is not None and override.pulse > 0 and timeout != 0 and (
                    timeout < 0 or now_s - override.at_s < timeout)  # fmt: skip
                pulse = override.pulse if live and override else round(p[f"RC{rc}_TRIM"])
            else:
                pulse = round(p[f"SERVO{n}_TRIM"])
            state.outputs[n - 1] = pulse
        previous = state.command
        state.command = ActuatorCommand(
            self.world.time_usec,
            self._actuator("motor", 0.0, signed=False, stop_without_pulse=True),
            self._actuator("nozzle", previous.nozzle, signed=True),
            self._actuator("bucket", previous.bucket, signed=False),
        )

    def _actuator(self, name: str, held: float, *, signed: bool,
                  stop_without_pulse: bool = False) -> float:  # fmt: skip
        n = JET_WIRING[name]
        width = self.state.outputs[n - 1]
        if width == 0:
            return 0.0 if stop_without_pulse else held
        p = self.params
        lo, trim, hi = p[f"SERVO{n}_MIN"], p[f"SERVO{n}_TRIM"], p[f"SERVO{n}_MAX"]
        pulse = min(max(float(width), lo), hi)
        if pulse >= trim:
            x = (pulse - trim) / (hi - trim) if hi > trim else 0.0
        else:
            x = (pulse - trim) / (trim - lo) if trim > lo else 0.0
        if p[f"SERVO{n}_REVERSED"] != 0.0:
            x = -x
        return min(max(x, -1.0 if signed else 0.0), 1.0)

    # --- input ------------------------------------------------------------------------------

    async def _read(self) -> None:
        link = self.link
        while not self._stop.is_set():
            got = await link.recv_from(0.5)
            if got is None:
                continue
            data, peer = got
            parser = self._parsers.setdefault(peer, Parser(stream=link.stream))
            before = parser.stats.bad_total
            for raw in parser.feed_raw(data):
                self._handle(raw, time.monotonic())
            self.stats.bad_packets += parser.stats.bad_total - before

    def _handle(self, raw: RawPacket, now_s: float) -> None:
        if now_s < self._silent_until:
            return
        name = raw.spec.name
        handler = getattr(self, f"_on_{name.lower()}", None)
        if handler is None:
            return
        msg = to_message(raw)
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.encoder.sysid):
            return
        handler(msg, raw, now_s)

    def _on_rc_channels_override(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        if raw.sysid != round(self.params["SYSID_MYGCS"]):
            self.stats.overrides_refused += 1  # ArduPilot drops these without a word
            return
        self.stats.overrides += 1
        overrides = self.state.overrides
        for ch in range(1, 19):
            value = getattr(msg, f"chan{ch}_raw")
            if ch <= 8:
                if value == RC_IGNORE:
                    continue
                release = value == 0
            else:
                if value in (0, RC_IGNORE):
                    continue
                release = value == RC_RELEASE_HIGH
            if release:
                overrides.pop(ch, None)
            else:
                overrides[ch] = _Override(value, now_s)

    def _on_command_long(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        result = mav.MAV_RESULT_ACCEPTED
        command = msg.command
        if command == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(round(msg.param1), msg.param2)
        elif command == mav.MAV_CMD_DO_SET_SERVO:
            result = self._set_servo(round(msg.param1), round(msg.param2))
        elif command == mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and round(msg.param1) == 1:
            self._send(mav.MAVLink_command_ack_message(command, result, 0, 0, raw.sysid,
                                                       raw.compid))  # fmt: skip
            self.reboot(now_s)
            return
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        self._send(mav.MAVLink_command_ack_message(command, result, 0, 0, raw.sysid, raw.compid))

    def _set_interval(self, msgid: int, interval_us: float) -> int:
        name = _BY_ID.get(msgid)
        if name is None:
            return int(mav.MAV_RESULT_DENIED)
        if interval_us < 0:
            self.streams.pop(name, None)
            return int(mav.MAV_RESULT_ACCEPTED)
        self._start_stream(name, 1e6 / interval_us if interval_us > 0 else 4.0)
        return int(mav.MAV_RESULT_ACCEPTED)

    def _start_stream(self, name: str, hz: float) -> None:
        fastest = MAX_RATE_OF_LOOP * 1e6 / self.world.imu_period_usec
        interval = round(1e6 / min(hz, fastest))
        self.streams[name] = Stream(interval, self.world.time_usec)

    def _set_servo(self, output: int, pulse: int) -> int:
        if not 1 <= output <= 16:
            return int(mav.MAV_RESULT_DENIED)
        function = round(self.params[f"SERVO{output}_FUNCTION"])
        if not (function in (0, 1) or 51 <= function <= 66):
            self._say_once(f"servo{output}", f"sitl --as-fc: ServoRelayEvent: Channel {output} "
                                             "is already in use")  # fmt: skip
            return int(mav.MAV_RESULT_FAILED)
        self.stats.set_servos += 1
        self.state.set_pulses[output] = pulse
        return int(mav.MAV_RESULT_ACCEPTED)

    def _on_request_data_stream(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        groups = STREAM_GROUPS.values() if msg.req_stream_id == 0 else (
            STREAM_GROUPS.get(msg.req_stream_id, ()),)  # fmt: skip
        for group in groups:
            for name in group:
                if msg.start_stop == 0 or msg.req_message_rate == 0:
                    self.streams.pop(name, None)
                else:
                    self._start_stream(name, float(msg.req_message_rate))

    def _on_param_request_read(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        names = list(self.params)
        name = _text(msg.param_id)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else ""
        if name in self.params:
            self._param_value(name)

    def _on_param_request_list(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        for name in self.params:
            self._param_value(name)

    def _on_param_set(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        name = _text(msg.param_id)
        if name in self.params and math.isfinite(msg.param_value):
            self.params[name] = float(msg.param_value)
            self._param_value(name)

    def _param_value(self, name: str) -> None:
        names = list(self.params)
        self._send(mav.MAVLink_param_value_message(
            name.encode(), self.params[name], mav.MAV_PARAM_TYPE_REAL32, len(names),
            names.index(name)))  # fmt: skip

    def _on_timesync(self, msg: MAVLinkMessage, raw: RawPacket, now_s: float) -> None:
        if msg.tc1 == 0:
            self._send(mav.MAVLink_timesync_message(self.boot_usec() * 1000, msg.ts1))

    def reboot(self, now_s: float) -> None:
        """As a real one reboots: silent a moment, then its time starts again, all forgotten."""
        self.stats.reboots += 1
        self._silent_until = now_s + REBOOT_SILENCE_S
        self._boot_at_usec = self.world.time_usec  # its time since boot starts again now
        self.streams.clear()
        self.state.overrides.clear()
        self.state.set_pulses.clear()
        self._next_heartbeat_usec = 0

    def _say_once(self, kind: str, line: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            print(line, file=self._log, flush=True)


def _i16(x: float) -> int:
    """As the C cast of ArduPilot's float to int16_t (toward zero), kept inside the field."""
    return max(-32767, min(32766, int(x)))


def _text(value: Any) -> str:
    text = value.decode("ascii", "replace") if isinstance(value, bytes) else str(value)
    return text.rstrip("\x00")
