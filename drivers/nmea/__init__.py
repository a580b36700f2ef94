"""NMEA 0183 GPS and GPS compass: `--sensors nmea:DEVICE:BAUD` (or a file, or a TCP feed)."""

from drivers.nmea.decode import NmeaDecoder, NmeaDecodeSettings
from drivers.nmea.source import NmeaSettings, NmeaSource, open_nmea

__all__ = ["NmeaDecodeSettings", "NmeaDecoder", "NmeaSettings", "NmeaSource", "open_nmea"]
