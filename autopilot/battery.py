"""What the vehicle knows of its battery and its ESCs, from the samples that report them.

Two kinds of report reach the vehicle (drivers/samples.py):
- `BatterySample`, from a battery monitor: the simulator's power module over the HIL
  link (BATTERY_STATUS) or, on a boat, the flight controller's SYS_STATUS or
  BATTERY_STATUS. Voltage always; current and the charge consumed when measured.
- `EscTelemetry`, one per ESC (DroneCAN esc.Status): rpm, the voltage at the ESC, the
  current it draws, its temperature.

The battery reading is the monitor's. A boat without one (no sample for
`BATTERY_STALE_S`) reads its battery off the ESCs, as ArduPilot's BATT_MONITOR 9
does: the mean of their voltages, the sum of their currents. A consumed charge the
source does not give is counted here from its current, the way a flight controller
integrates an analog sensor. `remaining_pct` follows BATT_CAPACITY as ArduPilot's
does (100 % at start, whatever the pack's real charge: set BATT_CAPACITY to the
pack's and fit a charged one).

Every value is checked here, once: a non-finite or impossible one refuses the
sample with a reason the vehicle says once. Nothing here reads a clock: times are
the samples' and the tick's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from drivers.samples import BatterySample, EscTelemetry

BATTERY_STALE_S = 5.0  # a reading older than this is no reading (ArduPilot: 5 s)
MAX_VOLTAGE_V = 1000.0
MAX_CURRENT_A = 10_000.0
MAX_GAP_S = 1.0  # a longer gap between current readings is not integrated across
ESC_SLOTS = 4  # ESC_TELEMETRY_1_TO_4 carries indices 0..3
MILLIAMP_HOURS_PER_AMP_SECOND = 1000.0 / 3600.0


@dataclass(slots=True)
class BatteryReading:
    """The battery as the vehicle reads it at one instant; NaN where unknown."""

    time_usec: int
    voltage_v: float
    current_a: float
    consumed_mah: float
    source: str  # "monitor" or "esc"


@dataclass(slots=True)
class EscState:
    """One ESC's last report and the charge it has drawn since it was first heard."""

    index: int
    time_usec: int
    rpm: float
    voltage_v: float
    current_a: float
    temperature_c: float
    consumed_mah: float
    count: int  # reports heard


class BatteryWatch:
    """The battery and ESC readings; `on_battery`/`on_esc` return a refusal's reason."""

    def __init__(self) -> None:
        self.monitor: BatteryReading | None = None
        self.escs: dict[int, EscState] = {}
        self._monitor_current: tuple[int, float] | None = None  # time and current last read
        self._counted_mah = 0.0  # integrated from the monitor's current when it gives no charge

    def on_battery(self, sample: BatterySample) -> str | None:
        v, a, mah = sample.voltage_v, sample.current_a, sample.consumed_mah
        if not (math.isfinite(v) and 0.0 <= v <= MAX_VOLTAGE_V):
            return f"battery voltage {v!r} V refused"
        if not (math.isnan(a) or (math.isfinite(a) and abs(a) <= MAX_CURRENT_A)):
            return f"battery current {a!r} A refused"
        if not (math.isnan(mah) or math.isfinite(mah)):
            return f"battery consumed charge {mah!r} mAh refused"
        last = self.monitor
        if last is not None and sample.time_usec < last.time_usec:
            return f"battery reading at {sample.time_usec} us older than the last"
        if math.isnan(mah) and not math.isnan(a):
            self._counted_mah += _integrated(self._monitor_current, sample.time_usec, a)
            mah = self._counted_mah
        if not math.isnan(a):
            self._monitor_current = (sample.time_usec, a)
        self.monitor = BatteryReading(sample.time_usec, v, a, mah, "monitor")
        return None

    def on_esc(self, sample: EscTelemetry) -> str | None:
        if not 0 <= sample.index < ESC_SLOTS:
            return f"ESC index {sample.index} not reported (ESC_TELEMETRY_1_TO_4: 0..3)"
        values = (sample.rpm, sample.voltage_v, sample.current_a)
        if not all(math.isfinite(x) for x in values):
            return f"ESC {sample.index}: non-finite telemetry {values} refused"
        if not 0.0 <= sample.voltage_v <= MAX_VOLTAGE_V:
            return f"ESC {sample.index}: voltage {sample.voltage_v} V refused"
        if abs(sample.current_a) > MAX_CURRENT_A:
            return f"ESC {sample.index}: current {sample.current_a} A refused"
        temperature = sample.temperature_c
        if not (math.isnan(temperature) or -273.15 <= temperature <= 1000.0):
            return f"ESC {sample.index}: temperature {temperature} C refused"
        old = self.escs.get(sample.index)
        if old is not None and sample.time_usec < old.time_usec:
            return f"ESC {sample.index}: report at {sample.time_usec} us older than the last"
        consumed = 0.0
        if old is not None:
            consumed = old.consumed_mah + _integrated(
                (old.time_usec, old.current_a), sample.time_usec, sample.current_a
            )
        count = (old.count + 1 if old is not None else 1) & 0xFFFF
        self.escs[sample.index] = EscState(
            sample.index, sample.time_usec, sample.rpm, sample.voltage_v, sample.current_a,
            temperature, consumed, count,
        )  # fmt: skip
        return None

    def fresh_escs(self, now_usec: int) -> list[EscState]:
        return [e for i, e in sorted(self.escs.items()) if _fresh(e.time_usec, now_usec)]

    def reading(self, now_usec: int) -> BatteryReading | None:
        """The battery now: the monitor's reading while fresh, else the ESCs', else None."""
        monitor = self.monitor
        if monitor is not None and _fresh(monitor.time_usec, now_usec):
            return monitor
        escs = self.fresh_escs(now_usec)
        if not escs:
            return None
        return BatteryReading(
            max(e.time_usec for e in escs),
            sum(e.voltage_v for e in escs) / len(escs),
            sum(e.current_a for e in escs),
            sum(e.consumed_mah for e in self.escs.values()),
            "esc",
        )


def remaining_pct(reading: BatteryReading | None, capacity_mah: float) -> int:
    """Charge left as ArduPilot reports it (-1: unknown), from BATT_CAPACITY."""
    if reading is None or capacity_mah <= 0.0 or math.isnan(reading.consumed_mah):
        return -1
    left = 100.0 * (capacity_mah - reading.consumed_mah) / capacity_mah
    return max(0, min(100, math.floor(left + 0.5)))


def _fresh(time_usec: int, now_usec: int) -> bool:
    return now_usec - time_usec <= BATTERY_STALE_S * 1e6


def _integrated(last: tuple[int, float] | None, time_usec: int, current_a: float) -> float:
    """mAh between the last current reading and this one (trapezoid), 0 across long gaps."""
    if last is None:
        return 0.0
    dt_s = (time_usec - last[0]) * 1e-6
    if not 0.0 < dt_s <= MAX_GAP_S:
        return 0.0
    return 0.5 * (last[1] + current_a) * dt_s * MILLIAMP_HOURS_PER_AMP_SECOND
