"""The twin waterjets joined: PMDC motor under PWM, pump, nozzle and reversing bucket.

Appendix A of the paper: the pump moves Q = c_q * omega (volumetric flow grows with
shaft speed), the jet leaves the nozzle of area A7 at V7 = Q / A7, the thrust is the
momentum change Psi = rho Q (V7 - V1) with V1 the inflow speed (the surge speed
through the water), and the hydraulic power is P = rho Q^3 / (2 A7^2) (eq. A6). The
shaft delivers that power through a pump of efficiency eta, so the load torque is
T_load = P / (eta omega) = k omega^2 and the brake power grows with rpm^3; at V1 = 0
the thrust is Psi = (4 rho A7 (eta P_brake)^2)^(1/3) (eq. A8) and grows with rpm^2.

The motor obeys V = R i + L di/dt + K_e omega and J domega/dt = K_t i - T_f - T_load,
with V = duty * V_batt. `battery_v` is the pack's open-circuit voltage at its initial
charge, the supply of a model on its own; the world replaces it every frame with the
pack's present voltage and resistance (sitl/battery.py, `BoatModel.set_supply`).
The electrical time constant L/R of a small brushed motor (a fraction of a
millisecond) is far below the physics step; explicit RK4 on it would
diverge, so when dt R / L is large the current takes its quasi-steady value
(singular perturbation), which changes omega(t) by O(L/R) only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sitl.battery import Battery
from sitl.config import BoatConfig

RPM_PER_RADPS = 60.0 / (2.0 * math.pi)
FRICTION_SMOOTHING_RADPS = 5.0  # tanh width of Coulomb friction; keeps RK4 smooth near 0


@dataclass(frozen=True, slots=True)
class JetConstants:
    """Plain floats derived once from the config, read by the hot step."""

    count: float
    rho: float
    flow_per_rad: float
    inv_area: float
    load_k: float  # T_load = load_k * omega^2, per jet
    reverse_efficiency: float
    x_m: float
    battery_v: float
    resistance: float
    inductance: float
    back_emf: float
    torque_k: float
    inv_inertia: float
    coulomb: float
    viscous: float
    max_angle_rad: float
    nozzle_slew_radps: float
    bucket_slew_per_s: float

    @staticmethod
    def of(config: BoatConfig) -> JetConstants:
        jet, motor = config.waterjet, config.motor
        area = math.pi * jet.nozzle_diameter_m**2 / 4.0
        rho, cq = jet.water_density_kgpm3, jet.flow_per_rad_m3
        return JetConstants(
            count=float(jet.count),
            rho=rho,
            flow_per_rad=cq,
            inv_area=1.0 / area,
            load_k=rho * cq**3 / (2.0 * area**2 * jet.pump_efficiency),
            reverse_efficiency=jet.reverse_efficiency,
            x_m=jet.x_m,
            battery_v=Battery(config.battery, jet.count).open_circuit_v(),
            resistance=motor.resistance_ohm,
            inductance=motor.inductance_h,
            back_emf=motor.back_emf_vs_per_rad,
            torque_k=motor.torque_nm_per_a,
            inv_inertia=1.0 / motor.inertia_kgm2,
            coulomb=motor.coulomb_friction_nm,
            viscous=motor.viscous_friction_nms,
            max_angle_rad=math.radians(config.nozzle.max_angle_deg),
            nozzle_slew_radps=math.radians(config.nozzle.slew_deg_per_s),
            bucket_slew_per_s=config.bucket.slew_per_s,
        )


def thrust_n(jc: JetConstants, omega: float, inflow_mps: float) -> float:
    """Total thrust of all jets along the jet axis: rho Q (V7 - V1), V1 >= 0."""
    q = jc.flow_per_rad * omega
    v1 = inflow_mps if inflow_mps > 0.0 else 0.0
    return jc.count * jc.rho * q * (q * jc.inv_area - v1)


def friction_nm(jc: JetConstants, omega: float) -> float:
    return jc.coulomb * math.tanh(omega / FRICTION_SMOOTHING_RADPS) + jc.viscous * omega


def load_torque_nm(jc: JetConstants, omega: float) -> float:
    """Pump torque on one shaft, k omega |omega| so that brake power grows with rpm^3."""
    return jc.load_k * omega * abs(omega)


def quasi_steady_current_a(jc: JetConstants, duty: float, omega: float) -> float:
    return (duty * jc.battery_v - jc.back_emf * omega) / jc.resistance


def bucket_sign(jc: JetConstants, bucket: float) -> float:
    """Fraction of the thrust that pushes forward: 1 up, -reverse_efficiency fully down."""
    return (1.0 - bucket) - bucket * jc.reverse_efficiency


def jet_forces(
    jc: JetConstants, thrust: float, nozzle_rad: float, bucket: float
) -> tuple[float, float, float]:
    """Surge force, sway force, yaw moment in body FRD from the joined jets.

    Positive nozzle angle sends the jet to starboard, pushing the stern to port and
    the bow to starboard (positive yaw moment); the bucket scales both the surge
    force and the moment by the same signed factor, so reversing flips both.
    """
    s = bucket_sign(jc, bucket) * thrust
    fx = s * math.cos(nozzle_rad)
    fy = -s * math.sin(nozzle_rad)
    return fx, fy, jc.x_m * fy


def static_thrust_n(config: BoatConfig, rpm: float) -> float:
    """Thrust of all jets at a steady shaft speed with the hull held still (Fig. A2a)."""
    return thrust_n(JetConstants.of(config), rpm / RPM_PER_RADPS, 0.0)


def brake_power_w(config: BoatConfig, rpm: float) -> float:
    """Shaft power absorbed by all pumps at a steady shaft speed (Fig. A2b)."""
    jc = JetConstants.of(config)
    omega = rpm / RPM_PER_RADPS
    return jc.count * load_torque_nm(jc, omega) * omega


def steady_rpm(config: BoatConfig, throttle: float) -> float:
    """Shaft speed where motor torque balances friction and pump load (bisection)."""
    jc = JetConstants.of(config)
    duty = min(max(throttle, 0.0), 1.0)

    def net(omega: float) -> float:
        torque = jc.torque_k * quasi_steady_current_a(jc, duty, omega)
        return torque - friction_nm(jc, omega) - load_torque_nm(jc, omega)

    lo, hi = 0.0, jc.battery_v / jc.back_emf
    if net(lo) <= 0.0:
        return 0.0
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if net(mid) > 0.0:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi) * RPM_PER_RADPS
