"""NMEA 0183 to samples: a GPS's fixes and a GPS compass's heading, never raising.

Pure: bytes and the vehicle time they arrived at go in (`NmeaDecoder.feed`),
`GpsFix` and `HeadingSample` come out, stamped at receipt minus the configured
latency. The live source (`drivers.nmea.source`) and replay both decode here.

Lines. Bytes are cut into lines at CR/LF; the tail of a line cut across two
reads is kept for the next. Each line is checked in this order, and a line
that fails is counted under the first reason and skipped, never fatal:
`comment` (a `#` line, as gpsd's logs have), `partial` (not starting with `$`:
the receiver joined mid-sentence, or noise), `overlong` (longer than NMEA's
82 characters allow, with slack), `checksum` (missing or wrong),
`unknown_sentence` (a type pynmea2 does not know, e.g. `$GPGLC`),
`parse_error`, `unknown_talker` (not one of NMEA's talker ids), then the
value checks of the sentence (`<sentence>_range`, `<sentence>_invalid`).
Known sentences that carry nothing we use (GSV, GLL, ZDA, depth, wind, ...) are
counted as `unused`.

Fixes. RMC is the fix (position, speed, track, validity); GGA adds altitude,
satellites, HDOP and quality, GSA the 2D/3D fix type, GST the receiver's own
1-sigma position error, each taken when it is at most `companion_s` older.
One GpsFix per RMC with status A. A receiver that sends no RMC (none for
`rmc_absent_s`) gets one fix per valid GGA instead, its velocity from the
latest VTG. The accuracy is GST's when recent, else HDOP times a typical range
error (`uere_m`), else unknown (0.0: the estimator's default applies).

Heading. HDT and THS are true headings (THS mode V is invalid); HDG is the
magnetic sensor's heading, made true with its deviation and variation fields
(east positive), and refused (`hdg_no_variation`) without a variation, since
a magnetic heading is not a true one. None of them says how good it is: the
accuracy is the configured `heading_std_rad`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from decimal import Decimal
from typing import Any

import pynmea2

from drivers.samples import GpsFix, HeadingSample
from drivers.sources import Sample, SourceReport

KNOT_MPS = 1852.0 / 3600.0
MAX_LINE = 120  # NMEA allows 82 characters; some receivers send longer proprietary lines
MAX_SPEED_MPS = 100.0
# NMEA 0183 talker ids (GNSS constellations, and the instruments a boat's bus carries).
TALKERS = frozenset({
    "GP", "GL", "GA", "GB", "BD", "GN", "GQ", "QZ", "GI", "IR",  # GNSS
    "HE", "HC", "HN", "TI",  # gyro, magnetic compass, north-seeking gyro, turn rate
    "II", "IN", "EC", "SD", "VW", "WI", "AG", "AP", "YX", "ZA", "ZC", "ZQ", "ZV", "LC",
    "CD", "ER", "SN", "SS", "RA", "VD", "VM", "DE", "P",
})  # fmt: skip


# Counters that are bookkeeping, not refused samples (a summary leaves them out).
BOOKKEEPING = frozenset({"comment", "unused", "rmc_void", "gga_no_fix", "gga_no_velocity",
                         "ths_invalid", "stale"})  # fmt: skip


@dataclass(frozen=True, slots=True)
class NmeaDecodeSettings:
    latency_usec: int = 0  # how long before its arrival a sentence was measured
    uere_m: float = 1.5
    companion_s: float = 1.5  # GGA/GSA/GST/VTG used with an RMC at most this much older
    rmc_absent_s: float = 3.0
    heading_std_rad: float = 0.0175  # 1 deg: HDT, HDG and THS do not say how good they are


@dataclass
class _Latest:
    time_usec: int
    values: dict[str, Any]


@dataclass
class NmeaDecoder:
    settings: NmeaDecodeSettings = field(default_factory=NmeaDecodeSettings)
    report: SourceReport = field(default_factory=SourceReport)
    name: str = "nmea"
    _tail: bytes = b""
    _last_gga: _Latest | None = None
    _last_gsa: _Latest | None = None
    _last_gst: _Latest | None = None
    _last_vtg: _Latest | None = None
    _last_rmc_usec: int | None = None
    _started_usec: int | None = None  # the first line's time: RMC may be "absent" from then

    def feed(self, data: bytes, received_usec: int) -> list[Sample]:
        """The samples of every complete line in `data`; a cut line waits for the rest."""
        data = self._tail + data
        lines = data.replace(b"\r", b"\n").split(b"\n")
        self._tail = lines.pop()
        if len(self._tail) > MAX_LINE:
            self._count_bad("overlong", f"a line longer than {MAX_LINE} characters")
            self._tail = b""
        out: list[Sample] = []
        stamp = received_usec - self.settings.latency_usec
        if self._started_usec is None:
            self._started_usec = stamp
        for line in lines:
            if line:
                self.line(line.decode("ascii", "replace").strip(), stamp, out)
        return out

    def line(self, text: str, time_usec: int, out: list[Sample]) -> None:
        """Decode one line (without its line end), appending what it gives to `out`."""
        if not text:
            return
        if text.startswith("#"):
            self.report.count("comment")
            return
        if not text.startswith("$"):
            self._count_bad("partial", f"not a sentence (a partial line?): {text[:40]!r}")
            return
        if len(text) > MAX_LINE:
            self._count_bad("overlong", f"a line of {len(text)} characters")
            return
        try:
            sentence = pynmea2.parse(text, check=True)
        except pynmea2.ChecksumError as exc:
            self._count_bad("checksum", f"checksum: {exc.args[0]}: {text[:40]!r}")
            return
        except pynmea2.SentenceTypeError:
            # The checksum was good. pynmea2 has no THS (a GPS compass's true heading).
            if text[3:6] == "THS" and text[1:3] in TALKERS:
                self._ths(text.split("*", 1)[0].split(",")[1:], time_usec, out)
            else:
                self._count_bad("unknown_sentence", f"unknown sentence {text[1:6]!r}")
            return
        except (pynmea2.ParseError, ValueError, TypeError, AttributeError) as exc:
            self._count_bad("parse_error", f"cannot parse {text[:40]!r}: {exc}")
            return
        talker = getattr(sentence, "talker", "")
        if talker not in TALKERS:
            self._count_bad("unknown_talker", f"unknown talker {talker!r} in {text[:20]!r}")
            return
        kind = getattr(sentence, "sentence_type", "")
        handler = _HANDLERS.get(kind)
        if handler is None:
            self.report.count("unused")
            return
        try:
            handler(self, sentence, time_usec, out)
        except (ValueError, TypeError, ArithmeticError, AttributeError) as exc:
            # pynmea2's properties convert lazily: a malformed field raises here.
            self._count_bad(f"{kind.lower()}_invalid", f"{kind}: a malformed field: {exc}")

    # --- fixes ---------------------------------------------------------------------------

    def _rmc(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        if s.status != "A":
            self.report.count("rmc_void")
            return
        self._last_rmc_usec = time_usec
        speed_kn, track = _number(s.spd_over_grnd, 0.0), _number(s.true_course, 0.0)
        self._fix(time_usec, s.latitude, s.longitude, speed_kn * KNOT_MPS, track, "RMC", out)

    def _gga(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        if not s.gps_qual:
            self.report.count("gga_no_fix")
            return
        self._last_gga = _Latest(time_usec, {
            "altitude": _number(s.altitude, 0.0), "satellites": int(_number(s.num_sats, 0.0)),
            "hdop": _number(s.horizontal_dil, math.nan), "quality": int(s.gps_qual),
            "lat": s.latitude, "lon": s.longitude,
        })  # fmt: skip
        last_rmc = self._last_rmc_usec if self._last_rmc_usec is not None else self._started_usec
        if last_rmc is None or time_usec - last_rmc > self.settings.rmc_absent_s * 1e6:
            vtg = self._recent(self._last_vtg, time_usec)
            speed, track = (vtg["speed"], vtg["track"]) if vtg else (math.nan, 0.0)
            if not math.isfinite(speed):
                self.report.count("gga_no_velocity")
                return
            self._fix(time_usec, s.latitude, s.longitude, speed, track, "GGA", out)

    def _vtg(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        knots = _number(s.spd_over_grnd_kts, math.nan)
        speed = knots * KNOT_MPS if math.isfinite(knots) else (
            _number(s.spd_over_grnd_kmph, math.nan) / 3.6)  # fmt: skip
        self._last_vtg = _Latest(time_usec, {"speed": speed, "track": _number(s.true_track, 0.0)})

    def _gsa(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        self._last_gsa = _Latest(time_usec, {"fix_type": int(_number(s.mode_fix_type, 0.0)),
                                        "vdop": _number(s.vdop, math.nan)})  # fmt: skip

    def _gst(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        lat_m, lon_m = _number(s.std_dev_latitude, math.nan), _number(s.std_dev_longitude, math.nan)
        alt_m = _number(s.std_dev_altitude, math.nan)
        if not (math.isfinite(lat_m) and math.isfinite(lon_m) and lat_m >= 0 and lon_m >= 0):
            self._count_bad("gst_range", f"GST: position errors {lat_m}, {lon_m} m")
            return
        self._last_gst = _Latest(time_usec, {"eph": math.hypot(lat_m, lon_m), "epv": alt_m})

    def _fix(self, time_usec: int, lat: float, lon: float, speed: float, track_deg: float,
             kind: str, out: list[Sample]) -> None:  # fmt: skip
        values = (lat, lon, speed, track_deg)
        if not all(math.isfinite(v) for v in values) or not (
            -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and 0.0 <= speed <= MAX_SPEED_MPS
            and -360.0 <= track_deg <= 360.0
        ):  # fmt: skip
            self._count_bad(f"{kind.lower()}_range", f"{kind}: out of range {values}")
            return
        if lat == 0.0 and lon == 0.0:
            self._count_bad(f"{kind.lower()}_range", f"{kind}: a fix at 0, 0")
            return
        gga = self._recent(self._last_gga, time_usec)
        gsa = self._recent(self._last_gsa, time_usec)
        gst = self._recent(self._last_gst, time_usec)
        hdop = gga["hdop"] if gga else math.nan
        vdop = gsa["vdop"] if gsa else math.nan
        uere = self.settings.uere_m
        eph = gst["eph"] if gst else (hdop * uere if math.isfinite(hdop) and hdop > 0 else 0.0)
        epv = gst["epv"] if gst and math.isfinite(gst["epv"]) else (
            vdop * uere if math.isfinite(vdop) and vdop > 0 else 0.0)  # fmt: skip
        fix_type = gsa["fix_type"] if gsa and gsa["fix_type"] >= 1 else 3
        if gga and gga["quality"] in (2, 4, 5):  # DGPS, RTK fixed, RTK float
            fix_type = max(fix_type, {2: 4, 4: 6, 5: 5}[gga["quality"]])
        track = math.radians(track_deg)
        out.append(GpsFix(
            time_usec=time_usec, lat_deg=lat, lon_deg=lon,
            alt_m=gga["altitude"] if gga else 0.0,
            vel_north_mps=speed * math.cos(track), vel_east_mps=speed * math.sin(track),
            vel_down_mps=0.0, eph_m=eph, epv_m=epv, fix_type=fix_type,
            satellites=gga["satellites"] if gga else 0,
        ))  # fmt: skip
        self.report.count("gps")

    def _recent(self, latest: _Latest | None, time_usec: int) -> dict[str, Any] | None:
        if latest is None or time_usec - latest.time_usec > self.settings.companion_s * 1e6:
            return None
        return latest.values

    # --- heading ---------------------------------------------------------------------------

    def _hdt(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        self._heading(time_usec, _number(s.heading, math.nan), "HDT", out)

    def _ths(self, fields: list[str], time_usec: int, out: list[Sample]) -> None:
        """$--THS,heading,mode: mode A autonomous, E estimated, M manual, S simulator,
        V not valid."""
        if len(fields) < 2 or fields[1] not in ("A", "E", "M", "S", "V"):
            self._count_bad("ths_invalid", f"THS: malformed {fields}")
            return
        if fields[1] == "V":
            self.report.count("ths_invalid")
            return
        try:
            degrees = _number(fields[0], math.nan)
        except ValueError:
            degrees = math.nan
        self._heading(time_usec, degrees, "THS", out)

    def _hdg(self, s: Any, time_usec: int, out: list[Sample]) -> None:
        if s.variation is None or s.var_dir not in ("E", "W"):
            self._count_bad("hdg_no_variation", "HDG without a magnetic variation: not a true "
                                                "heading, refused")  # fmt: skip
            return
        deviation = _signed(s.deviation, s.dev_dir)
        variation = _signed(s.variation, s.var_dir)
        self._heading(time_usec, _number(s.heading, math.nan) + deviation + variation, "HDG", out)

    def _heading(self, time_usec: int, degrees: float, kind: str, out: list[Sample]) -> None:
        if not (math.isfinite(degrees) and -360.0 <= degrees <= 720.0):
            self._count_bad(f"{kind.lower()}_range", f"{kind}: heading {degrees}")
            return
        accuracy = self.settings.heading_std_rad
        out.append(HeadingSample(time_usec, math.radians(degrees % 360.0), accuracy))
        self.report.count("heading")

    def _count_bad(self, kind: str, line: str) -> None:
        self.report.refuse(kind, f"{self.name}: {line}")


def _number(value: Any, default: float) -> float:
    """A field as a float: pynmea2 gives str, float or Decimal; empty is `default`."""
    if value is None or value == "":
        return default
    if isinstance(value, Decimal | int | float):
        return float(value)
    return float(value)


def _signed(value: Any, direction: str) -> float:
    magnitude = _number(value, 0.0)
    return -magnitude if direction == "W" else magnitude


_HANDLERS = {
    "RMC": NmeaDecoder._rmc,
    "GGA": NmeaDecoder._gga,
    "VTG": NmeaDecoder._vtg,
    "GSA": NmeaDecoder._gsa,
    "GST": NmeaDecoder._gst,
    "HDT": NmeaDecoder._hdt,
    "HDG": NmeaDecoder._hdg,
}
