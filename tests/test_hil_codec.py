"""HIL samples through bytes and back: encode -> datagram -> parse -> decode."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st

from drivers import hil
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample, RpmSample, TruthState

times = st.integers(min_value=0, max_value=2**63 - 1)
f32 = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, width=32)
vec = st.tuples(f32, f32, f32)
angles = st.floats(min_value=-3.1, max_value=3.1)


def _one(datagram: bytes) -> hil.RawPacket:
    parser = Parser()
    (raw,) = parser.feed_raw(datagram)
    assert parser.stats.bad == {}
    return raw


@settings(max_examples=200, derandomize=True)
@given(times, vec, vec, st.one_of(st.none(), vec))
def test_sensor_round_trip_sets_field_bits_and_mag_only_when_given(t, accel, gyro, field):
    enc = Encoder(1, 1)
    mag = None if field is None else MagSample(t, field)
    raw = _one(hil.encode_sensor(enc, ImuSample(t, accel, gyro), mag))
    bits = raw.spec.payload.unpack(raw.payload)[14]
    assert bits == (0x1FF if mag else 0x3F)
    out = hil.decode_sensor(raw)
    assert out.imu == ImuSample(t, accel, gyro)  # float32 values survive exactly
    assert out.mag == mag
    assert out.issues == ()


gps_fixes = st.builds(
    GpsFix,
    time_usec=times,
    lat_deg=st.floats(-89.0, 89.0),
    lon_deg=st.floats(-179.9, 179.9),
    alt_m=st.floats(-100.0, 1000.0),
    vel_north_mps=st.floats(-50.0, 50.0),
    vel_east_mps=st.floats(-50.0, 50.0),
    vel_down_mps=st.floats(-5.0, 5.0),
    eph_m=st.floats(0.0, 100.0),
    epv_m=st.floats(0.0, 100.0),
    fix_type=st.integers(0, 6),
    satellites=st.integers(0, 40),
)


@settings(max_examples=200, derandomize=True)
@given(gps_fixes)
def test_gps_round_trip_within_wire_resolution(fix):
    out = hil.decode_gps(_one(hil.encode_gps(Encoder(1, 1), fix)))
    assert out.time_usec == fix.time_usec
    assert abs(out.lat_deg - fix.lat_deg) <= 0.6e-7 and abs(out.lon_deg - fix.lon_deg) <= 0.6e-7
    assert abs(out.alt_m - fix.alt_m) <= 0.0006
    for a, b in ((out.vel_north_mps, fix.vel_north_mps), (out.vel_east_mps, fix.vel_east_mps),
                 (out.vel_down_mps, fix.vel_down_mps), (out.eph_m, fix.eph_m),
                 (out.epv_m, fix.epv_m)):  # fmt: skip
        assert abs(a - b) <= 0.006
    assert (out.fix_type, out.satellites) == (fix.fix_type, fix.satellites)


def test_gps_course_and_ground_speed_on_the_wire():
    fix = GpsFix(1, 1.0, 2.0, 0.0, 0.0, -2.0, 0.0, 1.0, 2.0, 3, 9)  # due west at 2 m/s
    raw = _one(hil.encode_gps(Encoder(1, 1), fix))
    values = dict(
        zip(
            raw.spec.msg_class.ordered_fieldnames, raw.spec.payload.unpack(raw.payload), strict=True
        )
    )
    assert values["vel"] == 200 and values["cog"] == 27000


@settings(derandomize=True)
@given(times, st.floats(0.0, 20000.0, width=32))
def test_rpm_is_dated_by_the_sensor_before_it(t, rpm):
    enc = Encoder(1, 1)
    imu = ImuSample(t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    frame = hil.decode_frame(
        Parser().feed_raw(hil.encode_sensor(enc, imu) + hil.encode_rpm(enc, RpmSample(t, rpm)))
    )
    assert frame.rpm == [RpmSample(t, rpm)]
    assert frame.last_sensor_usec == t


@settings(max_examples=200, derandomize=True)
@given(
    st.builds(
        TruthState,
        time_usec=times,
        lat_deg=st.floats(-89.0, 89.0),
        lon_deg=st.floats(-179.9, 179.9),
        alt_m=st.floats(-10.0, 10.0),
        roll_rad=st.floats(-1.0, 1.0),
        pitch_rad=st.floats(-1.0, 1.0),
        yaw_rad=angles,
        roll_rate_radps=st.floats(-5.0, 5.0, width=32),
        pitch_rate_radps=st.floats(-5.0, 5.0, width=32),
        yaw_rate_radps=st.floats(-5.0, 5.0, width=32),
        vel_north_mps=st.floats(-20.0, 20.0),
        vel_east_mps=st.floats(-20.0, 20.0),
        vel_down_mps=st.floats(-2.0, 2.0),
    )
)
def test_truth_round_trip_through_the_quaternion(truth):
    out = hil.decode_truth(_one(hil.encode_truth(Encoder(1, 1), truth)))
    for a, b in ((out.roll_rad, truth.roll_rad), (out.pitch_rad, truth.pitch_rad)):
        assert abs(a - b) < 1e-5
    assert abs(math.remainder(out.yaw_rad - truth.yaw_rad, math.tau)) < 1e-5
    assert -math.pi < out.yaw_rad <= math.pi
    assert out.yaw_rate_radps == truth.yaw_rate_radps
    assert abs(out.lat_deg - truth.lat_deg) <= 0.6e-7
    assert abs(out.vel_east_mps - truth.vel_east_mps) <= 0.006


@settings(max_examples=200, derandomize=True)
@given(times, st.floats(0.0, 1.0, width=32), st.floats(-1.0, 1.0, width=32),
       st.floats(0.0, 1.0, width=32))  # fmt: skip
def test_actuators_in_range_round_trip_without_issues(t, throttle, nozzle, bucket):
    cmd = ActuatorCommand(t, throttle, nozzle, bucket)
    out = hil.decode_actuators(_one(hil.encode_actuators(Encoder(255, 190), cmd, mode=129)))
    assert out.command == cmd and out.issues == () and out.mode == 129
    assert out.flags == hil.LOCKSTEP_FLAG


def test_actuators_out_of_range_are_clamped_and_nonfinite_keep_the_previous_value():
    previous = ActuatorCommand(0, 0.25, 0.5, 0.0)
    raw = _one(hil.encode_actuators(Encoder(1, 1), ActuatorCommand(9, 1.5, math.nan, -0.2)))
    out = hil.decode_actuators(raw, previous)
    assert out.command == ActuatorCommand(9, 1.0, 0.5, 0.0)
    assert [i.kind for i in out.issues] == ["throttle_range", "nozzle_nonfinite", "bucket_range"]
    assert "1.5" in out.issues[0].text


def test_nonzero_unused_channels_are_reported_and_ignored():
    spec = hil.HIL_ACTUATOR_CONTROLS
    values = [7, 0, 0.5, 0.0, 0.0] + [0.0] * 13 + [0]
    values[2 + 5] = 0.75  # controls[5]
    raw = _one(Encoder(1, 1).pack(spec, values))
    out = hil.decode_actuators(raw)
    assert out.command == ActuatorCommand(7, 0.5, 0.0, 0.0)
    assert [i.kind for i in out.issues] == ["unused_channel"]
    assert "controls[5]=0.75" in out.issues[0].text


def test_sensor_with_nonfinite_values_is_rejected_with_a_reason():
    enc = Encoder(1, 1)
    bad = ImuSample(5, (math.nan, 0.0, -9.8), (0.0, 0.0, 0.0))
    out = hil.decode_sensor(_one(hil.encode_sensor(enc, bad, MagSample(5, (math.inf, 0.0, 0.0)))))
    assert out.imu is None and out.mag is None
    assert [i.kind for i in out.issues] == ["imu_nonfinite", "mag_nonfinite"]


def test_decode_frame_without_truth_skips_the_ground_truth_only():
    enc = Encoder(1, 1)
    t = 1_000_000
    imu = ImuSample(t, (0.5, 0.25, 9.75), (0.0, 0.125, -0.5))  # exact in float32
    truth = TruthState(t, 47.0, 8.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.1, 1.0, 0.0, 0.0)
    packets = Parser().feed_raw(hil.encode_sensor(enc, imu) + hil.encode_truth(enc, truth))
    full = hil.decode_frame(packets)
    blind = hil.decode_frame(packets, truth=False)
    assert len(full.truth) == 1 and full.truth[0].time_usec == t
    assert blind.truth == [] and blind.other == []
    assert blind.imu == full.imu == [imu] and blind.last_sensor_usec == t
