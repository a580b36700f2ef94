"""The simulated world: boat, environment, sensors and faults, advanced frame by frame.

This is the API the UDP link drives. `World.advance` applies one actuator command
for a frame, steps the hull at the fixed physics step and returns the sensor
samples taken in the frame (at IMU instants) with the truth at its end. One
SeedSequence spawns a child Generator per random source in a fixed order, so the
same seed gives the same run bit for bit.

The steps of a frame run in one call of the hull's compiled loop
(`sitl.hull.integrate_steps`), which leaves the truth after each step in a row of
floats; the sensors read the rows at IMU instants. A BoatState is built only for
`on_step` (the truth CSV) and when `state` is read, because building a 14-field
frozen dataclass costs more than a compiled physics step.

Faults: during a "gps_outage" no fixes are produced; during a "mag_outage" no
magnetometer samples; during an "imu_outage" the IMU samples are still produced
(the link's lockstep is timed by them) but read NaN, as a failed chip does.
"gcs_link_loss" is the link's business; `fault_active` reports it.

The battery (sitl/battery.py) supplies the motors: before each frame's steps the hull
gets the pack's voltage and its resistance at the frame's duty, after them the pack
is charged with the current the steps drew; the battery monitor samples the pack at
its rate, at IMU instants like the other sensors.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from drivers.geo import LocalFrame
from drivers.samples import (
    ActuatorCommand,
    BatterySample,
    GpsFix,
    ImuSample,
    MagSample,
    RpmSample,
    TruthState,
)
from sitl.battery import Battery
from sitl.config import BatteryConfig, BoatConfig, EnvironmentConfig
from sitl.environment import Environment
from sitl.hull import ROW_FIELDS, STATE_FIELDS, BoatModel, BoatState, initial_state
from sitl.sensors import BatteryMonitor, Gps, Imu, Magnetometer, RpmSensor
from sitl.waterjet import RPM_PER_RADPS

FAULT_KINDS = ("gps_outage", "mag_outage", "imu_outage", "gcs_link_loss")
# The first of the columns of a step's row the IMU reads: u, v, r, u', v'.
IMU_MOTION = ROW_FIELDS.index("u_mps")
MOTOR_CURRENT = ROW_FIELDS.index("motor_current_a")


@dataclass(frozen=True)
class Fault:
    kind: str  # one of FAULT_KINDS
    start_s: float
    duration_s: float

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r}; expected one of {FAULT_KINDS}")
        if not (math.isfinite(self.start_s) and math.isfinite(self.duration_s)):
            raise ValueError("fault start_s and duration_s must be finite")
        if self.duration_s < 0.0:
            raise ValueError(f"fault duration_s must be >= 0, got {self.duration_s}")

    def active(self, time_usec: int) -> bool:
        start = round(self.start_s * 1e6)
        return start <= time_usec < start + round(self.duration_s * 1e6)


@dataclass(frozen=True)
class Home:
    lat_deg: float
    lon_deg: float
    heading_deg: float = 0.0
    alt_m: float = 0.0


@dataclass(slots=True)  # a value, not frozen for speed, as drivers/samples.py explains
class Frame:
    time_usec: int  # end of the frame == time of the last IMU sample
    imu: tuple[ImuSample, ...]  # in time order, the IMU samples whose time is in (start, end]
    mag: tuple[MagSample, ...]  # each with a time_usec equal to one of the imu times
    gps: tuple[GpsFix, ...]
    rpm: tuple[RpmSample, ...]
    truth: TruthState  # at time_usec
    battery: tuple[BatterySample, ...] = ()  # the battery monitor's, at IMU times


class World:
    def __init__(
        self,
        config: BoatConfig,
        home: Home,
        seed: int,
        environment: EnvironmentConfig | None = None,
        faults: Sequence[Fault] = (),
        battery: BatteryConfig | None = None,
    ) -> None:
        """`environment` and `battery` replace the config's (a scenario's tables)."""
        self.config = config
        self.home = home
        self.faults = tuple(faults)
        self.local = LocalFrame(home.lat_deg, home.lon_deg, home.alt_m)
        self.model = BoatModel(config)
        self.step_usec = config.physics_step_usec
        self.imu_period_usec = config.imu_period_usec
        imu_rate = config.imu.rate_hz
        self.mag_every = round(imu_rate / config.mag.rate_hz)
        self.gps_every = round(imu_rate / config.gps.rate_hz)
        self.rpm_every = round(imu_rate / config.rpm_sensor.rate_hz)
        self.battery_every = round(imu_rate / config.battery_monitor.rate_hz)
        # Children by index: a source added at the end leaves the others' numbers as they were.
        env_rng, imu_rng, mag_rng, gps_rng, rpm_rng, battery_rng = (
            np.random.Generator(np.random.PCG64(s)) for s in np.random.SeedSequence(seed).spawn(6)
        )
        dt_s = self.step_usec * 1e-6
        imu_s = self.imu_period_usec * 1e-6
        self.environment = Environment(
            environment if environment is not None else config.environment,
            config.wind_model,
            config.wave_model,
            dt_s,
            env_rng,
        )
        self.imu = Imu(config.imu, imu_s, imu_rng)
        self.mag = Magnetometer(config.mag, mag_rng)
        self.gps = Gps(config.gps, self.local, imu_s * self.gps_every, imu_s, gps_rng)
        self.rpm_sensor = RpmSensor(config.rpm_sensor, rpm_rng)
        self.battery = Battery(battery if battery is not None else config.battery,
                               config.waterjet.count)
        self.battery_monitor = BatteryMonitor(config.battery_monitor, battery_rng)
        self.steps_per_imu = self.imu_period_usec // self.step_usec
        self.integrate_steps = self.model.steps_integrator_for(dt_s)
        self.outages = {kind: tuple((round(f.start_s * 1e6),
                                     round(f.start_s * 1e6) + round(f.duration_s * 1e6))
                                    for f in self.faults if f.kind == kind)
                        for kind in FAULT_KINDS}
        self._sensor_outages = (self.outages["imu_outage"], self.outages["mag_outage"],
                                self.outages["gps_outage"])
        start = initial_state(0, math.radians(home.heading_deg))
        self._time_usec = start.time_usec
        self._state: BoatState | None = start
        self._x = np.array(_fields(start)[1:])  # STATE_FIELDS; integrate_steps updates it
        self._rows = np.empty((0, len(ROW_FIELDS)))  # ROW_FIELDS after each step of a frame
        c, s = math.cos(start.yaw_rad), math.sin(start.yaw_rad)
        self.gps.record(start.north_m, start.east_m, c * start.u_mps - s * start.v_mps,
                        s * start.u_mps + c * start.v_mps)

    @property
    def time_usec(self) -> int:
        return self._time_usec

    @property
    def state(self) -> BoatState:
        if self._state is None:
            self._state = BoatState(self._time_usec, *self._x.tolist())
        return self._state

    def esc_reading(self) -> tuple[float, float]:
        """What each ESC measures at the end of the last frame: the pack's voltage and the
        current it draws from the pack."""
        pack = self.battery
        return pack.terminal_v, pack.current_a / pack.motors

    def fault_active(self, kind: str, time_usec: int | None = None) -> bool:
        t = self._time_usec if time_usec is None else time_usec
        return any(f.kind == kind and f.active(t) for f in self.faults)

    def advance(
        self,
        command: ActuatorCommand,
        duration_usec: int,
        on_step: Callable[[BoatState], None] | None = None,
    ) -> Frame:
        """Step through `duration_usec` (whole IMU periods) under `command`; see the module doc."""
        if duration_usec <= 0 or duration_usec % self.imu_period_usec:
            raise ValueError(
                f"duration_usec must be a positive multiple of the IMU period "
                f"{self.imu_period_usec} us, got {duration_usec}"
            )
        throttle, nozzle_cmd, bucket_cmd = _clamped(command)
        step, period, steps_per_imu = self.step_usec, self.imu_period_usec, self.steps_per_imu
        steps = duration_usec // step
        t = self._time_usec
        out = self._rows
        if len(out) != steps:
            out = self._rows = np.empty((steps, len(ROW_FIELDS)))
        table, row = self.environment.forcing_table(t, step, steps)
        pack = self.battery
        supply_v = pack.open_circuit_v()
        self.model.set_supply(supply_v, pack.series_ohm(throttle))
        self.integrate_steps(self.model.constants, self.environment.wind, table, row, self._x,
                             throttle, nozzle_cmd, bucket_cmd, step * 1e-6, out)
        rows = out.tolist()
        pack.draw(throttle, [r[MOTOR_CURRENT] for r in rows], step * 1e-6)
        if on_step is not None:
            for k, truth_row in enumerate(rows, 1):
                on_step(BoatState(t + k * step, *truth_row[:len(STATE_FIELDS)]))
        first = t + period
        end = t + steps * step
        imu_out, mag_out, gps_out = self._sensor_outages
        valid = ([not _within(imu_out, when) for when in range(first, end + 1, period)]
                 if imu_out else ())
        imu = self.imu.samples(first, period, out, steps_per_imu - 1, steps_per_imu, IMU_MOTION,
                               steps // steps_per_imu, valid)
        mag: list[MagSample] = []
        gps: list[GpsFix] = []
        rpm: list[RpmSample] = []
        battery: list[BatterySample] = []
        mag_sample, rpm_sample = self.mag.sample, self.rpm_sensor.sample
        gps_record, gps_sample = self.gps.record, self.gps.sample
        mag_every, gps_every, rpm_every = self.mag_every, self.gps_every, self.rpm_every
        for k in range(steps_per_imu - 1, steps, steps_per_imu):
            (north, east, _, _, _, _, _, _, w, _, _, _, _, c, s, vel_n, vel_e) = rows[k]
            t += period
            tick = t // period
            gps_record(north, east, vel_n, vel_e)
            if tick % mag_every == 0 and (not mag_out or not _within(mag_out, t)):
                mag.append(mag_sample(t, c, s))
            if tick % gps_every == 0:
                fix = gps_sample(t, not gps_out or not _within(gps_out, t))
                if fix is not None:
                    gps.append(fix)
            if tick % rpm_every == 0:
                rpm.append(rpm_sample(t, w * RPM_PER_RADPS))
            if tick % self.battery_every == 0:
                amps = pack.pack_current_a(throttle, rows[k][MOTOR_CURRENT])
                battery.append(self.battery_monitor.sample(
                    t, supply_v - pack.resistance_ohm * amps, amps))
        self._time_usec = t
        self._state = None
        (north, east, psi, _, _, r, _, _, _, _, _, _, _, _, _, vel_n, vel_e) = rows[-1]
        lat, lon, alt = self.local.to_geodetic(north, east)
        truth = TruthState(t, lat, lon, alt, 0.0, 0.0, psi, 0.0, 0.0, r, vel_n, vel_e, 0.0)
        return Frame(t, tuple(imu), tuple(mag), tuple(gps), tuple(rpm), truth, tuple(battery))

    def truth(self, state: BoatState) -> TruthState:
        lat, lon, alt = self.local.to_geodetic(state.north_m, state.east_m)
        return TruthState(
            time_usec=state.time_usec,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt,
            roll_rad=0.0,
            pitch_rad=0.0,
            yaw_rad=state.yaw_rad,
            roll_rate_radps=0.0,
            pitch_rate_radps=0.0,
            yaw_rate_radps=state.r_radps,
            vel_north_mps=state.vel_north_mps,
            vel_east_mps=state.vel_east_mps,
            vel_down_mps=0.0,
        )


def _within(windows: tuple[tuple[int, int], ...], time_usec: int) -> bool:
    return any(start <= time_usec < end for start, end in windows)


def _fields(s: BoatState) -> tuple[int, float, float, float, float, float, float, float, float,
                                   float, float, float, float, float]:
    return (s.time_usec, s.north_m, s.east_m, s.yaw_rad, s.u_mps, s.v_mps, s.r_radps,
            s.u_dot_mps2, s.v_dot_mps2, s.motor_radps, s.motor_current_a, s.nozzle_rad,
            s.bucket, s.thrust_n)


def _clamped(command: ActuatorCommand) -> tuple[float, float, float]:
    """(throttle, nozzle, bucket) within the actuators' travel; a non-finite one is a bug."""
    throttle, nozzle, bucket = command.throttle, command.nozzle, command.bucket
    isfinite = math.isfinite
    if not (isfinite(throttle) and isfinite(nozzle) and isfinite(bucket)):
        raise ValueError(f"actuator command must be finite, got {command}")
    # As floats, because an int would make numba compile the step loop anew for it; and
    # by comparisons, a third of the cost of min and max.
    return (float(throttle) if 0.0 <= throttle <= 1.0 else (0.0 if throttle < 0.0 else 1.0),
            float(nozzle) if -1.0 <= nozzle <= 1.0 else (-1.0 if nozzle < -1.0 else 1.0),
            float(bucket) if 0.0 <= bucket <= 1.0 else (0.0 if bucket < 0.0 else 1.0))


TRUTH_COLUMNS = (
    "time_usec", "north_m", "east_m", "yaw_rad", "u_mps", "v_mps", "r_radps",
    "vel_north_mps", "vel_east_mps", "rpm", "motor_current_a", "nozzle_rad", "bucket",
    "thrust_n",
)


def truth_csv_header() -> str:
    return ",".join(TRUTH_COLUMNS)


def truth_csv_row(state: BoatState) -> str:
    """One CSV line (no newline); repr-exact floats so equal runs give equal text."""
    values = (
        state.north_m, state.east_m, state.yaw_rad, state.u_mps, state.v_mps, state.r_radps,
        state.vel_north_mps, state.vel_east_mps, state.rpm, state.motor_current_a,
        state.nozzle_rad, state.bucket, state.thrust_n,
    )
    return f"{state.time_usec},{','.join(map(repr, values))}"
