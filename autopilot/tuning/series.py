"""The arrays identification works on: one manoeuvre on a uniform control grid.

Identification never reads a log or a clock: it takes a `Series`, whose time
is data (`t_s`), and returns results. Where the arrays come from (our tlog,
`autopilot.tuning.logdata`; a flight controller's log through the replay
decoders; the live manoeuvre's recorder; a synthetic plant in a test) is the
caller's business.

The grid is the control grid: sample n is the n-th actuator command, which the
boat holds until the next one (a zero-order hold, as the paper's testbed has
it), and the measurements are taken at the same instants. A measurement a log
does not have is NaN (an RPM sensor, say); a sample whose measurement is
missing is left out of the fits that need it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]

CHUNK_S = 10.0  # the held-out split's chunk (held_out_split)
# A grid is uniform when every step is within this fraction of the median step.
GRID_TOLERANCE = 0.05


@dataclass(frozen=True)
class Series:
    """One manoeuvre, sample n at `t_s[n]`, every array the same length.

    nozzle, bucket and throttle are the commands as ActuatorCommand means them
    (nozzle -1..1 positive to starboard, bucket 0 up .. 1 down, throttle 0..1);
    yaw_rate_radps is positive turning to starboard; heading_rad unwrapped;
    speed_mps is the speed along the bow (negative astern); rpm the jet shaft.
    `engaged` marks the samples where the autopilot drove the boat (armed, in
    an automatic mode), when the source says; else all True.
    """

    t_s: FloatArray
    nozzle: FloatArray
    bucket: FloatArray
    throttle: FloatArray
    yaw_rate_radps: FloatArray
    heading_rad: FloatArray
    speed_mps: FloatArray
    rpm: FloatArray
    engaged: BoolArray
    notes: tuple[str, ...] = field(default=())  # what the source had to leave out, and why

    def __post_init__(self) -> None:
        n = self.t_s.size
        for name in ARRAYS:
            value = getattr(self, name)
            if not isinstance(value, np.ndarray) or value.ndim != 1 or value.size != n:
                raise ValueError(f"Series.{name} must be a 1-D array of {n} samples")
        if n >= 2:
            steps = np.diff(self.t_s)
            median = float(np.median(steps))
            if not (median > 0.0 and np.all(np.abs(steps - median) <= GRID_TOLERANCE * median)):
                raise ValueError("Series.t_s must be a uniform, increasing grid")
        for name in ("t_s", "nozzle", "bucket", "throttle"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"Series.{name} must be finite (commands are always known)")

    @property
    def ts(self) -> float:
        """The grid step [s]."""
        return float(np.median(np.diff(self.t_s))) if self.t_s.size >= 2 else math.nan

    def __len__(self) -> int:
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1] - self.t_s[0]) if self.t_s.size else 0.0

    @property
    def has_rpm(self) -> bool:
        return bool(np.isfinite(self.rpm).mean() > 0.5) if self.t_s.size else False

    @staticmethod
    def from_arrays(
        t_s: npt.ArrayLike,
        *,
        nozzle: npt.ArrayLike,
        throttle: npt.ArrayLike,
        yaw_rate_radps: npt.ArrayLike,
        speed_mps: npt.ArrayLike,
        bucket: npt.ArrayLike | None = None,
        heading_rad: npt.ArrayLike | None = None,
        rpm: npt.ArrayLike | None = None,
        engaged: npt.ArrayLike | None = None,
    ) -> Series:
        """A Series from plain arrays; the optional ones default to 0, NaN or True."""
        t = np.asarray(t_s, dtype=float)
        n = t.size

        def column(value: npt.ArrayLike | None, default: float) -> FloatArray:
            return np.full(n, default) if value is None else np.asarray(value, dtype=float)

        r = np.asarray(yaw_rate_radps, dtype=float)
        if heading_rad is None:
            # The integral of the rate, for a source that has no heading of its own.
            heading = np.concatenate(([0.0], np.cumsum(0.5 * (r[1:] + r[:-1]) * np.diff(t))))
        else:
            heading = np.asarray(heading_rad, dtype=float)
        return Series(
            t_s=t,
            nozzle=np.asarray(nozzle, dtype=float),
            bucket=column(bucket, 0.0),
            throttle=np.asarray(throttle, dtype=float),
            yaw_rate_radps=r,
            heading_rad=heading,
            speed_mps=np.asarray(speed_mps, dtype=float),
            rpm=column(rpm, math.nan),
            engaged=np.ones(n, dtype=bool) if engaged is None else np.asarray(engaged, bool),
        )


ARRAYS = (
    "t_s",
    "nozzle",
    "bucket",
    "throttle",
    "yaw_rate_radps",
    "heading_rad",
    "speed_mps",
    "rpm",
    "engaged",
)


@dataclass(frozen=True)
class Segment:
    """Samples start..stop-1 of a Series: a stretch a model is simulated over in one go."""

    start: int
    stop: int

    def __len__(self) -> int:
        return self.stop - self.start

    def split(self, fraction: float) -> tuple[Segment, Segment]:
        """The first `fraction` of the samples and the rest."""
        cut = self.start + round(fraction * len(self))
        return Segment(self.start, cut), Segment(cut, self.stop)


def runs(mask: BoolArray, min_samples: int) -> list[Segment]:
    """The maximal runs of True in `mask` that are at least `min_samples` long."""
    padded = np.concatenate(([False], mask.astype(bool), [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [
        Segment(int(a), int(b))
        for a, b in zip(edges[::2], edges[1::2], strict=True)
        if b - a >= min_samples
    ]


def held_out_split(
    segments: list[Segment], chunk_samples: int
) -> tuple[list[Segment], list[Segment]]:
    """Segments to fit on and segments held out to validate on.

    Every segment is cut into chunks of `chunk_samples` (a last piece shorter than
    half a chunk joins the one before) and every third chunk is held out: the fit
    and the check then both see each kind of manoeuvre (a speed step, a turn, a
    steady stretch), and the check sees stretches the fit never did.
    """
    chunks: list[Segment] = []
    for segment in segments:
        start = segment.start
        while segment.stop - start >= 1.5 * chunk_samples:
            chunks.append(Segment(start, start + chunk_samples))
            start += chunk_samples
        chunks.append(Segment(start, segment.stop))
    fit = [c for i, c in enumerate(chunks) if i % 3 != 2]
    held = [c for i, c in enumerate(chunks) if i % 3 == 2]
    if not held:  # a single chunk: its first 70 % fits, the rest checks
        fit, held = [], []
        for c in chunks:
            a, b = c.split(0.7)
            fit.append(a)
            held.append(b)
    return fit, held
