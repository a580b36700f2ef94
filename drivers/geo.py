"""A local north-east frame anchored at a geodetic origin.

The conversion is the tangent-plane (equirectangular) approximation with the
WGS84 radii of curvature at the origin, as ArduPilot's Location does: a few
multiplications, where pymap3d's exact geodetic2ned costs about 130 µs a call
in Python. Within 100 m of the origin the two agree to millimetres, within a
kilometre to about 0.15 m; `tests/test_geo.py` checks it against pymap3d.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pymap3d


@dataclass(frozen=True, slots=True)
class LocalFrame:
    lat0_deg: float
    lon0_deg: float
    alt0_m: float = 0.0
    _m_per_deg_lat: float = field(init=False, repr=False)
    _m_per_deg_lon: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (-90.0 < self.lat0_deg < 90.0 and -180.0 <= self.lon0_deg <= 180.0):
            raise ValueError(f"origin {self.lat0_deg}, {self.lon0_deg} is not a valid position")
        wgs84 = pymap3d.Ellipsoid.from_name("wgs84")
        a, e2 = wgs84.semimajor_axis, 1.0 - (wgs84.semiminor_axis / wgs84.semimajor_axis) ** 2
        phi = math.radians(self.lat0_deg)
        w = math.sqrt(1.0 - e2 * math.sin(phi) ** 2)
        meridian_radius = a * (1.0 - e2) / w**3
        prime_vertical_radius = a / w
        object.__setattr__(self, "_m_per_deg_lat", math.radians(meridian_radius + self.alt0_m))
        object.__setattr__(
            self,
            "_m_per_deg_lon",
            math.radians((prime_vertical_radius + self.alt0_m) * math.cos(phi)),
        )

    def to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float = 0.0
    ) -> tuple[float, float, float]:
        dlon = (lon_deg - self.lon0_deg + 180.0) % 360.0 - 180.0
        return (
            (lat_deg - self.lat0_deg) * self._m_per_deg_lat,
            dlon * self._m_per_deg_lon,
            self.alt0_m - alt_m,
        )

    def to_geodetic(
        self, north_m: float, east_m: float, down_m: float = 0.0
    ) -> tuple[float, float, float]:
        lon = self.lon0_deg + east_m / self._m_per_deg_lon
        return (
            self.lat0_deg + north_m / self._m_per_deg_lat,
            (lon + 180.0) % 360.0 - 180.0,
            self.alt0_m - down_m,
        )
