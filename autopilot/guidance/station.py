"""Station keeping: rest inside LOIT_RADIUS, come back the cheapest way when outside.

A jet boat holding a point by thrust alone runs its motor all the time and
works its reversing bucket on every metre of GPS noise; ArduPilot's boats
instead drift with the motor off while inside LOIT_RADIUS and drive back only
once outside. That is the behaviour here, as three states:

- REST: inside the radius. Motor idle, nozzle centred, bucket up. While the
  boat rests, where it is comes from its velocity estimate, not its position
  estimate: the GPS's slowly wandering bias moves the estimated position of a
  boat lying still, never its velocity (the position wins again when the two
  disagree by more than the bias explains).
- RETURN: outside the radius. Towards the point at LOIT_KP times the distance
  (at most LOIT_SPEED_MAX), bow or stern first as LOIT_TYPE says (ArduPilot's
  encoding: 0 whichever end is cheaper, 1 always bow first, 2 always stern
  first). Cheaper means: astern only for a point near dead astern
  (`ASTERN_CONE_RAD`, every astern return costs two bucket reversals), else bow
  first. The boat turns before it goes, on the heading the way had when the
  turn began, so it does not chase a bearing that the drift keeps moving; a jet
  turns on a circle of about WP_TURN_RADIUS whatever its speed, so a boat that
  runs at a point it does not face circles it. A turn the push will not let the
  boat make (`TURN_GIVE_UP_S`) gives the other end its go.
- HOLD: after a rest that the water or the wind cut short (LOIT_REST_MIN_S),
  hold the point with thrust: on the heading and the end the boat came back
  with, which face the push, never changing the bucket. If the push beats the
  hold too (it leaves the circle as soon), the boat goes back to resting, and
  after LOIT_HOLD_S of holding it tries resting again in case the push is gone.

Pushed out, the boat comes back to the far side of the circle, half the radius
beyond the point from where it left, so the push has the whole circle to carry
it across again. A return ends close to where it aims, or once the aim is
abeam or behind within the radius (chasing it then would turn the boat in a
circle). With LOIT_KP near the hull's coasting rate (its low-speed drag over
its mass, about 0.1/s) the speed wanted at each distance is one the boat
coasts to the point from: it arrives with the motor already idle.

Under way (returning, holding), where the boat is comes from `_steady_position`:
the estimated position with the GPS's bias averaged out, the velocity integrated
and pulled towards the estimate over STEADY_TC_S. The bias wanders by a metre
over a minute; a keeper that follows the estimate follows it, and the true
position with it (in loiter_current.toml, seeds 22 and 31-33, the true RMS
distance falls from 1.5-2.1 m to 1.0-1.9 m; the largest falls in three of the four
and rises from 4.5 to 5.6 m in one).

Astern with no speed wanted is a setpoint of -0.0 m/s: the loops keep the
bucket down for it (`autopilot.control.loops`), so a return that pauses to
turn does not flick the bucket up and down.
"""

from __future__ import annotations

import math
from enum import Enum

from autopilot.control.pid import wrap_pi
from autopilot.params import Params
from autopilot.types import NavState, Setpoint

IDLE = Setpoint(speed_mps=0.0, yaw_rad=None, idle=True)
LOIT_TYPE_EITHER, LOIT_TYPE_BOW, LOIT_TYPE_STERN = 0, 1, 2
# A return goes astern only for a point this close to dead astern: each costs two bucket
# reversals, and a turn from rest of up to 180 - 50 degrees stays within a few metres.
ASTERN_CONE_RAD = math.radians(30.0)
SWITCH_MARGIN_RAD = math.radians(30.0)  # past the beam before the end facing the point changes
FACING_RAD = math.radians(30.0)  # a return goes once it faces its way this closely
# A return whose turn to its way has not taken a third of the error off in this long (the
# push holds its bow) tries the other end.
TURN_GIVE_UP_S = 6.0
TURN_RETARGET_RAD = math.radians(45.0)  # the way moved this far while turning: turn for it
ARRIVE_FRACTION = 0.5
ARRIVE_ASTERN_FRACTION = 0.2  # of LOIT_RADIUS: a return ends this close to its aim
FAR_SIDE_FRACTION = 0.5  # of LOIT_RADIUS: pushed out, the return aims this far beyond the point
# A rest that the boat left slower than this, or slower than SUSTAINED times the speed it
# began at, ended by the GPS's wander or the boat's own way (the arrival from a mission, a
# coasting return), not by a push.
PUSHED_EXIT_SPEED_MPS = 0.12
SUSTAINED = 0.7
DRIFT_FILTER_S = 5.0
STILL_MPS = 0.03  # resting, a (low-passed) velocity below this is noise, not a drift
REST_TRUST_M = 1.5  # resting, the position estimated this far beyond the radius wins
HOLD_LOOK_M = 5.0  # in HOLD, an error across the bow is steered out over this distance
AXIS_OFFSET_MAX_RAD = math.radians(35.0)
AXIS_SWITCH_M = 1.0  # returning along the line, the aim this far behind changes the end
AXIS_CRAB_GAIN = 0.1  # 1/s: the crab's integral rate per radian of across error
# The GPS's bias has a correlation time of about a minute: averaged over two, it shrinks
# (300 s did no better: the velocity's own errors then add up).
STEADY_TC_S = 120.0
# The averaged position and the estimate part by the bias's excursion from its average, a
# metre or two; further apart, the estimate has been corrected (a fix back after an
# outage, a filter reset) and is taken at once rather than followed for minutes.
STEADY_TRUST_M = 5.0


class StationState(Enum):
    REST = "rest"
    RETURN = "return"
    HOLD = "hold"


class StationKeeper:
    def __init__(self, north_m: float, east_m: float) -> None:
        self.north_m = north_m
        self.east_m = east_m
        self.state = StationState.RETURN
        self.astern = False  # the present return (or hold) goes stern first
        self.aim_ne = (north_m, east_m)  # where the present return goes
        self._since_usec: int | None = None  # when the present state began
        self._last_usec: int | None = None
        self._yaw_sp: float | None = None  # the heading a return steers, or a hold holds
        self._turning_since: int | None = None  # when the return began turning to its way
        self._turn_from = 0.0  # the heading error that turn began with
        self._here: tuple[float, float] | None = None  # where the boat is, to station keeping
        self._rest_entry_speed = 0.0
        self._drift_v = (0.0, 0.0)  # resting, the velocity low-passed over DRIFT_FILTER_S
        self._pushed = False  # the last rest was cut short by the push
        self._hold_failed = False  # the last hold did not keep the boat in either
        self._exit_ne = (0.0, 0.0)  # where the last pushed rest left the circle, from the point
        self._rest_end_yaw = 0.0  # the heading the last pushed rest ended on
        self._crab_rad = 0.0  # the integral of the across error in the axis modes
        self._crab_usec: int | None = None
        self._steady: tuple[float, float] | None = None  # `_steady_position`

    def distance_m(self, nav: NavState) -> float:
        return math.hypot(self.north_m - nav.north_m, self.east_m - nav.east_m)

    def update(
        self,
        nav: NavState,
        params: Params,
        time_usec: int,
        gps_velocity: tuple[float, float] | None = None,
    ) -> Setpoint:
        """One tick; `gps_velocity` is the last fix's (north, east) if fresh: resting, it
        says whether the boat drifts better than the estimate's velocity does."""
        radius = params["LOIT_RADIUS"]
        rest_min_s = params["LOIT_REST_MIN_S"]
        dt = 0.0 if self._last_usec is None else max(0.0, (time_usec - self._last_usec) * 1e-6)
        self._last_usec = time_usec
        here = self._track(nav, radius, dt, gps_velocity)
        distance = math.hypot(self.north_m - here[0], self.east_m - here[1])
        if self._since_usec is None:
            self._since_usec = time_usec
            if distance <= radius:
                self._rest(nav, time_usec)
        elapsed_s = (time_usec - self._since_usec) * 1e-6
        state = self.state
        if state is StationState.REST:
            # Out when the dead-reckoned position says so and the boat is seen to drift, or
            # the estimated position agrees: a still boat's dead reckoning gathers noise, a
            # drifting one's runs ahead of the estimated position, which lags and wanders.
            drifting = math.hypot(*self._drift_v) >= STILL_MPS
            if distance > radius and (drifting or self.distance_m(nav) > radius):
                self._left_rest(nav, here, elapsed_s, rest_min_s)
                self._begin_return(nav, params, time_usec)
        elif state is StationState.HOLD:
            if distance > radius:
                self._hold_failed = elapsed_s < rest_min_s
                self._begin_return(nav, params, time_usec)
            elif elapsed_s > params["LOIT_HOLD_S"]:
                self._rest(nav, time_usec)
        elif self._arrived(nav, distance, radius):
            if self._pushed and not self._hold_failed:
                self._yaw_sp = nav.yaw_rad
                self._crab_rad = 0.0
                self._enter(StationState.HOLD, time_usec)
            else:
                self._rest(nav, time_usec)
        if self.state is StationState.REST:
            return IDLE
        if self.state is StationState.HOLD:
            return self._hold(nav, params, time_usec)
        return self._return(nav, params, time_usec)

    # --- transitions -----------------------------------------------------------------------

    def _enter(self, state: StationState, time_usec: int) -> None:
        self.state = state
        self._since_usec = time_usec

    def _rest(self, nav: NavState, time_usec: int) -> None:
        self._here = (nav.north_m, nav.east_m)
        self._drift_v = (nav.vel_north_mps, nav.vel_east_mps)
        self._rest_entry_speed = math.hypot(nav.vel_north_mps, nav.vel_east_mps)
        self._enter(StationState.REST, time_usec)

    def _track(
        self,
        nav: NavState,
        radius: float,
        dt: float,
        gps_velocity: tuple[float, float] | None,
    ) -> tuple[float, float]:
        """Where the boat is: resting, as its velocity says; else as its position says.

        The GPS's bias wanders by a metre in a minute: a boat lying still would
        chase it round the circle. Its velocity has no such wander (and one below
        `STILL_MPS` is the estimate's noise), so a resting boat is where it began
        to rest plus what its velocity carried it (the GPS's own velocity when fresh: the
        estimate's follows the position's bias a little); the position wins again when it
        says the boat is `REST_TRUST_M` beyond the radius, more than the bias explains.
        """
        estimated = self._steady_position(nav, dt, gps_velocity)
        if self._here is None or self.state is not StationState.REST:
            self._here = estimated
            return estimated
        # The velocity estimate of a still boat wanders by some 5 cm/s, following the GPS
        # position's bias; the GPS's own velocity does not, and low-passed its noise is left
        # well under STILL_MPS while a drift's steady velocity passes. What is integrated is
        # the velocity itself (its noise averages out), the low-passed one would lag.
        vn, ve = gps_velocity if gps_velocity is not None else (nav.vel_north_mps, nav.vel_east_mps)
        a = dt / (DRIFT_FILTER_S + dt)
        self._drift_v = (
            self._drift_v[0] + a * (vn - self._drift_v[0]),
            self._drift_v[1] + a * (ve - self._drift_v[1]),
        )
        if math.hypot(*self._drift_v) >= STILL_MPS:  # drifting: where the velocity takes it
            self._here = (self._here[0] + vn * dt, self._here[1] + ve * dt)
        if self.distance_m(nav) > radius + REST_TRUST_M:
            self._here = estimated
        return self._here

    def _steady_position(
        self, nav: NavState, dt: float, gps_velocity: tuple[float, float] | None
    ) -> tuple[float, float]:
        """The estimated position with the GPS's wandering bias averaged out: the velocity
        integrated, pulled towards the estimate over STEADY_TC_S (taken as it is when
        STEADY_TRUST_M away)."""
        if self._steady is None or (
            math.hypot(nav.north_m - self._steady[0], nav.east_m - self._steady[1])
            > STEADY_TRUST_M
        ):
            self._steady = (nav.north_m, nav.east_m)
            return self._steady
        vn, ve = gps_velocity if gps_velocity is not None else (nav.vel_north_mps, nav.vel_east_mps)
        pull = dt / (STEADY_TC_S + dt)
        sn, se = self._steady
        self._steady = (
            sn + vn * dt + pull * (nav.north_m - sn - vn * dt),
            se + ve * dt + pull * (nav.east_m - se - ve * dt),
        )
        return self._steady

    def _left_rest(
        self, nav: NavState, here: tuple[float, float], rest_s: float, rest_min_s: float
    ) -> None:
        """The boat left the circle resting: was it pushed out, or did it coast out?

        Pushed, when the rest began nearly still or the boat left about as fast as it
        came in (coasting on its own way, it leaves slower than it came) and soon.
        """
        entry = self._rest_entry_speed
        exit_speed = math.hypot(nav.vel_north_mps, nav.vel_east_mps)
        pushed = exit_speed >= PUSHED_EXIT_SPEED_MPS and exit_speed >= SUSTAINED * entry
        self._pushed = pushed and rest_s < rest_min_s
        if not self._pushed:
            self._hold_failed = False
        self._exit_ne = (here[0] - self.north_m, here[1] - self.east_m)
        self._rest_end_yaw = nav.yaw_rad

    def _begin_return(self, nav: NavState, params: Params, time_usec: int) -> None:
        radius = params["LOIT_RADIUS"]
        self._here = (nav.north_m, nav.east_m)  # under way, the estimated position steers
        en, ee = self._exit_ne
        out = math.hypot(en, ee)
        if self._pushed and out > 0.0:
            far = FAR_SIDE_FRACTION * radius / out
            self.aim_ne = (self.north_m - en * far, self.east_m - ee * far)
        else:
            self.aim_ne = (self.north_m, self.east_m)
        loit_type = int(params["LOIT_TYPE"])
        assert self._here is not None
        dn, de = self.aim_ne[0] - self._here[0], self.aim_ne[1] - self._here[1]
        self._crab_rad = 0.0
        if loit_type == LOIT_TYPE_EITHER:
            off_bow = abs(wrap_pi(math.atan2(de, dn) - nav.yaw_rad))
            self.astern = off_bow > math.pi - ASTERN_CONE_RAD
        else:
            self.astern = loit_type == LOIT_TYPE_STERN
        self._yaw_sp = None
        self._turning_since = None
        self._enter(StationState.RETURN, time_usec)

    def _arrived(self, nav: NavState, distance: float, radius: float) -> bool:
        assert self._here is not None
        dn, de = self.aim_ne[0] - self._here[0], self.aim_ne[1] - self._here[1]
        # Backing up, the boat goes on to the aim itself: stopped short, it would have the
        # point astern again when it next drifts out, and back up again (two reversals).
        arrive = ARRIVE_ASTERN_FRACTION if self.astern else ARRIVE_FRACTION
        if math.hypot(dn, de) <= arrive * radius:
            return True
        ahead = dn * math.cos(nav.yaw_rad) + de * math.sin(nav.yaw_rad)
        if self.astern:
            ahead = -ahead
        # Passed it: the aim is abeam or behind.
        return distance <= radius and ahead <= 0.0

    # --- setpoints -------------------------------------------------------------------------

    def _return(self, nav: NavState, params: Params, time_usec: int) -> Setpoint:
        assert self._here is not None
        dn, de = self.aim_ne[0] - self._here[0], self.aim_ne[1] - self._here[1]
        distance = math.hypot(dn, de)
        bearing = math.atan2(de, dn)
        if int(params["LOIT_TYPE"]) == LOIT_TYPE_EITHER:
            facing = wrap_pi(bearing - nav.yaw_rad - (math.pi if self.astern else 0.0))
            stuck = (
                self._turning_since is not None
                and (time_usec - self._turning_since) * 1e-6 > TURN_GIVE_UP_S
                and abs(wrap_pi((self._yaw_sp or 0.0) - nav.yaw_rad)) > 0.7 * self._turn_from
            )
            if abs(facing) > 0.5 * math.pi + SWITCH_MARGIN_RAD or stuck:
                # The aim has gone well past the beam, or the push will not let this end
                # turn to it: the other end goes first.
                self.astern = not self.astern
                self._yaw_sp = None
                self._turning_since = None
        way = wrap_pi(bearing + math.pi) if self.astern else bearing
        if self._yaw_sp is None or abs(wrap_pi(way - self._yaw_sp)) > TURN_RETARGET_RAD:
            self._yaw_sp = way
        elif abs(wrap_pi(self._yaw_sp - nav.yaw_rad)) < FACING_RAD:
            self._yaw_sp = way  # facing it: follow the bearing
        error = wrap_pi(self._yaw_sp - nav.yaw_rad)
        if abs(error) < FACING_RAD:
            self._turning_since = None
        elif self._turning_since is None:
            self._turning_since = time_usec
            self._turn_from = abs(error)
        speed = min(params["LOIT_SPEED_MAX"], params["LOIT_KP"] * distance)
        speed = speed * math.cos(error) if abs(error) < FACING_RAD else 0.0
        return Setpoint(speed_mps=-speed if self.astern else speed, yaw_rad=self._yaw_sp)

    def _hold(self, nav: NavState, params: Params, time_usec: int) -> Setpoint:
        """Thrust against the push, on the line held, towards the point.

        The end stays the one the boat came back with: short of the point the boat
        holds its ground with the thrust it has, past it the push brings it back.
        """
        return self._along_axis(nav, (self.north_m, self.east_m), params, time_usec)

    def _along_axis(
        self, nav: NavState, target: tuple[float, float], params: Params, time_usec: int
    ) -> Setpoint:
        """Towards `target` along the line `_yaw_sp`, on the end `astern`, crabbing across.

        The error across the way of travel turns the heading off the line, a
        proportional part over `HOLD_LOOK_M` and an integral one that finds the crab
        the push across needs, together at most `AXIS_OFFSET_MAX_RAD`: in wind a jet
        keeps its heading only near the wind's line (bow or stern to it), and far
        across it the boat would lose steering.
        """
        assert self._yaw_sp is not None
        dt = 0.0 if self._crab_usec is None else max(0.0, (time_usec - self._crab_usec) * 1e-6)
        self._crab_usec = time_usec
        assert self._here is not None
        dn, de = target[0] - self._here[0], target[1] - self._here[1]
        travel = wrap_pi(self._yaw_sp + (math.pi if self.astern else 0.0))
        cos_t, sin_t = math.cos(travel), math.sin(travel)
        toward = dn * cos_t + de * sin_t
        if self.state is StationState.RETURN and toward < -AXIS_SWITCH_M:
            # Behind along the line by more than the hysteresis: the other end goes first.
            self.astern = not self.astern
            travel = wrap_pi(travel + math.pi)
            cos_t, sin_t = -cos_t, -sin_t
            toward = -toward
            self._crab_rad = 0.0
        across = -dn * sin_t + de * cos_t  # the target to the right of the way > 0
        steer = math.atan2(across, HOLD_LOOK_M)
        limit = AXIS_OFFSET_MAX_RAD
        self._crab_rad = max(-limit, min(limit, self._crab_rad + AXIS_CRAB_GAIN * steer * dt))
        offset = max(-limit, min(limit, steer + self._crab_rad))
        speed = max(0.0, min(params["LOIT_SPEED_MAX"], params["LOIT_KP"] * toward))
        yaw_sp = wrap_pi(self._yaw_sp + offset)
        return Setpoint(speed_mps=-speed if self.astern else speed, yaw_rad=yaw_sp)
