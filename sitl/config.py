"""The simulated boat's configuration: `configs/boat.toml` as nested frozen dataclasses.

Every number has a unit in its name or its `bounded(unit=...)`; where each default
comes from is written next to it in `configs/boat.toml`. Cross-field rules (sample
rates that divide the IMU rate, periods that are whole physics steps) are checked
once in `load_boat_config`, so the simulator's hot loop never re-checks them.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers.defaults import REPOSITORY_CONFIGS, builtin_defaults_warning, default_config
from drivers.tomlconfig import ConfigError, bounded, from_dict, read_toml

# The repository's configs/boat.toml (the installed copy's, drivers/configs/, if no checkout).
DEFAULT_CONFIG_PATH = default_config("boat.toml") or REPOSITORY_CONFIGS / "boat.toml"


@dataclass(frozen=True)
class HullConfig:
    mass_kg: float = bounded(4.0, lo=0.0, lo_open=True, unit="kg")
    length_m: float = bounded(1.0, lo=0.0, lo_open=True, unit="m")
    beam_m: float = bounded(0.3, lo=0.0, lo_open=True, unit="m")
    yaw_inertia_kgm2: float = bounded(0.36, lo=0.0, lo_open=True, unit="kg m^2")
    added_mass_surge_kg: float = bounded(0.2, lo=0.0, unit="kg")
    added_mass_sway_kg: float = bounded(2.0, lo=0.0, unit="kg")
    added_inertia_yaw_kgm2: float = bounded(0.1, lo=0.0, unit="kg m^2")
    surge_damping_lin_nspm: float = bounded(0.4, lo=0.0, unit="N s/m")
    surge_damping_quad_ns2pm2: float = bounded(0.59, lo=0.0, unit="N s^2/m^2")
    sway_damping_lin_nspm: float = bounded(5.0, lo=0.0, unit="N s/m")
    sway_damping_quad_ns2pm2: float = bounded(25.0, lo=0.0, unit="N s^2/m^2")
    yaw_damping_lin_nms: float = bounded(0.2, lo=0.0, unit="N m s")
    yaw_damping_quad_nms2: float = bounded(0.4, lo=0.0, unit="N m s^2")
    stern_lift_ns2pm2: float = bounded(4.0, lo=0.0, unit="N s^2/m^2")
    stern_lift_x_m: float = bounded(-0.4, hi=0.0, unit="m")


@dataclass(frozen=True)
class WaterjetConfig:
    count: int = bounded(2, lo=1, hi=4)
    nozzle_diameter_m: float = bounded(0.008, lo=0.0, lo_open=True, unit="m")
    flow_per_rad_m3: float = bounded(2.85e-7, lo=0.0, lo_open=True, unit="m^3/rad")
    pump_efficiency: float = bounded(0.5, lo=0.0, hi=1.0, lo_open=True)
    reverse_efficiency: float = bounded(0.6, lo=0.0, hi=1.0)
    x_m: float = bounded(-0.45, hi=0.0, unit="m")
    water_density_kgpm3: float = bounded(1000.0, lo=900.0, hi=1100.0, unit="kg/m^3")


@dataclass(frozen=True)
class MotorConfig:
    resistance_ohm: float = bounded(0.515, lo=0.0, lo_open=True, unit="ohm")
    inductance_h: float = bounded(1.29e-4, lo=0.0, lo_open=True, unit="H")
    back_emf_vs_per_rad: float = bounded(6.88e-3, lo=0.0, lo_open=True, unit="V s/rad")
    torque_nm_per_a: float = bounded(6.88e-3, lo=0.0, lo_open=True, unit="N m/A")
    inertia_kgm2: float = bounded(5e-6, lo=0.0, lo_open=True, unit="kg m^2")
    coulomb_friction_nm: float = bounded(1e-3, lo=0.0, unit="N m")
    viscous_friction_nms: float = bounded(2e-7, lo=0.0, unit="N m s")


# Resting (open-circuit) voltage of one LiPo cell at 0 %, 5 %, ... 100 % charge: the
# common LiPo discharge chart (4.20 V full, 3.84 V half, 3.27 V empty).
LIPO_CELL_OCV_V = (
    3.27, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
    3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20,
)  # fmt: skip


@dataclass(frozen=True)
class BatteryConfig:
    """The pack behind both motors (sitl/battery.py); a scenario's [battery] replaces it."""

    cells: int = bounded(3, lo=1, hi=14)
    capacity_mah: float = bounded(5000.0, lo=0.0, lo_open=True, unit="mAh")
    internal_resistance_ohm: float = bounded(0.03, lo=0.0, hi=10.0, unit="ohm")
    initial_charge: float = bounded(1.0, lo=0.0, hi=1.0)
    cell_ocv_v: tuple[float, ...] = field(default=LIPO_CELL_OCV_V)


@dataclass(frozen=True)
class BatteryMonitorConfig:
    """A power module: the pack's voltage and current, as a flight controller reads them."""

    rate_hz: float = bounded(10.0, lo=0.0, lo_open=True, unit="Hz")
    voltage_noise_v: float = bounded(0.01, lo=0.0, unit="V")
    current_noise_a: float = bounded(0.05, lo=0.0, unit="A")


@dataclass(frozen=True)
class NozzleConfig:
    max_angle_deg: float = bounded(30.0, lo=0.0, hi=60.0, lo_open=True, unit="deg")
    slew_deg_per_s: float = bounded(300.0, lo=0.0, lo_open=True, unit="deg/s")


@dataclass(frozen=True)
class BucketConfig:
    slew_per_s: float = bounded(3.0, lo=0.0, lo_open=True, unit="1/s")


@dataclass(frozen=True)
class EnvironmentConfig:
    """The scenario's water and air: the keys of a scenario's [environment] table."""

    current_speed_mps: float = bounded(0.0, lo=0.0, hi=5.0, unit="m/s")
    current_towards_deg: float = bounded(0.0, lo=-360.0, hi=360.0, unit="deg")
    wind_speed_mps: float = bounded(0.0, lo=0.0, hi=30.0, unit="m/s")
    wind_towards_deg: float = bounded(0.0, lo=-360.0, hi=360.0, unit="deg")
    wave_height_m: float = bounded(0.0, lo=0.0, hi=2.0, unit="m")
    current_variation_mps: float = bounded(0.0, lo=0.0, hi=5.0, unit="m/s")
    current_variation_period_s: float = bounded(600.0, lo=0.0, lo_open=True, unit="s")


@dataclass(frozen=True)
class WindModelConfig:
    air_density_kgpm3: float = bounded(1.225, lo=0.0, lo_open=True, unit="kg/m^3")
    frontal_area_m2: float = bounded(0.03, lo=0.0, unit="m^2")
    lateral_area_m2: float = bounded(0.08, lo=0.0, unit="m^2")
    drag_coeff_x: float = bounded(0.8, lo=0.0)
    drag_coeff_y: float = bounded(1.0, lo=0.0)
    pressure_center_x_m: float = bounded(0.1, lo=-1.0, hi=1.0, unit="m")


@dataclass(frozen=True)
class WaveModelConfig:
    period_s: float = bounded(1.2, lo=0.1, unit="s")
    damping_ratio: float = bounded(0.15, lo=0.01, hi=0.9)
    surge_force_n_per_m: float = bounded(6.0, lo=0.0, unit="N/m")
    sway_force_n_per_m: float = bounded(10.0, lo=0.0, unit="N/m")
    yaw_moment_nm_per_m: float = bounded(1.5, lo=0.0, unit="N m/m")


@dataclass(frozen=True)
class GpsConfig:
    rate_hz: float = bounded(5.0, lo=0.0, lo_open=True, unit="Hz")
    latency_s: float = bounded(0.1, lo=0.0, hi=2.0, unit="s")
    noise_m: float = bounded(0.5, lo=0.0, unit="m")
    bias_sigma_m: float = bounded(1.0, lo=0.0, unit="m")
    bias_tau_s: float = bounded(60.0, lo=0.0, lo_open=True, unit="s")
    vel_noise_mps: float = bounded(0.1, lo=0.0, unit="m/s")
    alt_noise_m: float = bounded(2.0, lo=0.0, unit="m")
    eph_m: float = bounded(1.5, lo=0.0, unit="m")
    epv_m: float = bounded(3.0, lo=0.0, unit="m")
    satellites: int = bounded(10, lo=0, hi=64)
    # GPS_FIX_TYPE reported: 3 a 3D fix, 4 DGPS, 5 RTK float, 6 RTK fixed.
    fix_type: int = bounded(3, lo=2, hi=6)


@dataclass(frozen=True)
class ImuConfig:
    rate_hz: float = bounded(100.0, lo=0.0, lo_open=True, unit="Hz")
    accel_noise_mps2: float = bounded(0.05, lo=0.0, unit="m/s^2")
    gyro_noise_radps: float = bounded(0.005, lo=0.0, unit="rad/s")
    accel_bias_mps2: tuple[float, ...] = field(default=(0.05, -0.03, 0.02))
    gyro_bias_radps: tuple[float, ...] = field(default=(0.002, -0.001, 0.003))
    accel_bias_walk_mps2_rts: float = bounded(0.001, lo=0.0, unit="m/s^2/sqrt(s)")
    gyro_bias_walk_radps_rts: float = bounded(1e-4, lo=0.0, unit="rad/s/sqrt(s)")


@dataclass(frozen=True)
class MagConfig:
    rate_hz: float = bounded(50.0, lo=0.0, lo_open=True, unit="Hz")
    declination_deg: float = bounded(5.0, lo=-180.0, hi=180.0, unit="deg")
    inclination_deg: float = bounded(53.0, lo=-90.0, hi=90.0, unit="deg")
    strength_gauss: float = bounded(0.45, lo=0.0, lo_open=True, hi=1.0, unit="gauss")
    noise_gauss: float = bounded(0.003, lo=0.0, unit="gauss")
    hard_iron_gauss: tuple[float, ...] = field(default=(0.02, -0.01, 0.005))


@dataclass(frozen=True)
class RpmSensorConfig:
    rate_hz: float = bounded(10.0, lo=0.0, lo_open=True, unit="Hz")
    noise_rpm: float = bounded(50.0, lo=0.0, unit="rpm")


@dataclass(frozen=True)
class SimConfig:
    physics_step_s: float = bounded(0.010, lo=1e-5, hi=0.1, unit="s")
    frame_period_s: float = bounded(0.030, lo=1e-4, hi=1.0, unit="s")


@dataclass(frozen=True)
class BoatConfig:
    hull: HullConfig = field(default_factory=HullConfig)
    waterjet: WaterjetConfig = field(default_factory=WaterjetConfig)
    motor: MotorConfig = field(default_factory=MotorConfig)
    battery: BatteryConfig = field(default_factory=BatteryConfig)
    battery_monitor: BatteryMonitorConfig = field(default_factory=BatteryMonitorConfig)
    nozzle: NozzleConfig = field(default_factory=NozzleConfig)
    bucket: BucketConfig = field(default_factory=BucketConfig)
    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    wind_model: WindModelConfig = field(default_factory=WindModelConfig)
    wave_model: WaveModelConfig = field(default_factory=WaveModelConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    imu: ImuConfig = field(default_factory=ImuConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    rpm_sensor: RpmSensorConfig = field(default_factory=RpmSensorConfig)
    sim: SimConfig = field(default_factory=SimConfig)

    @property
    def physics_step_usec(self) -> int:
        return round(self.sim.physics_step_s * 1e6)

    @property
    def frame_period_usec(self) -> int:
        return round(self.sim.frame_period_s * 1e6)

    @property
    def imu_period_usec(self) -> int:
        return round(1e6 / self.imu.rate_hz)


def usec_of(seconds: float) -> int:
    return round(seconds * 1e6)


def boat_config_from_dict(data: dict[str, Any], where: str = "") -> BoatConfig:
    """Build and cross-check a BoatConfig from a parsed TOML document."""
    config = from_dict(BoatConfig, data, where)
    _check_consistency(config, where)
    return config


def load_boat_config(path: str | Path | None = None) -> BoatConfig:
    """Load `path` (None: `configs/boat.toml`, the repository's or the installed copy's,
    drivers/defaults.py); ConfigError names the bad key.

    Without either file the dataclasses' defaults stand in, which a test keeps equal to
    the file's, and a line on stderr says so.
    """
    p = Path(path) if path is not None else default_config("boat.toml")
    if p is None:
        builtin_defaults_warning("boat.toml", "sitl")
        return BoatConfig()
    data = read_toml(p)
    try:
        return boat_config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None


def replace_environment(config: BoatConfig, environment: EnvironmentConfig) -> BoatConfig:
    return dataclasses.replace(config, environment=environment)


def check_battery(battery: BatteryConfig, where: str = "battery") -> None:
    """The cross-field rules of a [battery] table (the boat's or a scenario's)."""
    ocv = battery.cell_ocv_v
    if len(ocv) < 2:
        raise ConfigError(f"{where}.cell_ocv_v: needs at least 2 voltages (0 % and 100 %)")
    if any(not (math.isfinite(v) and 0.5 <= v <= 5.0) for v in ocv):
        raise ConfigError(f"{where}.cell_ocv_v: each voltage must be 0.5..5 V, got {list(ocv)}")
    if any(b <= a for a, b in itertools.pairwise(ocv)):
        raise ConfigError(f"{where}.cell_ocv_v: must rise from empty to full, got {list(ocv)}")


def _check_consistency(c: BoatConfig, where: str) -> None:
    def key(name: str) -> str:
        return f"{where}.{name}" if where else name

    step = c.physics_step_usec
    if abs(c.sim.physics_step_s * 1e6 - step) > 1e-6:
        raise ConfigError(f"{key('sim.physics_step_s')}: must be a whole number of microseconds")
    imu = c.imu_period_usec
    if abs(1e6 / c.imu.rate_hz - imu) > 1e-6 or imu % step:
        raise ConfigError(
            f"{key('imu.rate_hz')}: the IMU period must be a whole number of physics steps "
            f"({step} us), got {1e6 / c.imu.rate_hz:g} us"
        )
    frame = c.frame_period_usec
    if abs(c.sim.frame_period_s * 1e6 - frame) > 1e-6 or frame % imu:
        raise ConfigError(
            f"{key('sim.frame_period_s')}: must be a whole number of IMU periods ({imu} us)"
        )
    for section, rate in (("mag", c.mag.rate_hz), ("gps", c.gps.rate_hz),
                          ("rpm_sensor", c.rpm_sensor.rate_hz),
                          ("battery_monitor", c.battery_monitor.rate_hz)):
        ratio = c.imu.rate_hz / rate
        if rate > c.imu.rate_hz or abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(
                f"{key(section + '.rate_hz')}: must divide the IMU rate {c.imu.rate_hz:g} Hz, "
                f"got {rate:g}"
            )
    check_battery(c.battery, key("battery"))
    for name, vector in (("imu.accel_bias_mps2", c.imu.accel_bias_mps2),
                         ("imu.gyro_bias_radps", c.imu.gyro_bias_radps),
                         ("mag.hard_iron_gauss", c.mag.hard_iron_gauss)):
        if len(vector) != 3:
            raise ConfigError(f"{key(name)}: must have 3 elements, got {len(vector)}")
