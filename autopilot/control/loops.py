"""The two loops of the paper's Fig. 2 on the digital PIDs, and what a waterjet needs.

Speed loop (Fig. 2a): speed setpoint - speed along the bow -> PID -> throttle,
plus a linear feed-forward (CRUISE_THROTTLE at CRUISE_SPEED: thrust grows with
rpm^2 and hull drag with speed^2, so speed is about proportional to rpm, and
rpm to throttle). With RPM_LOOP_ENABLE and an rpm measurement the same output
becomes an RPM setpoint for an inner PI (the appendix's PI speed regulation).

Heading loop (Fig. 2b): wrapped heading error -> PID -> nozzle fraction,
limited to NOZZLE_MAX and slewed at NOZZLE_SLEW.

Waterjet facts handled here: no thrust, no steering, so the throttle never
falls below STEER_MIN_THR while the heading error exceeds STEER_ERR_DEG; and
with the bucket down (astern) the nozzle's yaw moment reverses, so the nozzle
command is flipped and heading control keeps its sign of effect.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.pid import ErrorHook, PositionalPID, VelocityPID, make_pid, wrap_pi
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.samples import ActuatorCommand

AnyPID = PositionalPID | VelocityPID

_SPEED_PARAMS = frozenset({"SPD_KP", "SPD_KI", "SPD_KD", "SPD_FORM"})
_HEADING_PARAMS = frozenset({"HDG_KP", "HDG_KI", "HDG_KD", "HDG_FORM"})
_RPM_PARAMS = frozenset({"RPM_KP", "RPM_KI"})
# A large heading error that the boat is not turning out of (the wind or the current holds
# its bow) raises the steering throttle: STEER_MIN_THR up to STEER_BOOST_MAX times, ramped
# over STEER_BOOST_RAMP_S while the yaw rate towards the setpoint stays below
# STEER_TURNING_RADPS, and back down as fast once it turns.
STEER_BOOST_MAX = 2.0
STEER_BOOST_RAMP_S = 2.0
STEER_TURNING_RADPS = math.radians(10.0)


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class LoopTerms:
    """One loop's last step, as PID_TUNING reports it (desired, achieved, FF, P, I, D)."""

    desired: float
    achieved: float
    ff: float
    p: float
    i: float
    d: float
    output: float


_IDLE_TERMS = LoopTerms(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def speed_along_bow(nav: NavState) -> float:
    """The velocity's component along the bow: negative when moving astern."""
    return nav.vel_north_mps * math.cos(nav.yaw_rad) + nav.vel_east_mps * math.sin(nav.yaw_rad)


def _replace_form(
    old: AnyPID,
    form: int,
    gains: tuple[float, float, float],
    ts: float,
    last: tuple[float, float] | None,
    hook: ErrorHook | None = None,
) -> AnyPID:
    """A PID of `form` that starts where `old` left off (bumpless form switch).

    `last` is the (setpoint, measurement) of the last update, so the new PID's
    memories hold the present error and its first step has no P or D kick.
    """
    lo, hi = old.output_limits
    new = make_pid(
        form,
        *gains,
        ts,
        output_limits=(None if math.isinf(lo) else lo, None if math.isinf(hi) else hi),
        error_hook=hook,
    )
    if last is None:
        new.reset(output=old.output)
    else:
        new.reset(output=old.output, setpoint=last[0], measurement=last[1])
    return new


def _start(
    pid: AnyPID, base: float, setpoint: float, measurement: float, hook: ErrorHook | None
) -> None:
    """Start `pid` from `base` as its integral part, with the present error's P already in.

    The incremental forms carry P inside m[n-1]; starting with m[n-1] = base and
    e[n-1] = e would hide the proportional response to an error that existed
    before the start, so it is added here. Velocity form: P acts on measurement
    changes only, so there is nothing to add.
    """
    if isinstance(pid, PositionalPID):
        error = setpoint - measurement if hook is None else hook(setpoint - measurement)
        base += pid.gains[0] * error
    pid.reset(output=base, setpoint=setpoint, measurement=measurement)


class Controllers:
    """Speed, heading and RPM loops; `update` is one control tick.

    Reads its gains from `params` and follows their changes live: gains and
    the period through `set_gains` (bumpless), a form change by handing the
    last output to a PID of the other form. Call `reset(from_command)` when an
    automatic mode takes over from MANUAL so the first output equals it.
    """

    def __init__(self, params: Params) -> None:
        self._params = params
        ts = params["CTRL_TS"]
        self._speed = make_pid(
            int(params["SPD_FORM"]),
            *self._gains("SPD"),
            ts,
            output_limits=(-1.0, 1.0),
            error_hook=self._speed_error,
        )
        nozzle_max = params["NOZZLE_MAX"]
        self._heading = make_pid(
            int(params["HDG_FORM"]),
            *self._gains("HDG"),
            ts,
            output_limits=(-nozzle_max, nozzle_max),
            error_hook=self._heading_error,
        )
        self._rpm = make_pid(
            1, params["RPM_KP"], params["RPM_KI"], 0.0, ts, output_limits=(-1.0, 1.0)
        )
        self._nozzle = 0.0
        self._yaw_ref = 0.0  # the rate-limited heading setpoint the PID follows
        self._last_time_usec: int | None = None
        self._pending: ActuatorCommand | None = None
        self._active = False  # False after idle/reset: the next tick starts the PIDs bumplessly
        self._astern = False
        self._heading_active = False
        self._rpm_active = False
        self._steer_boost = 0.0  # STEER_MIN_THR's raise for a turn that will not come, 0..1
        self._speed_last: tuple[float, float] | None = None
        self._heading_last: tuple[float, float] | None = None
        self.speed_terms = _IDLE_TERMS
        self.heading_terms = _IDLE_TERMS
        self.rpm_terms = _IDLE_TERMS
        params.observe(self.on_param)

    def close(self) -> None:
        """Stop following the parameters (the vehicle is rebooting and drops these loops)."""
        self._params.unobserve(self.on_param)

    # --- parameters ----------------------------------------------------------------------

    def _gains(self, prefix: str) -> tuple[float, float, float]:
        p = self._params
        return p[f"{prefix}_KP"], p[f"{prefix}_KI"], p[f"{prefix}_KD"]

    def on_param(self, name: str, value: float) -> None:
        """The params hook: apply a changed gain, form, period or limit at once."""
        p = self._params
        ts = p["CTRL_TS"]
        if name in _SPEED_PARAMS:
            self._speed = self._retuned(self._speed, "SPD", ts, self._speed_last, self._speed_error)
        elif name in _HEADING_PARAMS:
            self._heading = self._retuned(
                self._heading, "HDG", ts, self._heading_last, self._heading_error
            )
        elif name in _RPM_PARAMS:
            self._rpm.set_gains(p["RPM_KP"], p["RPM_KI"], 0.0)
        elif name == "CTRL_TS":
            for pid in (self._speed, self._heading, self._rpm):
                kp, ki, kd = pid.gains
                pid.set_gains(kp, ki, kd, ts)
        elif name == "NOZZLE_MAX":
            self._heading.set_output_limits(-value, value)

    def _retuned(
        self,
        pid: AnyPID,
        prefix: str,
        ts: float,
        last: tuple[float, float] | None,
        hook: ErrorHook | None,
    ) -> AnyPID:
        """The loop after a change of its gains or form: the same PID retuned bumplessly,
        or one of the other form that takes over from its last output."""
        form = int(self._params[f"{prefix}_FORM"])
        if form != self._form(pid):
            return _replace_form(pid, form, self._gains(prefix), ts, last, hook)
        pid.set_gains(*self._gains(prefix))
        return pid

    # Heading error wraps to (-pi, pi]: from 179 to -179 degrees is 2 degrees, not 358.
    _heading_error = staticmethod(wrap_pi)
    _speed_error = None

    @staticmethod
    def _form(pid: AnyPID) -> int:
        return 1 if isinstance(pid, VelocityPID) else 0

    @property
    def speed_pid(self) -> AnyPID:
        return self._speed

    @property
    def heading_pid(self) -> AnyPID:
        return self._heading

    # --- the tick --------------------------------------------------------------------------

    def reset(self, from_command: ActuatorCommand | None = None) -> None:
        """Start again; with `from_command`, the next output continues from it (bumpless)."""
        self._pending = from_command
        self._active = False
        self._heading_active = False
        self._rpm_active = False
        if from_command is not None:
            self._nozzle = from_command.nozzle
            self._astern = from_command.bucket >= 0.5

    def feed_forward(self, speed_mps: float) -> float:
        p = self._params
        cruise_throttle = p["CRUISE_THROTTLE"] * 0.01  # percent, as ArduPilot Rover's
        return min(1.0, cruise_throttle * abs(speed_mps) / p["CRUISE_SPEED"])

    def idle(self, time_usec: int) -> ActuatorCommand:
        """Motor off, nozzle centred, bucket up; the loops restart from zero afterwards."""
        self._last_time_usec = time_usec
        self._nozzle = 0.0
        self._astern = False
        self._steer_boost = 0.0
        self.reset(None)
        self.speed_terms = self.heading_terms = self.rpm_terms = _IDLE_TERMS
        return ActuatorCommand(time_usec, 0.0, 0.0, 0.0)

    def update(
        self, nav: NavState, setpoint: Setpoint, rpm: float | None, time_usec: int
    ) -> ActuatorCommand:
        if setpoint.idle:
            return self.idle(time_usec)
        p = self._params
        dt = p["CTRL_TS"]
        if self._last_time_usec is not None and time_usec > self._last_time_usec:
            dt = (time_usec - self._last_time_usec) * 1e-6
        self._last_time_usec = time_usec

        # Negative is astern, and so is -0.0: astern with no speed wanted (a loiter
        # turning before it backs up) keeps the bucket down rather than flicking it up.
        astern = math.copysign(1.0, setpoint.speed_mps) < 0.0
        # Speed in the direction of travel wanted, so the same loop drives ahead and astern.
        speed_sp = abs(setpoint.speed_mps)
        measured = -speed_along_bow(nav) if astern else speed_along_bow(nav)
        ff = self.feed_forward(speed_sp)
        # The PID's range is what is left of the motor's 0..1 after the feed-forward, so
        # its integral cannot wind up against either end.
        self._speed.set_output_limits(-ff, 1.0 - ff)
        if not self._active and self._pending is not None:
            # Bumpless from MANUAL: the first output is the stick's throttle.
            self._speed.reset(
                output=self._pending.throttle - ff, setpoint=speed_sp, measurement=measured
            )
        elif not self._active:
            _start(self._speed, 0.0, speed_sp, measured, self._speed_error)
        elif astern != self._astern:
            self._speed.reset(output=self._speed.output, setpoint=speed_sp, measurement=measured)
        self._active = True
        demand = min(1.0, max(0.0, ff + self._speed.update(speed_sp, measured)))
        self._speed_last = (speed_sp, measured)
        self.speed_terms = LoopTerms(
            speed_sp,
            measured,
            ff,
            self._speed.p_term,
            self._speed.i_term,
            self._speed.d_term,
            demand,
        )
        throttle = self._throttle_from_demand(demand, rpm)

        nozzle_wanted = 0.0
        if setpoint.yaw_rad is None:
            self._heading_active = False
            self._heading_last = None
            self.heading_terms = _IDLE_TERMS
        else:
            heading_error = wrap_pi(setpoint.yaw_rad - nav.yaw_rad)
            steer_err = math.radians(p["STEER_ERR_DEG"])
            if abs(heading_error) > steer_err:
                # A jet's turning moment is its thrust: no thrust, no turn.
                turning = math.copysign(nav.yaw_rate_radps, heading_error) > STEER_TURNING_RADPS
                step = dt * (STEER_BOOST_MAX - 1.0) / STEER_BOOST_RAMP_S
                if self._heading_active:  # from the second tick of a turn on
                    self._steer_boost += -step if turning else step
                self._steer_boost = min(STEER_BOOST_MAX - 1.0, max(0.0, self._steer_boost))
                throttle = max(throttle, p["STEER_MIN_THR"] * (1.0 + self._steer_boost))
            else:
                self._steer_boost = 0.0
            # The loop's output is the yaw effect wanted; the nozzle is its sign-flipped
            # image astern, so a bucket change carries the same effect over.
            yaw = nav.yaw_rad
            if not self._heading_active:
                self._yaw_ref = yaw
            # The PID sees a ramp toward the setpoint, not its steps: a step's D kick is
            # clipped by the output limit while its undoing next tick is not, and the
            # incremental forms would then swing to the opposite limit.
            ramp = math.radians(p["HDG_SP_SLEW"]) * dt
            self._yaw_ref = wrap_pi(
                self._yaw_ref + max(-ramp, min(ramp, wrap_pi(setpoint.yaw_rad - self._yaw_ref)))
            )
            yaw_sp = self._yaw_ref
            if not self._heading_active and self._pending is not None:
                start = -self._nozzle if self._astern else self._nozzle
                self._heading.reset(output=start, setpoint=yaw_sp, measurement=yaw)
            elif not self._heading_active:
                _start(self._heading, 0.0, yaw_sp, yaw, self._heading_error)
            elif astern != self._astern:
                self._heading.reset(output=self._heading.output, setpoint=yaw_sp, measurement=yaw)
            self._heading_active = True
            effect = self._heading.update(yaw_sp, yaw)
            self._heading_last = (yaw_sp, yaw)
            nozzle_wanted = -effect if astern else effect
            self.heading_terms = LoopTerms(
                yaw_sp,
                yaw,
                0.0,
                self._heading.p_term,
                self._heading.i_term,
                self._heading.d_term,
                effect,
            )
        self._astern = astern
        step = p["NOZZLE_SLEW"] * dt
        self._nozzle += min(step, max(-step, nozzle_wanted - self._nozzle))
        self._pending = None
        return ActuatorCommand(time_usec, throttle, self._nozzle, 1.0 if astern else 0.0)

    def _throttle_from_demand(self, demand: float, rpm: float | None) -> float:
        """The motor command: `demand` itself, or through the RPM PI when enabled and measured."""
        p = self._params
        if not (p["RPM_LOOP_ENABLE"] and rpm is not None and math.isfinite(rpm)):
            self._rpm_active = False
            self.rpm_terms = _IDLE_TERMS
            return demand
        rpm_max = p["RPM_MAX"]
        rpm_sp_frac = demand
        rpm_frac = rpm / rpm_max
        # The demand is the open-loop throttle for that rpm; the PI trims what load changes.
        self._rpm.set_output_limits(-demand, 1.0 - demand)
        if not self._rpm_active:
            _start(self._rpm, 0.0, rpm_sp_frac, rpm_frac, None)
            self._rpm_active = True
        trim = self._rpm.update(rpm_sp_frac, rpm_frac)
        throttle = min(1.0, max(0.0, demand + trim))
        self.rpm_terms = LoopTerms(
            rpm_sp_frac * rpm_max,
            rpm,
            demand,
            self._rpm.p_term,
            self._rpm.i_term,
            self._rpm.d_term,
            throttle,
        )
        return throttle
