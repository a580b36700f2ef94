"""`--actuators servo`: the jets through a flight controller's PWM outputs (a `GuardedSink`).

Mapping (the command's one meaning, `drivers.samples.ActuatorCommand`, onto
pulse widths, per output's `min_us`, `trim_us`, `max_us` and `reversed`):
- throttle 0..1: trim (stopped) .. max; the ESC's "stopped" pulse is its trim;
- nozzle -1..1: min .. trim .. max, linear on each side of trim;
- bucket 0..1: trim (up, thrust forwards) .. max (fully down).
`reversed` mirrors the travel about trim. So the safe value (motor stopped,
nozzle centred, bucket up) is every output at its trim, and disarmed means
trim on every output (GuardedSink's contract).

Two ways to the outputs, `method`:
- "rc_override" (default): RC_CHANNELS_OVERRIDE at `rate_hz` (20 Hz or more),
  each output's RC input channel overridden (65535 leaves the others alone; 0
  would hand one back to the pilot's radio). The flight controller copies an
  RC input to an output when that output's SERVOx_FUNCTION is RCINy (50 + y)
  or RCPassThru (1, the same channel number). ArduPilot accepts overrides only
  from the system id in SYSID_MYGCS (MAV_GCS_SYSID from 4.6); it drops the
  others without a word. So the sink reads SYSID_MYGCS, RC_OVERRIDE_TIME and
  each output's SERVOx_FUNCTION back with PARAM_REQUEST_READ and says plainly
  what is wrong. RC_OVERRIDE_TIME is the flight controller's own failsafe: the
  override lapses that long after our last message.
- "set_servo": MAV_CMD_DO_SET_SERVO per output whose pulse changed (and all of
  them again every `refresh_s`, so one lost command does not stick). ArduPilot
  takes it only on an output whose SERVOx_FUNCTION is 0 (Disabled), and holds
  the pulse with no timeout of its own: if the companion dies the output stays
  where it was. Prefer "rc_override".

The `[servo]` table of the autopilot's config (every key optional):

```toml
[servo]
method = "rc_override"     # or "set_servo"
rate_hz = 25.0             # RC overrides per second (20 or more)
mismatch_us = 15           # SERVO_OUTPUT_RAW this far from what was asked ...
mismatch_s = 1.0           # ... for this long is reported
[servo.motor]              # the jet ESC (both jets): stopped at trim
channel = 3
min_us = 1000
trim_us = 1000
max_us = 2000
reversed = false
[servo.nozzle]             # the nozzle servo: centred at trim
channel = 1
min_us = 1100
trim_us = 1500
max_us = 1900
[servo.bucket]             # the reversing bucket: up at trim
channel = 4
min_us = 1100
trim_us = 1100
max_us = 1900
```

The flight controller's SERVO_OUTPUT_RAW is read back and compared with what
was asked; an output off by more than `mismatch_us` from every pulse asked in
the last `readback_lag_s` for longer than `mismatch_s` is reported (once per
episode), as is a flight controller that never sends SERVO_OUTPUT_RAW.
"""

from __future__ import annotations

import asyncio
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.fc.connection import MAV_RESULT_ACCEPTED, FcConnection
from drivers.mavlink import RawPacket, to_message
from drivers.samples import ActuatorCommand
from drivers.sinks import GuardedSink, OutputLimits
from drivers.tomlconfig import ConfigError, bounded

METHODS = ("rc_override", "set_servo")
RC_IGNORE = 0xFFFF  # RC_CHANNELS_OVERRIDE: leave this channel alone
RC_CHANNELS = 18
MAV_CMD_DO_SET_SERVO = 183
RCIN1_FUNCTION = 51  # SERVOx_FUNCTION: RCIN1..RCIN16 are 51..66
RC_PASSTHRU_FUNCTION = 1
DISABLED_FUNCTION = 0
PARAM_RETRY_S = 1.0
PARAM_TRIES = 5
GCS_SYSID_PARAMS = ("SYSID_MYGCS", "MAV_GCS_SYSID")  # before and from ArduPilot 4.6
RECOMMENDED_OVERRIDE_TIME_S = 0.5


@dataclass(frozen=True, slots=True)
class ServoOutput:
    """One PWM output of the flight controller (SERVOx) and its travel."""

    channel: int = bounded(1, lo=1, hi=16, doc="SERVOx output, and the RC channel overridden")
    min_us: int = bounded(1100, lo=500, hi=2500, unit="us")
    trim_us: int = bounded(1500, lo=500, hi=2500, unit="us", doc="the safe position")
    max_us: int = bounded(1900, lo=500, hi=2500, unit="us")
    reversed: bool = False

    def __post_init__(self) -> None:
        if not self.min_us <= self.trim_us <= self.max_us or self.min_us == self.max_us:
            raise ConfigError(
                f"servo output {self.channel}: need min_us <= trim_us <= max_us and min < max, "
                f"got {self.min_us}, {self.trim_us}, {self.max_us}"
            )

    def pwm(self, value: float, signed: bool) -> int:
        """The pulse for `value` (-1..1 when `signed`, else 0..1), clamped to the travel."""
        lo, hi = (-1.0, 1.0) if signed else (0.0, 1.0)
        x = min(max(value, lo), hi)
        if self.reversed:
            x = -x
        span = (self.max_us - self.trim_us) if x >= 0.0 else (self.trim_us - self.min_us)
        return round(self.trim_us + x * span)


def _motor() -> ServoOutput:
    return ServoOutput(channel=3, min_us=1000, trim_us=1000, max_us=2000)


def _nozzle() -> ServoOutput:
    return ServoOutput(channel=1, min_us=1100, trim_us=1500, max_us=1900)


def _bucket() -> ServoOutput:
    return ServoOutput(channel=4, min_us=1100, trim_us=1100, max_us=1900)


@dataclass(frozen=True, slots=True)
class ServoSettings:
    """The `[servo]` table: which outputs, how to reach them, how to check them."""

    method: str = "rc_override"
    rate_hz: float = bounded(25.0, lo=20.0, hi=100.0, unit="Hz", doc="RC override resend rate")
    refresh_s: float = bounded(1.0, lo=0.1, hi=10.0, unit="s", doc="set_servo: resend all")
    mismatch_us: int = bounded(15, lo=1, hi=500, unit="us", doc="readback tolerance")
    mismatch_s: float = bounded(1.0, lo=0.1, hi=30.0, unit="s")
    readback_lag_s: float = bounded(0.5, lo=0.0, hi=5.0, unit="s")
    readback_hz: float = bounded(10.0, lo=1.0, hi=50.0, unit="Hz", doc="SERVO_OUTPUT_RAW asked")
    motor: ServoOutput = field(default_factory=_motor)
    nozzle: ServoOutput = field(default_factory=_nozzle)
    bucket: ServoOutput = field(default_factory=_bucket)

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ConfigError(f"method: must be one of {', '.join(METHODS)}, got {self.method!r}")
        channels = [self.motor.channel, self.nozzle.channel, self.bucket.channel]
        if len(set(channels)) != 3:
            raise ConfigError(f"motor, nozzle and bucket need three different channels: {channels}")

    @property
    def outputs(self) -> tuple[tuple[str, ServoOutput], ...]:
        return (("motor", self.motor), ("nozzle", self.nozzle), ("bucket", self.bucket))

    def pulses(self, command: ActuatorCommand) -> dict[int, int]:
        """Output channel -> pulse width for a command (see the module doc for the mapping)."""
        return {
            self.motor.channel: self.motor.pwm(command.throttle, signed=False),
            self.nozzle.channel: self.nozzle.pwm(command.nozzle, signed=True),
            self.bucket.channel: self.bucket.pwm(command.bucket, signed=False),
        }

    def what_to_set(self, sysid: int) -> str:
        """The flight-controller parameters this method needs, in one line."""
        if self.method == "rc_override":
            functions = ", ".join(
                f"SERVO{o.channel}_FUNCTION={RCIN1_FUNCTION + o.channel - 1} ({name})"
                for name, o in self.outputs
            )
            return (
                f"servo outputs by RC_CHANNELS_OVERRIDE from system {sysid}: on the flight "
                f"controller set SYSID_MYGCS={sysid} (MAV_GCS_SYSID from 4.6), "
                f"RC_OVERRIDE_TIME={RECOMMENDED_OVERRIDE_TIME_S:g}, {functions}; "
                "any mode, armed or not; safety switch off"
            )
        functions = ", ".join(f"SERVO{o.channel}_FUNCTION=0 ({name})" for name, o in self.outputs)
        return (
            f"servo outputs by DO_SET_SERVO: on the flight controller set {functions}; safety "
            "switch off. DO_SET_SERVO has no timeout on the flight controller: if this "
            "computer stops, the outputs hold their last pulse"
        )


@dataclass
class _Readback:
    asked: deque[tuple[float, int]] = field(default_factory=deque)  # (monotonic, pulse)
    off_since: float | None = None
    said: bool = False


class ServoSink(GuardedSink):
    def __init__(
        self,
        connection: FcConnection,
        settings: ServoSettings | None = None,
        limits: OutputLimits | None = None,
        name: str = "servo",
    ) -> None:
        self.settings = settings or ServoSettings()
        rc = self.settings.method == "rc_override"
        super().__init__(name, limits, resend_hz=self.settings.rate_hz if rc else 0.0)
        self.connection = connection.acquire()
        self.pulses: dict[int, int] = self.settings.pulses(self.current)
        self.fc_params: dict[str, float] = {}
        self.readbacks = {o.channel: _Readback() for _n, o in self.settings.outputs}
        self.readback_seen = False
        self._sent_pulses: dict[int, int] = {}
        self._last_refresh = 0.0
        self._param_asks = 0
        self._told = False
        self._said_acks: set[str] = set()
        self._said_no_readback = False
        self._started: float | None = None
        connection.want("SERVO_OUTPUT_RAW", self.settings.readback_hz)
        connection.listeners.append(self._on_packets)

    # --- GuardedSink -------------------------------------------------------------------------

    def _send(self, command: ActuatorCommand) -> None:
        self.pulses = pulses = self.settings.pulses(command)
        now = time.monotonic()
        for channel, pulse in pulses.items():
            asked = self.readbacks[channel].asked
            asked.append((now, pulse))
            while len(asked) > 1 and asked[0][0] < now - self.settings.readback_lag_s:
                asked.popleft()
        if self.settings.method == "rc_override":
            values = [RC_IGNORE] * RC_CHANNELS
            for channel, pulse in pulses.items():
                values[channel - 1] = pulse
            self.connection.send(
                mav.MAVLink_rc_channels_override_message(*self.connection.target, *values)
            )
            return
        refresh = now - self._last_refresh >= self.settings.refresh_s
        if refresh:
            self._last_refresh = now
        for channel, pulse in pulses.items():
            if refresh or self._sent_pulses.get(channel) != pulse:
                self.connection.command_long(MAV_CMD_DO_SET_SERVO, channel, pulse)
                self._sent_pulses[channel] = pulse

    def _close(self) -> None:
        if self._on_packets in self.connection.listeners:
            self.connection.listeners.remove(self._on_packets)
        self.connection.release()

    async def run(self) -> None:
        self._tell_once()
        async with asyncio.TaskGroup() as group:
            group.create_task(super().run())
            group.create_task(self.connection.run())
            group.create_task(self._ask_params())

    # --- what the flight controller must be set to --------------------------------------

    def _tell_once(self) -> None:
        if not self._told:
            self._told = True
            sysid = self.connection.settings.sysid
            self.events.append(f"{self.name}: {self.settings.what_to_set(sysid)}")

    def wanted_params(self) -> list[str]:
        names = [f"SERVO{o.channel}_FUNCTION" for _n, o in self.settings.outputs]
        if self.settings.method == "rc_override":
            names = [*GCS_SYSID_PARAMS, "RC_OVERRIDE_TIME", *names]
        return names

    async def _ask_params(self) -> None:
        """PARAM_REQUEST_READ for what the method needs, until answered or PARAM_TRIES out."""
        while not self._closed and not self.connection.closed:
            missing = [n for n in self.wanted_params() if n not in self.fc_params]
            answered_sysid = any(n in self.fc_params for n in GCS_SYSID_PARAMS)
            missing = [n for n in missing if not (n in GCS_SYSID_PARAMS and answered_sysid)]
            if not missing:
                return
            if self.connection.fc_sysid:
                if self._param_asks >= PARAM_TRIES:
                    self.events.append(
                        f"{self.name}: the flight controller did not answer for "
                        f"{', '.join(missing)}; its settings are unchecked"
                    )
                    return
                self._param_asks += 1
                for name in missing:
                    self.connection.send(mav.MAVLink_param_request_read_message(
                        *self.connection.target, name.encode(), -1))  # fmt: skip
            await asyncio.sleep(PARAM_RETRY_S)

    def _on_param(self, name: str, value: float) -> None:
        if name not in self.wanted_params() or name in self.fc_params:
            return
        self.fc_params[name] = value
        ours = self.connection.settings.sysid
        if name in GCS_SYSID_PARAMS and round(value) != ours:
            self.events.append(
                f"{self.name}: the flight controller takes RC overrides only from system "
                f"{value:.0f} ({name}) and we are {ours}: set {name}={ours} on it (or "
                f"[fc] sysid = {value:.0f} here); until then it ignores every override"
            )
        elif name == "RC_OVERRIDE_TIME":
            if value == 0.0:
                self.events.append(f"{self.name}: RC_OVERRIDE_TIME is 0: the flight controller "
                                   "ignores RC overrides; set it to "
                                   f"{RECOMMENDED_OVERRIDE_TIME_S:g}")  # fmt: skip
            elif value < 0.0 or value > 1.0:
                self.events.append(
                    f"{self.name}: RC_OVERRIDE_TIME is {value:g} s: if this computer stops, the "
                    f"outputs hold for that long ({'forever' if value < 0 else f'{value:g} s'}); "
                    f"set it to {RECOMMENDED_OVERRIDE_TIME_S:g}"
                )
        elif name.endswith("_FUNCTION"):
            channel = int(name.removeprefix("SERVO").removesuffix("_FUNCTION"))
            function = round(value)
            if self.settings.method == "rc_override":
                ok = function in (RCIN1_FUNCTION + channel - 1, RC_PASSTHRU_FUNCTION)
                want = f"{RCIN1_FUNCTION + channel - 1} (RCIN{channel})"
            else:
                ok = function == DISABLED_FUNCTION
                want = "0 (Disabled)"
            if not ok:
                self.events.append(
                    f"{self.name}: {name} is {function}: set it to {want}, or this output "
                    "does not follow"
                )

    # --- what the flight controller says back --------------------------------------------

    def _on_packets(self, packets: Sequence[RawPacket]) -> None:
        connection = self.connection
        for raw in packets:
            if not connection.is_fc(raw):
                continue
            name = raw.spec.name
            if name == "SERVO_OUTPUT_RAW":
                self._readback(to_message(raw), time.monotonic())
            elif name == "PARAM_VALUE":
                msg = to_message(raw)
                param = msg.param_id.decode("ascii", "replace") if isinstance(
                    msg.param_id, bytes) else str(msg.param_id)  # fmt: skip
                self._on_param(param.rstrip("\x00"), float(msg.param_value))
            elif name == "COMMAND_ACK":
                ack = to_message(raw)
                if ack.command == MAV_CMD_DO_SET_SERVO and ack.result != MAV_RESULT_ACCEPTED:
                    kind = f"set_servo_refused_{ack.result}"
                    if kind not in self._said_acks:
                        self._said_acks.add(kind)
                        self.events.append(
                            f"{self.name}: DO_SET_SERVO refused (MAV_RESULT {ack.result}): an "
                            "output's SERVOx_FUNCTION must be 0 (Disabled)"
                        )

    def _readback(self, msg: object, now: float) -> None:
        if getattr(msg, "port", 0) != 0:
            return
        self.readback_seen = True
        settings = self.settings
        for channel, readback in self.readbacks.items():
            reading = getattr(msg, f"servo{channel}_raw", 0)
            asked = readback.asked
            if not asked:
                continue
            close = any(abs(reading - pulse) <= settings.mismatch_us for _t, pulse in asked)
            if close:
                if readback.said:
                    self.events.append(f"{self.name}: SERVO{channel} follows again ({reading} us)")
                readback.off_since, readback.said = None, False
                continue
            if readback.off_since is None:
                readback.off_since = now
            elif now - readback.off_since > settings.mismatch_s and not readback.said:
                readback.said = True
                self.events.append(
                    f"{self.name}: SERVO{channel} reads {reading} us but {asked[-1][1]} us was "
                    f"asked, for {now - readback.off_since:.1f} s: check SERVO{channel}_FUNCTION, "
                    "the flight controller's mode and its safety switch"
                )

    def check(self, now: float | None = None) -> None:
        super().check(now)
        if not self.readback_seen and not self._said_no_readback and self.sent > 0:
            started = self._started if self._started is not None else time.monotonic()
            if (time.monotonic() if now is None else now) - started > 5.0:
                self._said_no_readback = True
                self.events.append(f"{self.name}: no SERVO_OUTPUT_RAW from the flight "
                                   "controller: the outputs are unchecked")  # fmt: skip
        if self._started is None:
            self._started = time.monotonic() if now is None else now
