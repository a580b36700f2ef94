"""Pre-arm checks and the sensor freshness they (and the failsafes) read.

A refused arm says why: the first failing check, in the order estimator,
estimator innovations, GPS fix, sensor freshness, mode. ARMING_CHECK=0 or a
forced arm skips them.

The innovations check waits until every measurement the estimator has fused
has passed its innovation gate for ARMING_INNOV_S: a filter just started (or
just reset) reports healthy standard deviations before its state agrees with
its sensors, and a boat armed then takes its first heading from a guess.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.modes import ARMABLE_MODES, ModeMachine, mode_name
from autopilot.params import Params
from autopilot.types import NavState
from drivers.samples import GpsFix, ImuSample, MagSample

GPS_FIX_3D = 3


@dataclass
class SensorWatch:
    """When each sensor last delivered a sample, on the sensors' clock (time_usec)."""

    imu_usec: int | None = None
    gps_usec: int | None = None
    mag_usec: int | None = None
    gps_fix_type: int = 0

    def note_imu(self, sample: ImuSample) -> None:
        self.imu_usec = sample.time_usec

    def note_mag(self, sample: MagSample) -> None:
        self.mag_usec = sample.time_usec

    def note_gps(self, fix: GpsFix) -> None:
        self.gps_usec = fix.time_usec
        self.gps_fix_type = fix.fix_type

    def silent_s(self, sensor: str, time_usec: int) -> float | None:
        """Seconds since `sensor` ("imu", "gps", "mag") was last heard; None if never."""
        last: int | None = getattr(self, f"{sensor}_usec")
        return None if last is None else (time_usec - last) * 1e-6

    def stale(self, params: Params, time_usec: int) -> list[tuple[str, float | None]]:
        """The sensors past their FS_*_TIMEOUT (never heard counts), with their silence."""
        out = []
        for sensor in ("imu", "gps", "mag"):
            silent = self.silent_s(sensor, time_usec)
            if silent is None or silent > params[f"FS_{sensor.upper()}_TIMEOUT"]:
                out.append((sensor, silent))
        return out


def arming_refusal(
    params: Params,
    nav: NavState | None,
    sensors: SensorWatch,
    mode: int,
    time_usec: int,
    innovations_ok_s: float = math.inf,
) -> str | None:
    """The first pre-arm check that fails, as a one-line reason; None when all pass.

    `innovations_ok_s` is how long the estimator's innovations have all passed their
    gates (`Estimator.innovations_ok_s`); the default skips that check.
    """
    if nav is None:
        return "PreArm: no position estimate yet"
    if not nav.position_healthy:
        return "PreArm: position estimate unhealthy"
    if not nav.heading_healthy:
        return "PreArm: heading estimate unhealthy"
    settle_s = params["ARMING_INNOV_S"]
    if innovations_ok_s < settle_s:
        return (
            f"PreArm: estimator settling, innovations within their gates for"
            f" {innovations_ok_s:.1f} of {settle_s:g} s"
        )
    if sensors.gps_fix_type < GPS_FIX_3D:
        return f"PreArm: GPS needs a 3D fix (fix type {sensors.gps_fix_type})"
    for sensor, silent in sensors.stale(params, time_usec):
        if silent is None:
            return f"PreArm: no {sensor.upper()} data"
        return f"PreArm: {sensor.upper()} silent for {silent:.1f} s"
    if mode not in ARMABLE_MODES:
        return f"PreArm: cannot arm in {mode_name(mode)}"
    return None


def request_arm(
    machine: ModeMachine,
    nav: NavState | None,
    sensors: SensorWatch,
    time_usec: int,
    force: bool = False,
    innovations_ok_s: float = math.inf,
) -> str | None:
    """Arm unless a check fails (skipped when forced or ARMING_CHECK=0); the reason if not."""
    if not force and machine.params["ARMING_CHECK"]:
        reason = arming_refusal(
            machine.params, nav, sensors, machine.mode, time_usec, innovations_ok_s
        )
        if reason is not None:
            return reason
    machine.set_armed(True)
    return None
