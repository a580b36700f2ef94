"""The LiPo pack behind the two PMDC motors: charge drawn, open-circuit voltage, sag.

The pack is its open-circuit voltage E, read off a LiPo cell chart at the state of
charge (`BatteryConfig.cell_ocv_v` times the cell count), behind its internal
resistance R_b. Both ESCs draw from it. With duty d each motor's armature sees d
times the terminal voltage V_t, and the pack gives d times the armature current i
of each of the n motors (an ideal PWM bridge, whose average input current is the
duty times its output current). So V_t = E - R_b n d i and i = (d V_t - K_e w) / R_m:

    i = (d E - K_e w) / (R_m + n d^2 R_b)

The motor sees the EMF E behind R_m + n d^2 R_b (`series_ohm`), which the hull takes
as its supply for a frame (`BoatModel.set_supply`): the sag under current is then
exact at every physics step, not a frame late. E follows the charge drawn a frame at
a time; a 30 ms frame draws a few microampere-hours of a pack of thousands.

Below empty the chart's 0 % voltage holds: the pack's collapse past it is not
modelled, because the battery failsafe acts long before and a real pack is damaged
there. What a flight controller would see of the pack is `sitl.sensors.BatteryMonitor`.
"""

from __future__ import annotations

from sitl.config import BatteryConfig

SECONDS_PER_HOUR = 3600.0


class Battery:
    """The pack's state: the charge drawn since the start; the rest follows from it."""

    def __init__(self, config: BatteryConfig, motors: int) -> None:
        self.config = config
        self.motors = float(motors)
        self.capacity_ah = config.capacity_mah * 1e-3
        self.resistance_ohm = config.internal_resistance_ohm
        self._ocv = tuple(v * config.cells for v in config.cell_ocv_v)
        self.drawn_ah = 0.0
        self.current_a = 0.0  # the pack's current at the end of the last frame
        self.terminal_v = self.open_circuit_v()

    @property
    def charge(self) -> float:
        """State of charge, 1 full .. 0 empty (negative past empty)."""
        return self.config.initial_charge - self.drawn_ah / self.capacity_ah

    def open_circuit_v(self) -> float:
        """E at the present charge: the chart interpolated, clamped at empty and full."""
        ocv = self._ocv
        position = self.charge * (len(ocv) - 1)
        if position <= 0.0:
            return ocv[0]
        if position >= len(ocv) - 1:
            return ocv[-1]
        k = int(position)
        return ocv[k] + (ocv[k + 1] - ocv[k]) * (position - k)

    def series_ohm(self, duty: float) -> float:
        """The pack's resistance as one motor sees it through the PWM: n d^2 R_b."""
        return self.motors * duty * duty * self.resistance_ohm

    def pack_current_a(self, duty: float, motor_current_a: float) -> float:
        """What the pack gives while each motor carries `motor_current_a` at `duty`."""
        return self.motors * duty * motor_current_a

    def draw(self, duty: float, motor_currents_a: list[float], step_s: float) -> None:
        """A frame's steps taken at `duty`, each ending with the motors' current given.

        The charge is the steps' currents times the step (each step's end value for the
        whole step, as the hull holds the command over it); the terminal voltage is
        left at the last step's.
        """
        e = self.open_circuit_v()
        total = 0.0
        for current in motor_currents_a:
            total += current
        per_motor = self.motors * duty
        self.drawn_ah += per_motor * total * step_s / SECONDS_PER_HOUR
        last = per_motor * motor_currents_a[-1] if motor_currents_a else 0.0
        self.current_a = last
        self.terminal_v = e - self.resistance_ohm * last
