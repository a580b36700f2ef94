"""The estimator the autopilot calls: samples in, NavState and health out.

Pure: time comes only from the samples' `time_usec`; nothing reads a clock.
Every sample is checked before it reaches the filter. Each `on_*` method
returns None when the sample was used normally, else one line for the log:
why it was refused (bad values, bad timing, an innovation outside its gate),
or what unusual thing was done with it (the filter jumped to it after too many
rejections in a row, or an IMU gap reset the prediction's time reference).

`nav_state()` and `health(now_usec)` are cached until the next sample (any
`on_*` call, used or refused): the autopilot asks for them more than once per
frame, and nothing else changes them. Their standard deviations come from the
covariance as of its last prediction, which the filter batches over up to
`ekf.COVARIANCE_BATCH_MAX` IMU samples (see `ekf`): they may miss the last
20 ms of process noise, while the state itself is always current.
"""

from __future__ import annotations

import math

from autopilot.estimation.attitude import TiltEstimator, wrap_angle
from autopilot.estimation.config import EstimatorConfig
from autopilot.estimation.ekf import BG, VE, VN, YAW, E, N, NavFilter
from autopilot.estimation.gating import Gate, nis_1d, nis_2d
from autopilot.estimation.health import (
    EKF_ATTITUDE,
    EKF_GPS_GLITCHING,
    EKF_POS_HORIZ_ABS,
    EKF_POS_HORIZ_REL,
    EKF_POS_VERT_ABS,
    EKF_PRED_POS_HORIZ_ABS,
    EKF_PRED_POS_HORIZ_REL,
    EKF_UNINITIALIZED,
    EKF_VELOCITY_HORIZ,
    EKF_VELOCITY_VERT,
    EstimatorHealth,
)
from autopilot.estimation.inputs import check_gps, check_heading, check_imu, check_mag
from autopilot.types import NavState
from drivers.geo import LocalFrame
from drivers.samples import GpsFix, HeadingSample, ImuSample, MagSample

COUNTER_NAMES = (
    "imu_ok",  # used for prediction (including the first and those after a gap)
    "imu_bad",  # bad values or timing: never reached the filter
    "imu_gaps",  # gaps over imu_max_gap_s: the prediction's time reference was reset
    "gps_ok",  # passed the input checks (then gated)
    "gps_bad",
    "gps_pos_gated",  # position rejected by its innovation gate
    "gps_vel_gated",
    "gps_pos_resets",  # position jumped to GPS after gps_reset_after rejections in a row
    "gps_vel_resets",
    "mag_ok",
    "mag_bad",
    "mag_gated",
    "mag_resets",
    "heading_ok",  # HeadingSample (GPS compass): passed the input checks (then gated)
    "heading_bad",
    "heading_gated",
    "heading_resets",
)

_GPS_ACCEL_HOLD_USEC = 500_000  # more than two missed 5 Hz fixes


def _age_s(now_usec: int, then_usec: int | None) -> float:
    return math.inf if then_usec is None else (now_usec - then_usec) * 1e-6


class Estimator:
    """GPS + IMU + magnetometer navigation for a surface boat (see `ekf` for the model)."""

    def __init__(self, config: EstimatorConfig, origin: LocalFrame | None = None) -> None:
        self.config = config
        self.origin = origin
        self.counters: dict[str, int] = dict.fromkeys(COUNTER_NAMES, 0)
        self.last_reason: str | None = None
        self._filter = NavFilter(
            accel_noise=config.accel_noise_mps2_rthz,
            gyro_noise=config.gyro_noise_radps_rthz,
            gyro_bias_rw=config.gyro_bias_rw_radps_rthz,
            accel_bias_rw=config.accel_bias_rw_mps2_rthz,
            init_gyro_bias_std=config.init_gyro_bias_std_radps,
            init_accel_bias_std=config.init_accel_bias_std_mps2,
        )
        self._tilt = TiltEstimator(config.tilt_time_constant_s)
        self._gps_pos_gate = Gate("GPS", config.gps_gate_chi2, config.gps_reset_after)
        self._gps_vel_gate = Gate("GPS velocity", config.gps_vel_gate_chi2, config.gps_reset_after)
        self._mag_gate = Gate("MAG", config.mag_gate_chi2, config.mag_reset_after)
        self._heading_gate = Gate(
            "HEADING", config.heading_gate_chi2, config.heading_reset_after
        )
        self._declination_rad = math.radians(config.mag_declination_deg)
        self._mag_var = math.radians(config.mag_heading_std_deg) ** 2
        self._gps_vel_var = config.gps_vel_std_mps**2
        self._imu_usec: int | None = None  # the prediction's time reference
        self._gps_usec: int | None = None  # last fix that passed the input checks
        self._gps_fused_usec: int | None = None  # last fix whose position went into the filter
        self._mag_usec: int | None = None
        self._heading_usec: int | None = None
        # Since when every innovation has passed its gate (None: a measurement has not
        # been fused yet since the start or the last rejection); arming waits on it.
        self._innovations_ok_usec: int | None = None
        self._yaw_rate = 0.0
        self._gps_vel: tuple[float, float] | None = None
        self._gps_fwd_accel = 0.0  # along the bow, from GPS velocity changes, low-passed
        self._gps_sway_accel = 0.0  # across the bow, less the turn's, likewise
        self.position_initialised = False
        self.heading_initialised = False
        self._yaw_std_max_rad = math.radians(config.yaw_std_max_deg)
        self._samples = 0  # on_* calls so far: the outputs' cache key
        self._nav: NavState | None = None
        self._nav_samples = -1
        self._health: EstimatorHealth | None = None
        self._health_samples = -1
        self._stds_cache = (0.0, 0.0, 0.0)
        self._stds_samples = -1

    # --- inputs ------------------------------------------------------------------------------

    def on_imu(self, s: ImuSample) -> str | None:
        self._samples += 1
        cfg = self.config
        reason = check_imu(s, cfg)
        previous = self._imu_usec
        if reason is None and previous is not None and s.time_usec <= previous:
            reason = f"IMU rejected: time {s.time_usec} not after {previous}"
        if reason is not None:
            return self._refuse("imu_bad", reason)
        self.counters["imu_ok"] += 1
        self._imu_usec = s.time_usec
        dt = 0.0 if previous is None else (s.time_usec - previous) * 1e-6
        x = self._filter.x
        if dt > cfg.imu_max_gap_s:
            # Integrating across a long gap would extrapolate one sample over it: keep the
            # state, let the covariance grow for the time that passed, and start afresh.
            self._filter.inflate(dt)
            self._yaw_rate = self._tilt.yaw_rate(s.gyro_radps) - x[BG]
            self.counters["imu_gaps"] += 1
            return self._note(
                f"IMU gap {dt:.3f} s > {self.config.imu_max_gap_s:g} s: prediction reference reset"
            )
        if self._gps_usec is None or s.time_usec - self._gps_usec > _GPS_ACCEL_HOLD_USEC:
            # No fresh GPS: fade the boat's last known acceleration rather than hold it.
            fade = 1.0 - dt / (cfg.gps_accel_time_constant_s + dt)
            self._gps_fwd_accel *= fade
            self._gps_sway_accel *= fade
        yaw = x[YAW]
        forward_speed = x[VN] * math.cos(yaw) + x[VE] * math.sin(yaw)
        tilt = self._tilt
        tilt.update(
            s.accel_mps2,
            s.gyro_radps,
            dt,
            self._gps_fwd_accel,
            forward_speed * self._yaw_rate + self._gps_sway_accel,
        )
        yaw_rate = tilt.yaw_rate(s.gyro_radps)
        if dt > 0.0:
            accel_fwd, accel_right = tilt.level(s.accel_mps2)
            self._filter.predict(accel_fwd, accel_right, yaw_rate, dt)
        self._yaw_rate = yaw_rate - x[BG]
        return None

    def on_gps(self, s: GpsFix) -> str | None:
        self._samples += 1
        reason = check_gps(s, self.config) or self._timing("GPS", s.time_usec, self._gps_usec)
        if reason is not None:
            return self._refuse("gps_bad", reason)
        self.counters["gps_ok"] += 1
        self._track_gps_acceleration(s)
        self._gps_usec = s.time_usec
        if self.origin is None:
            self.origin = LocalFrame(s.lat_deg, s.lon_deg, s.alt_m)
        north, east, _ = self.origin.to_ned(s.lat_deg, s.lon_deg)
        eph = s.eph_m if s.eph_m > 0.0 else self.config.gps_pos_std_default_m
        pos_var = max(eph, self.config.gps_pos_std_min_m) ** 2
        flt = self._filter
        if not self.position_initialised:
            flt.reset({N: north, E: east}, pos_var)
            flt.reset({VN: s.vel_north_mps, VE: s.vel_east_mps}, self._gps_vel_var)
            self.position_initialised = True
            self._gps_fused_usec = s.time_usec
            return None
        if self._imu_usec is not None:
            # The fix says where the boat was gps_delay_s before its time_usec: carry it to
            # the filter's time along the velocity.
            lag_s = (self._imu_usec - s.time_usec) * 1e-6 + self.config.gps_delay_s
            north += flt.x[VN] * lag_s
            east += flt.x[VE] * lag_s
        # Both gates look at the innovations before either is fused, as for measurements
        # taken together (the velocity gate no longer sees the position's update first);
        # what they pass goes into one update, the same as fusing one after the other.
        position_ok, position_note = self._gate_gps_position(north, east, pos_var, s.time_usec)
        velocity = (s.vel_north_mps, s.vel_east_mps)
        velocity_ok, velocity_note = self._gate_gps_velocity(*velocity)
        if position_ok and velocity_ok:
            self._innovation_passed(s.time_usec)
        else:
            self._innovations_ok_usec = None
        if position_ok and velocity_ok:
            flt.fuse_position_velocity((north, east), pos_var, velocity, self._gps_vel_var)
        elif position_ok:
            flt.fuse_position(north, east, pos_var)
        elif velocity_ok:
            flt.fuse_velocity(*velocity, self._gps_vel_var)
        if position_ok:
            self._gps_fused_usec = s.time_usec
        joined = "; ".join(n for n in (position_note, velocity_note) if n is not None)
        return joined or None

    def on_mag(self, s: MagSample) -> str | None:
        self._samples += 1
        reason = check_mag(s, self.config) or self._timing("MAG", s.time_usec, self._mag_usec)
        heading, horizontal = 0.0, 0.0
        if reason is None:
            heading, horizontal = self._tilt.mag_heading(
                s.field_gauss, self.config.mag_offset_gauss, self._declination_rad
            )
            if horizontal < self.config.mag_min_horizontal_gauss:
                reason = (
                    f"MAG rejected: horizontal field {horizontal:.3f} gauss"
                    f" < {self.config.mag_min_horizontal_gauss:g}"
                )
        if reason is not None:
            return self._refuse("mag_bad", reason)
        self.counters["mag_ok"] += 1
        self._mag_usec = s.time_usec
        return self._fuse_heading(
            "mag",
            self._mag_gate,
            heading,
            self._mag_var,
            s.time_usec,
            self.config.mag_reset_yaw_std_deg,
            "the magnetometer",
        )

    def on_heading(self, s: HeadingSample) -> str | None:
        """A true heading measured directly (a GPS compass): fused as the magnetometer's
        is, through its own innovation gate, with the sample's accuracy (floored)."""
        self._samples += 1
        cfg = self.config
        reason = check_heading(s, cfg) or self._timing("HEADING", s.time_usec, self._heading_usec)
        if reason is not None:
            return self._refuse("heading_bad", reason)
        self.counters["heading_ok"] += 1
        self._heading_usec = s.time_usec
        std = math.radians(cfg.heading_std_default_deg)
        if math.isfinite(s.accuracy_rad) and s.accuracy_rad > 0.0:
            std = s.accuracy_rad
        std = max(std, math.radians(cfg.heading_std_min_deg))
        return self._fuse_heading(
            "heading",
            self._heading_gate,
            wrap_angle(s.heading_rad),
            std * std,
            s.time_usec,
            math.degrees(std),
            "the GPS heading",
        )

    def _fuse_heading(
        self,
        sensor: str,
        gate: Gate,
        heading: float,
        var: float,
        time_usec: int,
        reset_std_deg: float,
        source: str,
    ) -> str | None:
        """Fuse a heading measurement through `gate`; the first one sets the heading, and
        `gate`'s lock-out resets it to the measurement (std `reset_std_deg`)."""
        flt = self._filter
        if not self.heading_initialised:
            flt.reset({YAW: heading}, var)
            self.heading_initialised = True
            return None
        y, s = flt.yaw_innovation(heading, var)
        rejected = gate.test(nis_1d(y, s))
        if rejected is None:
            flt.fuse_yaw(y, var)
            self._innovation_passed(time_usec)
            return None
        self.counters[f"{sensor}_gated"] += 1
        self._innovations_ok_usec = None
        if not gate.locked_out:
            return self._note(rejected)
        gate.clear()
        flt.reset({YAW: heading}, math.radians(reset_std_deg) ** 2)
        self.counters[f"{sensor}_resets"] += 1
        return self._note(
            f"{gate.name} heading reset to {source} after {gate.reset_after}"
            f" rejections (jump {math.degrees(y):.1f} deg)"
        )

    def _innovation_passed(self, time_usec: int) -> None:
        if self._innovations_ok_usec is None:
            self._innovations_ok_usec = time_usec

    def innovations_ok_s(self, now_usec: int) -> float:
        """How long every measurement fused has passed its innovation gate (0 before any,
        or since the last one rejected): arming waits for ARMING_INNOV_S of it."""
        since = self._innovations_ok_usec
        if since is None or not (self.position_initialised and self.heading_initialised):
            return 0.0
        return max(0.0, (now_usec - since) * 1e-6)

    # --- outputs -----------------------------------------------------------------------------

    @property
    def time_usec(self) -> int:
        """The filter's time: that of the last IMU sample used (0 before any)."""
        return self._imu_usec or 0

    def nav_state(self) -> NavState:
        if self._nav_samples == self._samples and self._nav is not None:
            return self._nav
        x = self._filter.x
        pos_std, _, yaw_std = self._stds()
        time_usec = self._imu_usec
        now = time_usec if time_usec is not None else (self._gps_usec or 0)
        position_healthy, heading_healthy = self._healthy(now, pos_std, yaw_std)
        nav = NavState(
            time_usec=time_usec or 0,
            north_m=x[N],
            east_m=x[E],
            vel_north_mps=x[VN],
            vel_east_mps=x[VE],
            yaw_rad=x[YAW],
            yaw_rate_radps=self._yaw_rate,
            gyro_bias_z_radps=x[BG],
            position_std_m=pos_std,
            yaw_std_rad=yaw_std,
            position_healthy=position_healthy,
            heading_healthy=heading_healthy,
        )
        self._nav, self._nav_samples = nav, self._samples
        return nav

    def position_geodetic(self) -> tuple[float, float] | None:
        """(lat_deg, lon_deg) of the estimate, or None before there is an origin."""
        if self.origin is None or not self.position_initialised:
            return None
        x = self._filter.x
        lat, lon, _ = self.origin.to_geodetic(float(x[N]), float(x[E]))
        return lat, lon

    def state_vector(self) -> tuple[float, ...]:
        """The whole filter state (see `ekf` for the layout), e.g. for logs and replay checks."""
        return tuple(self._filter.x)

    def health(self, now_usec: int) -> EstimatorHealth:
        cached = self._health
        if (
            cached is not None
            and self._health_samples == self._samples
            and cached.time_usec == now_usec
        ):
            return cached
        cfg = self.config
        pos_std, vel_std, yaw_std = self._stds()
        gps_age = _age_s(now_usec, self._gps_usec)
        gps_healthy = gps_age <= cfg.gps_timeout_s
        position_healthy, heading_healthy = self._healthy(now_usec, pos_std, yaw_std)
        velocity_healthy = (
            self.position_initialised and gps_healthy and vel_std <= cfg.position_std_max_m
        )
        predicted_ok = self.position_initialised and pos_std <= cfg.position_std_max_m
        flags = 0
        if heading_healthy:
            flags |= EKF_ATTITUDE
        if velocity_healthy:
            flags |= EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT  # a boat's vertical is the sea's
        if position_healthy:
            flags |= EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS | EKF_POS_VERT_ABS
        if predicted_ok:
            flags |= EKF_PRED_POS_HORIZ_REL | EKF_PRED_POS_HORIZ_ABS
        if not (self.position_initialised or self.heading_initialised):
            flags |= EKF_UNINITIALIZED
        if self._gps_pos_gate.consecutive_rejections > 0:
            flags |= EKF_GPS_GLITCHING
        imu_age, mag_age = _age_s(now_usec, self._imu_usec), _age_s(now_usec, self._mag_usec)
        health = EstimatorHealth(
            time_usec=now_usec,
            heading_initialised=self.heading_initialised,
            position_initialised=self.position_initialised,
            heading_healthy=heading_healthy,
            velocity_healthy=velocity_healthy,
            position_healthy=position_healthy,
            imu_healthy=imu_age <= cfg.imu_timeout_s,
            gps_healthy=gps_healthy,
            mag_healthy=mag_age <= cfg.mag_timeout_s,
            position_std_m=pos_std,
            velocity_std_mps=vel_std,
            yaw_std_rad=yaw_std,
            imu_age_s=imu_age,
            gps_age_s=gps_age,
            mag_age_s=mag_age,
            velocity_variance=self._gps_vel_gate.test_ratio,
            pos_horiz_variance=self._gps_pos_gate.test_ratio,
            compass_variance=self._mag_gate.test_ratio,
            flags=flags,
            last_reason=self.last_reason,
        )
        self._health, self._health_samples = health, self._samples
        return health

    # --- internals ---------------------------------------------------------------------------

    def _gate_gps_position(
        self, north: float, east: float, var: float, time_usec: int
    ) -> tuple[bool, str | None]:
        """Whether to fuse the fix's position, and what to say; a lock-out resets to it."""
        flt = self._filter
        yn, ye, s00, s01, s11 = flt.position_innovation(north, east, var)
        rejected = self._gps_pos_gate.test(nis_2d(yn, ye, s00, s01, s11))
        if rejected is None:
            return True, None
        self.counters["gps_pos_gated"] += 1
        if not self._gps_pos_gate.locked_out:
            return False, self._note(rejected)
        self._gps_pos_gate.clear()
        flt.reset({N: north, E: east}, max(var, self.config.gps_reset_pos_std_m**2))
        self._gps_fused_usec = time_usec
        self.counters["gps_pos_resets"] += 1
        return False, self._note(
            f"GPS position reset to the fix after {self.config.gps_reset_after}"
            f" rejections (jump {math.hypot(yn, ye):.1f} m)"
        )

    def _gate_gps_velocity(self, vn: float, ve: float) -> tuple[bool, str | None]:
        """Whether to fuse the fix's velocity, and what to say; a lock-out resets to it."""
        flt = self._filter
        yn, ye, s00, s01, s11 = flt.velocity_innovation(vn, ve, self._gps_vel_var)
        rejected = self._gps_vel_gate.test(nis_2d(yn, ye, s00, s01, s11))
        if rejected is None:
            return True, None
        self.counters["gps_vel_gated"] += 1
        if not self._gps_vel_gate.locked_out:
            return False, self._note(rejected)
        self._gps_vel_gate.clear()
        flt.reset({VN: vn, VE: ve}, max(self._gps_vel_var, self.config.gps_reset_vel_std_mps**2))
        self.counters["gps_vel_resets"] += 1
        return False, self._note(
            f"GPS velocity reset to the fix after {self.config.gps_reset_after}"
            f" rejections (jump {math.hypot(yn, ye):.2f} m/s)"
        )

    def _track_gps_acceleration(self, s: GpsFix) -> None:
        """Low-pass the boat's forward acceleration from GPS velocity, for the tilt estimator.

        It must come from GPS: the accelerometer alone cannot tell speeding up from
        the bow rising, and the filter's own velocity is integrated from the tilt.
        """
        previous, previous_usec = self._gps_vel, self._gps_usec
        self._gps_vel = (s.vel_north_mps, s.vel_east_mps)
        if previous is None or previous_usec is None:
            return
        dt = (s.time_usec - previous_usec) * 1e-6
        if dt > self.config.gps_timeout_s:
            self._gps_fwd_accel = self._gps_sway_accel = 0.0
            return
        x = self._filter.x
        yaw = x[YAW]
        c, sn = math.cos(yaw), math.sin(yaw)
        an = (s.vel_north_mps - previous[0]) / dt
        ae = (s.vel_east_mps - previous[1]) / dt
        forward = an * c + ae * sn
        # Across the bow the turn's pull (speed times yaw rate) is taken at the IMU rate;
        # what the GPS adds is the rest, the hull pushed sideways (a current taking hold).
        turning = (x[VN] * c + x[VE] * sn) * self._yaw_rate
        sway = -an * sn + ae * c - turning
        alpha = dt / (self.config.gps_accel_time_constant_s + dt)
        self._gps_fwd_accel += alpha * (forward - self._gps_fwd_accel)
        self._gps_sway_accel += alpha * (sway - self._gps_sway_accel)

    def _timing(self, sensor: str, time_usec: int, last_usec: int | None) -> str | None:
        if last_usec is not None and time_usec <= last_usec:
            return f"{sensor} rejected: time {time_usec} not after {last_usec}"
        if self._imu_usec is not None:
            skew_s = (time_usec - self._imu_usec) * 1e-6
            if abs(skew_s) > self.config.sensor_max_skew_s:
                side = "behind" if skew_s < 0 else "ahead of"
                return f"{sensor} rejected: {abs(skew_s):.3f} s {side} the IMU"
        return None

    def _stds(self) -> tuple[float, float, float]:
        """(position, velocity, yaw) standard deviations, computed once per sample."""
        if self._stds_samples != self._samples:
            self._stds_cache = self._filter.stds()
            self._stds_samples = self._samples
        return self._stds_cache

    def _healthy(self, now_usec: int, pos_std: float, yaw_std: float) -> tuple[bool, bool]:
        """(position healthy, heading healthy) at `now_usec`.

        Position: initialised, position_std small enough, GPS fused within
        dead_reckoning_max_s (dead reckoning carries it through an outage) and the
        IMU fresh (without it nothing propagates, so the std would not grow);
        heading: initialised, yaw_std small enough, and the magnetometer (or a GPS
        compass) fresh.
        """
        cfg = self.config
        fused, mag = self._gps_fused_usec, self._mag_usec
        if self._heading_usec is not None and (mag is None or self._heading_usec > mag):
            mag = self._heading_usec  # a GPS compass keeps the heading fresh as well
        position = (
            self.position_initialised
            and pos_std <= cfg.position_std_max_m
            and fused is not None
            and (now_usec - fused) * 1e-6 <= cfg.dead_reckoning_max_s
            and _age_s(now_usec, self._imu_usec) <= cfg.imu_timeout_s
        )
        heading = (
            self.heading_initialised
            and yaw_std <= self._yaw_std_max_rad
            and mag is not None
            and (now_usec - mag) * 1e-6 <= cfg.mag_timeout_s
        )
        return position, heading

    def _refuse(self, counter: str, reason: str) -> str:
        self.counters[counter] += 1
        return self._note(reason)

    def _note(self, reason: str) -> str:
        self.last_reason = reason
        return reason
