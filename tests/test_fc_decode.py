"""drivers/fc/decode.py: units, axes and sentinels message by message, then a real ArduRover log.

The log (../shared/data/logs/car_rl_mav.tlog, a Pixhawk 4 rover, 829 s) is read as
a tlog is written: an 8-byte big-endian microsecond stamp, then one packet. About 1 s.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.estimation import Estimator, EstimatorConfig
from drivers.fc.decode import GRAVITY_MPS2, decode
from drivers.mavlink import Encoder, Parser, RawPacket
from drivers.samples import (
    BatterySample,
    EscTelemetry,
    GpsFix,
    HeadingSample,
    ImuSample,
    MagSample,
    PressureSample,
    RpmSample,
)

LOG = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "logs" / "car_rl_mav.tlog"


def raw(msg: object) -> RawPacket:
    (packet,) = Parser().feed_raw(Encoder(1, 1).encode(msg))
    return packet


def one(msg: object, untimed_usec: int | None = None) -> tuple[list[object], list[str]]:
    decoded = decode(raw(msg), untimed_usec)
    assert decoded is not None
    return list(decoded.samples), [i.kind for i in decoded.issues]


def test_raw_imu_is_ardupilots_scaled_first_imu_in_frd():
    samples, issues = one(mav.MAVLink_raw_imu_message(
        12_345_678, 10, -20, -1000, 100, -200, 300, 250, -50, 400, 0, 4500))  # fmt: skip
    imu, mag = samples
    assert issues == []
    assert isinstance(imu, ImuSample) and isinstance(mag, MagSample)
    assert imu.time_usec == mag.time_usec == 12_345_678
    assert imu.accel_mps2 == pytest.approx((0.0980665, -0.196133, -GRAVITY_MPS2))  # mG
    assert imu.gyro_radps == pytest.approx((0.1, -0.2, 0.3))  # mrad/s
    assert mag.field_gauss == pytest.approx((0.25, -0.05, 0.4))  # mgauss


def test_scaled_imu2_is_stamped_from_its_milliseconds():
    samples, _ = one(mav.MAVLink_scaled_imu2_message(4_000, 0, 0, -1000, 0, 0, 0, 0, 0, 0, 0))
    assert [type(s) for s in samples] == [ImuSample]  # all-zero compass: none fitted
    assert samples[0].time_usec == 4_000_000


def test_imu_sentinels_and_bounds_are_refused_with_a_kind():
    _, no_imu = one(mav.MAVLink_raw_imu_message(1, 0, 0, 0, 0, 0, 0, 300, 0, 0, 0, 0))
    assert "imu_no_data" in no_imu
    _, clipped = one(mav.MAVLink_raw_imu_message(1, 32767, 0, -1000, 0, 0, 0, 0, 0, 0, 0, 0))
    assert "imu_saturated" in clipped
    _, epoch = one(mav.MAVLink_raw_imu_message(1_700_000_000_000_000, 0, 0, -1000, 0, 0, 0, 0,
                                               0, 0, 0, 0))  # fmt: skip
    assert epoch == ["time_epoch"]


def test_highres_imu_is_si_and_checks_every_float():
    bits = 0x1FFF
    samples, issues = one(mav.MAVLink_highres_imu_message(
        2_000_000, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0, 0, 21.5, bits, 0))
    assert issues == []
    imu, mag, pressure = samples
    assert imu.accel_mps2 == pytest.approx((0.1, 0.2, -9.8))
    assert mag.field_gauss == pytest.approx((0.2, 0.0, 0.4))
    assert isinstance(pressure, PressureSample)
    assert pressure.pressure_pa == pytest.approx(101300.0) and pressure.temperature_c == 21.5
    _, nan = one(mav.MAVLink_highres_imu_message(
        2_000_000, math.nan, 0.2, -9.8, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0x3F, 0))  # fmt: skip
    assert nan == ["imu_nonfinite"]
    # ArduPilot's HIGHRES_IMU: the compass in milligauss x 1000, refused with a hint.
    decoded = decode(raw(mav.MAVLink_highres_imu_message(
        2_000_000, 0, 0, -9.8, 0, 0, 0, 250_000, 0, 400_000, 0, 0, 0, 0, 0x1FF, 0)))
    assert decoded is not None and decoded.issues[0].kind == "mag_range"
    assert "use RAW_IMU" in decoded.issues[0].text


def test_gps_raw_int_units_accuracy_and_yaw():
    samples, issues = one(mav.MAVLink_gps_raw_int_message(
        3_000_000, 3, 379838000, 237275000, 12_345, 80, 120, 250, 9000, 11,
        0, 1500, 2500, 300, 50_000, 9000))  # fmt: skip
    assert issues == []
    fix, heading = samples
    assert isinstance(fix, GpsFix) and isinstance(heading, HeadingSample)
    assert (fix.lat_deg, fix.lon_deg, fix.alt_m) == pytest.approx((37.9838, 23.7275, 12.345))
    assert (fix.vel_north_mps, fix.vel_east_mps) == pytest.approx((0.0, 2.5), abs=1e-12)  # 90 deg
    assert (fix.eph_m, fix.epv_m, fix.satellites, fix.fix_type) == (1.5, 2.5, 11, 3)
    assert heading.heading_rad == pytest.approx(math.pi / 2)
    assert heading.accuracy_rad == pytest.approx(math.radians(0.5))
    # No h_acc: HDOP x 1.5 m; yaw 0 is "no yaw configured", 36000 is north.
    samples, _ = one(mav.MAVLink_gps_raw_int_message(
        3_000_000, 3, 379838000, 237275000, 0, 80, 0xFFFF, 0, 0xFFFF, 255))  # fmt: skip
    (fix,) = samples
    assert (fix.eph_m, fix.epv_m, fix.satellites) == (pytest.approx(1.2), 0.0, 0)
    samples, _ = one(mav.MAVLink_gps_raw_int_message(
        3_000_000, 3, 1, 1, 0, 80, 80, 0, 0, 9, 0, 0, 0, 0, 0, 36000))  # fmt: skip
    assert samples[1].heading_rad == 0.0


def test_gps_without_fix_velocity_or_position_gives_no_fix():
    assert one(mav.MAVLink_gps_raw_int_message(1, 1, 0, 0, 0, 0xFFFF, 0xFFFF, 0, 0, 0))[1] == [
        "gps_no_fix"]  # fmt: skip
    assert one(mav.MAVLink_gps_raw_int_message(1, 3, 0, 0, 0, 80, 80, 0, 0, 9))[1] == [
        "gps_null_island"]  # fmt: skip
    assert one(mav.MAVLink_gps_raw_int_message(1, 3, 1, 1, 0, 80, 80, 150, 0xFFFF, 9))[1] == [
        "gps_no_velocity"]  # fmt: skip


def test_untimed_messages_take_the_callers_time():
    rpm = mav.MAVLink_rpm_message(9000.0, -1.0)
    assert one(rpm) == ([], [])  # no time to date it by
    assert one(rpm, 7)[0] == [RpmSample(7, 9000.0)]
    assert one(mav.MAVLink_rpm_message(-1.0, 0.0), 7)[1] == ["rpm_unhealthy"]
    battery, _ = one(mav.MAVLink_sys_status_message(0, 0, 0, 0, 12_600, 250, 80, 0, 0, 0, 0, 0, 0),
                     7)  # fmt: skip
    assert battery == [BatterySample(7, 12.6, 2.5, pytest.approx(math.nan, nan_ok=True))]
    cells = [4100, 4100, 4100] + [0xFFFF] * 7
    status = mav.MAVLink_battery_status_message(0, 0, 0, 0x7FFF, cells, -1, 1200, -1, 50)
    (pack,), _ = one(status, 7)
    assert pack.voltage_v == pytest.approx(12.3) and math.isnan(pack.current_a)
    assert pack.consumed_mah == 1200.0
    esc = mav.MAVLink_esc_telemetry_1_to_4_message(
        [40, 0, 0, 0], [1480, 0, 0, 0], [1250, 0, 0, 0], [10, 0, 0, 0], [9000, 0, 0, 0],
        [3, 0, 0, 0])  # fmt: skip
    assert one(esc, 7)[0] == [EscTelemetry(7, 0, 9000.0, 14.8, 12.5, 40.0)]


def tlog_packets(path: Path) -> Iterator[RawPacket]:
    data = path.read_bytes()
    parser = Parser()
    i = 0
    while i + 10 <= len(data):
        start = i + 8  # after the big-endian microsecond stamp
        if data[start] == 0xFD:
            end = start + 12 + data[start + 1] + (13 if data[start + 2] & 1 else 0)
        else:  # MAVLink 1: counted by the parser, skipped
            end = start + 8 + data[start + 1]
        yield from parser.feed_raw(data[start:end])
        i = end


@pytest.mark.skipif(not LOG.exists(), reason=f"third-party log {LOG} not present")
def test_a_real_ardurover_log_decodes_to_physical_values():
    imus: dict[str, list[ImuSample]] = {"RAW_IMU": [], "SCALED_IMU2": []}
    mags: dict[str, list[float]] = {"RAW_IMU": [], "SCALED_IMU2": []}
    fixes: list[GpsFix] = []
    track: list[tuple[float, float]] = []  # the flight controller's own EKF position
    refused = 0
    for packet in tlog_packets(LOG):
        if packet.sysid != 1:
            continue  # the ground station's packets
        if packet.spec.name == "GLOBAL_POSITION_INT":
            p = packet.spec.unpack_args(packet.payload)
            track.append((p[1] * 1e-7, p[2] * 1e-7))
        decoded = decode(packet, 0)
        if decoded is None:
            continue
        refused += sum(i.kind not in ("gps_no_fix", "battery_absent") for i in decoded.issues)
        for s in decoded.samples:
            if isinstance(s, ImuSample):
                imus[decoded.message].append(s)
            elif isinstance(s, MagSample):
                mags[decoded.message].append(math.hypot(*s.field_gauss))
            elif isinstance(s, GpsFix):
                fixes.append(s)
    assert refused == 0
    for name, samples in imus.items():
        g = statistics.median(math.hypot(*s.accel_mps2) for s in samples)
        assert g == pytest.approx(9.81, rel=0.03), name
        assert statistics.median(s.accel_mps2[2] for s in samples) < -9.0  # z down
        assert 0.2 <= statistics.median(mags[name]) <= 0.7, name
    lats, lons = [t[0] for t in track], [t[1] for t in track]
    margin = 20e-5  # about 20 m: the EKF's track against the raw GPS
    assert len(fixes) > 3000
    for fix in fixes:
        assert min(lats) - margin <= fix.lat_deg <= max(lats) + margin
        assert min(lons) - margin <= fix.lon_deg <= max(lons) + margin
    # And the estimator takes them without a storm of rejections, once the fixes the receiver
    # itself calls poor (2D, or h_acc past the estimator's limit) are left out.
    config = EstimatorConfig()
    estimator = Estimator(config)
    good = [f for f in fixes if f.fix_type >= config.gps_min_fix_type
            and f.eph_m <= config.gps_max_eph_m]  # fmt: skip
    assert len(good) > 0.9 * len(fixes)
    feed = sorted([*imus["RAW_IMU"], *good], key=lambda s: s.time_usec)[:1500]  # ~190 s
    for s in feed:
        if isinstance(s, ImuSample):
            estimator.on_imu(s)
        else:
            estimator.on_gps(s)
    bad = estimator.counters["imu_bad"] + estimator.counters["gps_bad"]
    assert bad <= 0.01 * len(feed), dict(estimator.counters)
