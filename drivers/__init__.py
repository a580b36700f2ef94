"""Codecs and transports at the edge: MAVLink, HIL messages, DroneCAN, NMEA.

Nothing here imports `autopilot` or `sitl`; both import from here.
"""

from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample, RpmSample, TruthState

__all__ = ["ActuatorCommand", "GpsFix", "ImuSample", "MagSample", "RpmSample", "TruthState"]
