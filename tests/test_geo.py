"""The local tangent frame against pymap3d's exact geodetic conversion."""

from __future__ import annotations

import pymap3d
import pytest

from drivers.geo import LocalFrame

HOME = (37.9838, 23.7275)


@pytest.mark.parametrize(
    "north, east, tolerance_m",
    [(60.0, 0.0, 1e-3), (0.0, -60.0, 1e-3), (70.0, 70.0, 2e-3), (1000.0, -1000.0, 0.2)],
)
def test_agrees_with_pymap3d(north, east, tolerance_m):
    frame = LocalFrame(*HOME)
    lat, lon, _ = frame.to_geodetic(north, east)
    n, e, _ = pymap3d.geodetic2ned(lat, lon, 0.0, *HOME, 0.0)
    assert abs(n - north) < tolerance_m and abs(e - east) < tolerance_m


def test_round_trip_and_antimeridian():
    frame = LocalFrame(10.0, 179.9999)
    lat, lon, _ = frame.to_geodetic(5.0, 50.0)
    assert -180.0 <= lon < -179.99
    assert frame.to_ned(lat, lon) == pytest.approx((5.0, 50.0, 0.0), abs=1e-6)


@pytest.mark.parametrize("lat, lon", [(90.0, 0.0), (-91.0, 0.0), (0.0, 181.0)])
def test_invalid_origin_is_refused(lat, lon):
    with pytest.raises(ValueError, match="not a valid position"):
        LocalFrame(lat, lon)
