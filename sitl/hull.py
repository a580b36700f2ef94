"""3-DOF (surge, sway, yaw) maneuvering model of the hull, after Fossen.

    M nu_r' + C_RB(nu_r) nu_r + C_A(nu_r) nu_r + D(nu_r) nu_r = tau
    eta' = R(psi) nu,   nu = nu_r + nu_c

with the origin at the centre of gravity, M = M_RB + M_A diagonal, nu_r the velocity
through the water and nu_c the (irrotational, slowly varying) current in the body
frame. With C_RB written independent of linear velocity (Fossen 2011, property 8.1)
the rigid-body terms are the same in nu and nu_r, so integrating the ground-relative
body velocity nu only needs nu_c' = -S(r) nu_c added back. D holds linear and
quadratic damping on each axis and a lateral lift at the stern (jet intakes, keel
strip) that makes the hull directionally stable against the Munk moment.

`BoatModel.step` is the pure transition: state, command, dt and the environment's
forces in, the next state out. The RK4 step (`rk4_step`) and the loop the world
runs a frame of steps in (`integrate_steps`, with the wind's drag on the topsides
worked out at each step from the boat's velocity) are compiled with numba: as
Python a step costs some 4 us, compiled 0.15 us, and one call a frame pays numba's
conversion of the arguments (about 0.4 us) once a frame rather than once a step.
`NUMBA_DISABLE_JIT=1` runs the same source as plain Python.

Everything compiled lives in this file, the servo slew and the wind drag included:
numba's on-disk cache (`cache=True`, in `__pycache__`) is keyed on the source of
the compiled function's own file only, so a compiled function called from another
module would go on running from the cache after that module changed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from math import cos, pi, sin, tanh

import numba
import numpy as np
import numpy.typing as npt

from drivers.samples import ActuatorCommand
from sitl.config import BoatConfig
from sitl.waterjet import FRICTION_SMOOTHING_RADPS, RPM_PER_RADPS, JetConstants, jet_forces

FloatArray = npt.NDArray[np.float64]

# The truth a physics step carries over, in `integrate_steps`'s state vector and at the
# head of each of its output rows.
STATE_FIELDS = ("north_m", "east_m", "yaw_rad", "u_mps", "v_mps", "r_radps", "u_dot_mps2",
                "v_dot_mps2", "motor_radps", "motor_current_a", "nozzle_rad", "bucket",
                "thrust_n")
# After the state, each output row holds what the sensors and the truth read of the heading.
ROW_FIELDS = (*STATE_FIELDS, "cos_yaw", "sin_yaw", "vel_north_mps", "vel_east_mps")


@dataclass(slots=True)  # a value, not frozen for speed, as drivers/samples.py explains
class BoatState:
    """Full truth at one instant. Velocities are over ground in body FRD axes."""

    time_usec: int
    north_m: float
    east_m: float
    yaw_rad: float  # wrapped to (-pi, pi]
    u_mps: float  # surge
    v_mps: float  # sway
    r_radps: float  # yaw rate
    u_dot_mps2: float  # mean d(u)/dt over the last step
    v_dot_mps2: float
    motor_radps: float  # shaft speed of each jet
    motor_current_a: float  # current of each motor
    nozzle_rad: float  # actual nozzle angle (after the servo)
    bucket: float  # actual bucket position (after the servo), 0 up .. 1 down
    thrust_n: float  # total jet thrust along the jet axis

    @property
    def rpm(self) -> float:
        return self.motor_radps * RPM_PER_RADPS

    @property
    def vel_north_mps(self) -> float:
        return math.cos(self.yaw_rad) * self.u_mps - math.sin(self.yaw_rad) * self.v_mps

    @property
    def vel_east_mps(self) -> float:
        return math.sin(self.yaw_rad) * self.u_mps + math.cos(self.yaw_rad) * self.v_mps


def initial_state(time_usec: int = 0, yaw_rad: float = 0.0) -> BoatState:
    return BoatState(time_usec, 0.0, 0.0, wrap_pi(yaw_rad), 0.0, 0.0, 0.0, 0.0, 0.0,
                     0.0, 0.0, 0.0, 0.0, 0.0)


@numba.njit(cache=True)
def wrap_pi(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    # numba has no math.fmod. The float % is fmod with the divisor added to a negative
    # remainder, as the test below would add it, so the result is the same float.
    wrapped = (angle + pi) % (2.0 * pi)
    if wrapped <= 0.0:
        wrapped += 2.0 * pi
    return wrapped - pi


@numba.njit(cache=True)
def slew(current: float, target: float, max_step: float) -> float:
    """`target`, or as far towards it as `max_step` goes (a rate-limited servo)."""
    delta = target - current
    if delta > max_step:
        return current + max_step
    if delta < -max_step:
        return current - max_step
    return target


@dataclass(frozen=True, slots=True)
class Forcing:
    """The environment over one step: current over ground (NED) and body forces."""

    current_north_mps: float = 0.0
    current_east_mps: float = 0.0
    force_x_n: float = 0.0
    force_y_n: float = 0.0
    moment_z_nm: float = 0.0


CALM = Forcing()

# (d_north, d_east, yaw unwrapped, u, v, r, mean u', mean v', omega, current, nozzle,
#  bucket, thrust) at the end of one step.
StepResult = tuple[float, float, float, float, float, float, float, float, float, float,
                   float, float, float]
Integrator = Callable[[float, float, float, float, float, float, float, float, float, float,
                       float, float, float, float, float, float, float], StepResult]
# integrate_steps and BoatModel.integrate_steps_dynamic.
StepsIntegrator = Callable[[FloatArray, FloatArray, FloatArray, int, FloatArray, float, float,
                            float, float, FloatArray], None]


@numba.njit(cache=True, inline="always")
def stage_derivative(
    constants: FloatArray, psi: float, u: float, v: float, r: float, w: float, jx: float,
    jv: float, jr: float, cn: float, ce: float, drive: float, fx_m: float, fy_m: float,
    n_m: float,
) -> tuple[float, float, float, float, float, float]:
    """(north', east', u', v', r', omega') at one RK4 stage of `rk4_step`.

    jx, jv and jr turn thrust into surge, sway and yaw acceleration at the stage's
    nozzle and bucket; drive is the motor's duty term; fx_m, fy_m and n_m are the
    external forces as accelerations. Inlined when compiled (a plain call made the
    frame 30 % dearer); run as Python (NUMBA_DISABLE_JIT) the call is a third of the
    step, which only debugging pays.
    """
    (_rho_n, _rev_eff, cq, inv_a, _jet_u, _jet_v, _jet_r, _batt_v, _ke, _inv_r, _m_drive,
     m_lin, m_coul, m_load, inv_smooth, _inv_mu, _inv_mv, _inv_mr, mv_u, mu_v, du, duu, dv,
     dvv, dr_l, drr, munk, lift_v, lift_x, lift_r, _max_angle, _nozzle_slew,
     _bucket_slew) = constants
    c = cos(psi)
    sn = sin(psi)
    uc = c * cn + sn * ce
    vc = c * ce - sn * cn
    ur = u - uc
    vr = v - vc
    q = cq * w
    if ur > 0.0:
        thrust = q * (q * inv_a - ur)
        aur = ur
    else:
        thrust = q * q * inv_a
        aur = -ur
    lift = lift_v * aur * (vr + lift_x * r)
    u_dot = thrust * jx + r * (mv_u * vr + vc) - (du + duu * aur) * ur + fx_m
    v_dot = (thrust * jv - r * (mu_v * ur + uc) - (dv + dvv * (vr if vr > 0.0 else -vr)) * vr
             + lift + fy_m)
    r_dot = (thrust * jr - munk * ur * vr - (dr_l + drr * (r if r > 0.0 else -r)) * r
             + lift_r * lift + n_m)
    w_dot = (drive - m_lin * w - m_coul * tanh(w * inv_smooth)
             - m_load * w * (w if w > 0.0 else -w))
    return c * u - sn * v, sn * u + c * v, u_dot, v_dot, r_dot, w_dot


@numba.njit(cache=True)
def rk4_step(
    constants: FloatArray, psi: float, u: float, v: float, r: float, w: float, nozzle0: float,
    bucket0: float, throttle: float, nozzle_cmd: float, bucket_cmd: float, cn: float,
    ce: float, fx_e: float, fy_e: float, n_e: float, dt: float,
) -> StepResult:
    """One RK4 step, the motor current quasi-steady (dt >> L/R); `BoatModel.integrate`.

    `constants` is `BoatModel.constants`. Returns (d_north, d_east, yaw unwrapped, u, v,
    r, mean u', mean v', omega, current, nozzle, bucket, thrust) at the end of the step.
    The servos move at their slew rate inside the step: each RK4 stage sees the nozzle
    and bucket where they are at that stage's time (start, middle, end), so a larger step
    does not make the helm act early. Current and external forces are held over the step.
    """
    (rho_n, rev_eff, cq, inv_a, jet_u, jet_v, jet_r, batt_v, ke, inv_r, m_drive, _m_lin,
     _m_coul, _m_load, _inv_smooth, inv_mu, inv_mv, inv_mr, _mv_u, _mu_v, _du, _duu, _dv,
     _dvv, _dr_l, _drr, _munk, _lift_v, _lift_x, _lift_r, max_angle, nozzle_slew,
     bucket_slew) = constants
    h = 0.5 * dt
    nozzle_to, bucket_to = nozzle_cmd * max_angle, bucket_cmd
    # Jet coefficients per stage: thrust times jx is the surge acceleration, times jv
    # the sway acceleration and times jr the yaw acceleration.
    if nozzle_to == nozzle0 and bucket_to == bucket0:
        nozzle = nozzle0
        bucket = bucket0
        k = (1.0 - bucket) - bucket * rev_eff
        jx1 = jx2 = jx4 = jet_u * k * cos(nozzle)
        jv1 = jv2 = jv4 = jet_v * k * sin(nozzle)
        jr1 = jr2 = jr4 = jet_r * jv1
    else:
        k = (1.0 - bucket0) - bucket0 * rev_eff
        jx1, jv1 = jet_u * k * cos(nozzle0), jet_v * k * sin(nozzle0)
        n_mid = slew(nozzle0, nozzle_to, nozzle_slew * h)
        b_mid = slew(bucket0, bucket_to, bucket_slew * h)
        k = (1.0 - b_mid) - b_mid * rev_eff
        jx2, jv2 = jet_u * k * cos(n_mid), jet_v * k * sin(n_mid)
        nozzle = slew(nozzle0, nozzle_to, nozzle_slew * dt)
        bucket = slew(bucket0, bucket_to, bucket_slew * dt)
        k = (1.0 - bucket) - bucket * rev_eff
        jx4, jv4 = jet_u * k * cos(nozzle), jet_v * k * sin(nozzle)
        jr1, jr2, jr4 = jet_r * jv1, jet_r * jv2, jet_r * jv4
    drive = m_drive * throttle
    fx_m, fy_m, n_m = fx_e * inv_mu, fy_e * inv_mv, n_e * inv_mr

    n1, e1, u1, v1, r1, w1 = stage_derivative(constants, psi, u, v, r, w, jx1, jv1, jr1,
                                              cn, ce, drive, fx_m, fy_m, n_m)
    ra = r + h * r1  # yaw rate at stage 2
    n2, e2, u2, v2, r2, w2 = stage_derivative(constants, psi + h * r, u + h * u1, v + h * v1,
                                              ra, w + h * w1, jx2, jv2, jr2, cn, ce, drive,
                                              fx_m, fy_m, n_m)
    rb = r + h * r2
    n3, e3, u3, v3, r3, w3 = stage_derivative(constants, psi + h * ra, u + h * u2, v + h * v2,
                                              rb, w + h * w2, jx2, jv2, jr2, cn, ce, drive,
                                              fx_m, fy_m, n_m)
    rc = r + dt * r3
    n4, e4, u4, v4, r4, w4 = stage_derivative(constants, psi + dt * rb, u + dt * u3,
                                              v + dt * v3, rc, w + dt * w3, jx4, jv4, jr4,
                                              cn, ce, drive, fx_m, fy_m, n_m)
    sixth = dt / 6.0
    du_step = sixth * (u1 + 2.0 * (u2 + u3) + u4)
    dv_step = sixth * (v1 + 2.0 * (v2 + v3) + v4)
    # psi' = r, so the heading increment is the RK4 average of the stage yaw rates.
    psi_new = psi + sixth * (r + 2.0 * (ra + rb) + rc)
    u_new = u + du_step
    w_new = w + sixth * (w1 + 2.0 * (w2 + w3) + w4)
    ur_new = u_new - (cos(psi_new) * cn + sin(psi_new) * ce) if cn or ce else u_new
    q_new = cq * w_new
    inv_dt = 1.0 / dt
    return (
        sixth * (n1 + 2.0 * (n2 + n3) + n4),
        sixth * (e1 + 2.0 * (e2 + e3) + e4),
        psi_new,
        u_new,
        v + dv_step,
        r + sixth * (r1 + 2.0 * (r2 + r3) + r4),
        du_step * inv_dt,
        dv_step * inv_dt,
        w_new,
        (throttle * batt_v - ke * w_new) * inv_r,
        nozzle,
        bucket,
        rho_n * q_new * (q_new * inv_a - (ur_new if ur_new > 0.0 else 0.0)),
    )


@numba.njit(cache=True)
def wind_forces(
    wind: FloatArray, cos_yaw: float, sin_yaw: float, u_mps: float, v_mps: float
) -> tuple[float, float, float]:
    """Drag of the apparent wind on the topsides: (force x, force y, moment z) in body axes.

    `wind` is `Environment.wind`: (wind north, wind east, kx, ky, side force's lever
    arm); the drag is k * apparent * |apparent| on each axis. It lives here, not in
    sitl.environment, because `integrate_steps` needs it at every step (see the module
    docstring on the cache).
    """
    wind_n, wind_e, kx, ky, cp_x = wind
    # Apparent wind in body axes: the wind rotated into the body minus the boat's velocity.
    ax = cos_yaw * wind_n + sin_yaw * wind_e - u_mps
    ay = cos_yaw * wind_e - sin_yaw * wind_n - v_mps
    fx = kx * ax * (ax if ax > 0.0 else -ax)
    fy = ky * ay * (ay if ay > 0.0 else -ay)
    return fx, fy, cp_x * fy


@numba.njit(cache=True)
def integrate_steps(
    constants: FloatArray, wind: FloatArray, forcing: FloatArray, row: int, x: FloatArray,
    throttle: float, nozzle_cmd: float, bucket_cmd: float, dt: float, out: FloatArray,
) -> None:
    """Step the state `x` (STATE_FIELDS) once per row of `out`, in place, under one command.

    Step j is forced by `forcing[row + j]` (`Environment.forcing_table`: current north,
    current east, force x, force y, moment z, the wind's drag not included) plus the
    wind's drag at the state the step starts from, all held over the step. `out[j]`
    gets the state after step j, yaw wrapped, then the rest of ROW_FIELDS.
    """
    north, east, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust = x
    c = cos(psi)
    s = sin(psi)
    for j in range(out.shape[0]):
        cn, ce, fx, fy, mz = forcing[row + j]
        wind_x, wind_y, wind_z = wind_forces(wind, c, s, u, v)
        (dn, de, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust) = rk4_step(
            constants, psi, u, v, r, w, nozzle, bucket, throttle, nozzle_cmd, bucket_cmd,
            cn, ce, wind_x + fx, wind_y + fy, wind_z + mz, dt)
        north += dn
        east += de
        if psi > pi or psi <= -pi:
            psi = wrap_pi(psi)
        c = cos(psi)
        s = sin(psi)
        out[j, :] = (north, east, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust, c, s,
                     c * u - s * v, s * u + c * v)
    x[:] = out[-1, :x.shape[0]]


class BoatModel:
    """Constants of hull and jets, precomputed once; `step` and the integrators are pure."""

    def __init__(self, config: BoatConfig) -> None:
        h = config.hull
        self.step_usec = config.physics_step_usec  # the step the simulator runs this hull at
        self.jets = JetConstants.of(config)
        self.m = h.mass_kg
        self.x_udot = -h.added_mass_surge_kg
        self.y_vdot = -h.added_mass_sway_kg
        self.mu = h.mass_kg + h.added_mass_surge_kg
        self.mv = h.mass_kg + h.added_mass_sway_kg
        self.inv_mu = 1.0 / self.mu
        self.inv_mv = 1.0 / self.mv
        self.inv_mr = 1.0 / (h.yaw_inertia_kgm2 + h.added_inertia_yaw_kgm2)
        self.munk = self.x_udot - self.y_vdot  # coefficient of u_r v_r in C_A's yaw row
        self.du, self.duu = h.surge_damping_lin_nspm, h.surge_damping_quad_ns2pm2
        self.dv, self.dvv = h.sway_damping_lin_nspm, h.sway_damping_quad_ns2pm2
        self.dr, self.drr = h.yaw_damping_lin_nms, h.yaw_damping_quad_nms2
        self.lift, self.lift_x = h.stern_lift_ns2pm2, h.stern_lift_x_m
        jc = self.jets
        self.electrical_tau_s = jc.inductance / jc.resistance
        # Everything `rk4_step` reads, in one array: numba converts one array argument
        # faster than thirty floats. The motor's quasi-steady shaft equation is folded
        # into four coefficients: omega' = drive * duty - lin * omega - coul * tanh
        # - load * omega |omega|.
        inv_r, inv_j = 1.0 / jc.resistance, jc.inv_inertia
        # The hull's masses and inertia are folded into the coefficients, so the
        # derivatives come out as accelerations without a division per equation.
        inv_mu, inv_mv, inv_mr = self.inv_mu, self.inv_mv, self.inv_mr
        rho_n = jc.count * jc.rho
        self.constants: FloatArray = np.array((
            rho_n, jc.reverse_efficiency, jc.flow_per_rad, jc.inv_area,
            rho_n * inv_mu, -rho_n * inv_mv, jc.x_m * self.mv * inv_mr,
            jc.battery_v, jc.back_emf, inv_r,
            jc.torque_k * inv_r * jc.battery_v * inv_j,
            (jc.torque_k * jc.back_emf * inv_r + jc.viscous) * inv_j,
            jc.coulomb * inv_j, jc.load_k * inv_j, 1.0 / FRICTION_SMOOTHING_RADPS,
            inv_mu, inv_mv, inv_mr, self.mv * inv_mu, self.mu * inv_mv,
            self.du * inv_mu, self.duu * inv_mu, self.dv * inv_mv, self.dvv * inv_mv,
            self.dr * inv_mr, self.drr * inv_mr, self.munk * inv_mr,
            -self.lift * inv_mv, self.lift_x, self.lift_x * self.mv * inv_mr,
            jc.max_angle_rad, jc.nozzle_slew_radps, jc.bucket_slew_per_s,
        ), dtype=np.float64)
        self._supply = (jc.battery_v, 0.0)  # the motors' EMF and series resistance (set_supply)
        self._dynamic_constants = (
            jc.count * jc.rho, jc.reverse_efficiency, jc.flow_per_rad, jc.inv_area, jc.x_m,
            jc.battery_v, jc.resistance, jc.back_emf, jc.torque_k, jc.inductance, inv_j,
            jc.load_k, jc.coulomb, jc.viscous, 1.0 / FRICTION_SMOOTHING_RADPS, self.mu, self.mv,
            self.inv_mu, self.inv_mv, self.inv_mr, self.du, self.duu, self.dv, self.dvv,
            self.dr, self.drr, self.munk, self.lift, self.lift_x, jc.max_angle_rad,
            jc.nozzle_slew_radps, jc.bucket_slew_per_s,
        )

    def set_supply(self, voltage_v: float, series_ohm: float) -> None:
        """The motors' supply from now on: EMF `voltage_v` behind `series_ohm` more than
        the armature's resistance (the battery as each motor sees it, sitl/battery.py).

        Rewrites the entries of `constants` that hold the supply, with the same
        expressions as the constructor, so `set_supply(jets.battery_v, 0.0)` leaves them
        bit for bit as built.
        """
        if (voltage_v, series_ohm) == self._supply:
            return
        self._supply = (voltage_v, series_ohm)
        jc = self.jets
        inv_r, inv_j = 1.0 / (jc.resistance + series_ohm), jc.inv_inertia
        # One slice write: entries 7..11 are batt_v, ke, inv_r, m_drive, m_lin (ke unchanged).
        self.constants[7:12] = (voltage_v, jc.back_emf, inv_r,
                                jc.torque_k * inv_r * voltage_v * inv_j,
                                (jc.torque_k * jc.back_emf * inv_r + jc.viscous) * inv_j)

    def resolves_current(self, dt_s: float) -> bool:
        """Whether a step of dt_s is short enough to integrate L di/dt explicitly."""
        return dt_s <= 0.5 * self.electrical_tau_s

    def integrator_for(self, dt_s: float) -> Integrator:
        """`integrate` (current quasi-steady) or `integrate_dynamic` (current a state)."""
        return self.integrate_dynamic if self.resolves_current(dt_s) else self.integrate

    def steps_integrator_for(self, dt_s: float) -> StepsIntegrator:
        """`integrate_steps` or, for a step that resolves L/R, `integrate_steps_dynamic`."""
        return self.integrate_steps_dynamic if self.resolves_current(dt_s) else integrate_steps

    def step(
        self, s: BoatState, command: ActuatorCommand, dt_usec: int, forcing: Forcing = CALM
    ) -> BoatState:
        """Advance `s` by dt_usec under `command` (already clamped) and `forcing`."""
        dt = dt_usec * 1e-6
        (dn, de, psi, u, v, r, u_dot, v_dot, w, i, nozzle, bucket, thrust) = self.integrator_for(
            dt)(s.yaw_rad, s.u_mps, s.v_mps, s.r_radps, s.motor_radps, s.motor_current_a,
                s.nozzle_rad, s.bucket, command.throttle, command.nozzle, command.bucket,
                forcing.current_north_mps, forcing.current_east_mps, forcing.force_x_n,
                forcing.force_y_n, forcing.moment_z_nm, dt)
        return BoatState(s.time_usec + dt_usec, s.north_m + dn, s.east_m + de, wrap_pi(psi),
                         u, v, r, u_dot, v_dot, w, i, nozzle, bucket, thrust)

    def integrate(
        self, psi: float, u: float, v: float, r: float, w: float, current_a: float,
        nozzle0: float, bucket0: float, throttle: float, nozzle_cmd: float, bucket_cmd: float,
        cn: float, ce: float, fx_e: float, fy_e: float, n_e: float, dt: float,
    ) -> StepResult:
        """`rk4_step` of this hull. `current_a` is not read: the current follows the shaft."""
        return rk4_step(self.constants, psi, u, v, r, w, nozzle0, bucket0, throttle,
                        nozzle_cmd, bucket_cmd, cn, ce, fx_e, fy_e, n_e, dt)

    def integrate_steps_dynamic(
        self, constants: FloatArray, wind: FloatArray, forcing: FloatArray, row: int,
        x: FloatArray, throttle: float, nozzle_cmd: float, bucket_cmd: float, dt: float,
        out: FloatArray,
    ) -> None:
        """`integrate_steps` with `integrate_dynamic` (`constants` not read), in Python.

        Only a motor far slower than the default one, or a step far shorter, makes the
        world step with the current as a state; it then runs at Python's speed.
        """
        north, east, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust = x.tolist()
        c, s = math.cos(psi), math.sin(psi)
        for j, (cn, ce, fx, fy, mz) in enumerate(forcing[row:row + len(out)].tolist()):
            wind_x, wind_y, wind_z = wind_forces(wind, c, s, u, v)
            (dn, de, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust) = self.integrate_dynamic(
                psi, u, v, r, w, i, nozzle, bucket, throttle, nozzle_cmd, bucket_cmd, cn, ce,
                wind_x + fx, wind_y + fy, wind_z + mz, dt)
            north += dn
            east += de
            if psi > pi or psi <= -pi:
                psi = wrap_pi(psi)
            c, s = math.cos(psi), math.sin(psi)
            out[j] = (north, east, psi, u, v, r, ud, vd, w, i, nozzle, bucket, thrust, c, s,
                      c * u - s * v, s * u + c * v)
        x[:] = out[-1, :len(x)]

    def integrate_dynamic(
        self, psi: float, u: float, v: float, r: float, w: float, i: float, nozzle0: float,
        bucket0: float, throttle: float, nozzle_cmd: float, bucket_cmd: float, cn: float,
        ce: float, fx_e: float, fy_e: float, n_e: float, dt: float,
    ) -> StepResult:
        """As `integrate`, with the armature current a state, for steps that resolve L/R."""
        (rho_n, rev_eff, cq, inv_a, x_jet, batt_v, r_ohm, ke, kt, ind, inv_j, kl, coul,
         visc, inv_smooth, mu, mv, inv_mu, inv_mv, inv_mr, du, duu, dv, dvv, dr_l, drr, munk,
         lift_k, lift_x, max_angle, nozzle_slew, bucket_slew) = self._dynamic_constants
        batt_v, series_ohm = self._supply
        r_ohm += series_ohm
        h = 0.5 * dt
        target_n, target_b = nozzle_cmd * max_angle, bucket_cmd
        volts = throttle * batt_v
        cos, sin, tanh = math.cos, math.sin, math.tanh

        def axes(tau: float) -> tuple[float, float]:
            nozzle = slew(nozzle0, target_n, nozzle_slew * tau)
            bucket = slew(bucket0, target_b, bucket_slew * tau)
            k = rho_n * ((1.0 - bucket) - bucket * rev_eff)
            return k * cos(nozzle), -k * sin(nozzle)

        def deriv(psi: float, u: float, v: float, r: float, w: float, i: float,
                  jx: float, jy: float) -> tuple[float, float, float, float, float, float,
                                                 float]:
            c, sn = cos(psi), sin(psi)
            uc = c * cn + sn * ce
            vc = c * ce - sn * cn
            ur, vr = u - uc, v - vc
            q = cq * w
            thrust = q * (q * inv_a - (ur if ur > 0.0 else 0.0))
            fx, fy = thrust * jx, thrust * jy
            di = (volts - r_ohm * i - ke * w) / ind
            dw = (kt * i - coul * tanh(w * inv_smooth) - visc * w - kl * w * abs(w)) * inv_j
            aur, avr, ar = abs(ur), abs(vr), abs(r)
            lift = -lift_k * aur * (vr + lift_x * r)
            dur = (fx + fx_e + mv * vr * r - (du + duu * aur) * ur) * inv_mu
            dvr = (fy + fy_e - mu * ur * r - (dv + dvv * avr) * vr + lift) * inv_mv
            drr_ = (x_jet * fy + n_e - munk * ur * vr - (dr_l + drr * ar) * r + lift_x * lift)
            return (c * u - sn * v, sn * u + c * v, dur + r * vc, dvr - r * uc, drr_ * inv_mr,
                    dw, di)

        jx1, jy1 = axes(0.0)
        jx2, jy2 = axes(h)
        jx4, jy4 = axes(dt)
        n1, e1, u1, v1, r1, w1, i1 = deriv(psi, u, v, r, w, i, jx1, jy1)
        ra = r + h * r1
        n2, e2, u2, v2, r2, w2, i2 = deriv(psi + h * r, u + h * u1, v + h * v1, ra,
                                           w + h * w1, i + h * i1, jx2, jy2)
        rb = r + h * r2
        n3, e3, u3, v3, r3, w3, i3 = deriv(psi + h * ra, u + h * u2, v + h * v2, rb,
                                           w + h * w2, i + h * i2, jx2, jy2)
        rc = r + dt * r3
        n4, e4, u4, v4, r4, w4, i4 = deriv(psi + dt * rb, u + dt * u3, v + dt * v3, rc,
                                           w + dt * w3, i + dt * i3, jx4, jy4)
        sixth = dt / 6.0
        du_step = sixth * (u1 + 2.0 * (u2 + u3) + u4)
        dv_step = sixth * (v1 + 2.0 * (v2 + v3) + v4)
        psi_new = psi + sixth * (r + 2.0 * (ra + rb) + rc)
        u_new = u + du_step
        w_new = w + sixth * (w1 + 2.0 * (w2 + w3) + w4)
        i_new = i + sixth * (i1 + 2.0 * (i2 + i3) + i4)
        ur_new = u_new - (cos(psi_new) * cn + sin(psi_new) * ce)
        q_new = cq * w_new
        inv_dt = 1.0 / dt
        return (
            sixth * (n1 + 2.0 * (n2 + n3) + n4),
            sixth * (e1 + 2.0 * (e2 + e3) + e4),
            psi_new,
            u_new,
            v + dv_step,
            r + sixth * (r1 + 2.0 * (r2 + r3) + r4),
            du_step * inv_dt,
            dv_step * inv_dt,
            w_new,
            i_new,
            slew(nozzle0, target_n, nozzle_slew * dt),
            slew(bucket0, target_b, bucket_slew * dt),
            rho_n * q_new * (q_new * inv_a - max(ur_new, 0.0)),
        )


def body_forces(model: BoatModel, state: BoatState) -> tuple[float, float, float]:
    """The jets' surge force, sway force and yaw moment in `state` (for validation)."""
    return jet_forces(model.jets, state.thrust_n, state.nozzle_rad, state.bucket)
