"""Innovation gating: the normalised innovation squared against a chi-square threshold.

A measurement whose innovation y is improbable under its predicted covariance
S = H P H^T + R (NIS = y^T S^-1 y above the threshold) is rejected. Rejections
in a row are counted so that the caller can break a lock-out: when the filter
itself has drifted (after a long outage, or a GPS that jumped and stayed), every
honest measurement looks like an outlier, and only a reset brings it back.
"""

from __future__ import annotations

from dataclasses import dataclass


def nis_1d(y: float, s: float) -> float:
    """y^2 / s for a scalar innovation y with variance s."""
    return y * y / s


def nis_2d(y0: float, y1: float, s00: float, s01: float, s11: float) -> float:
    """y^T S^-1 y for a 2-vector innovation and a symmetric 2x2 S, in closed form."""
    det = s00 * s11 - s01 * s01
    return (y0 * y0 * s11 - 2.0 * y0 * y1 * s01 + y1 * y1 * s00) / det


@dataclass(slots=True)
class Gate:
    """One measurement channel's gate: threshold, last test ratio, rejections in a row."""

    name: str
    threshold: float
    reset_after: int
    consecutive_rejections: int = 0
    test_ratio: float = 0.0  # NIS / threshold of the last test: above 1 is a rejection

    def test(self, nis: float) -> str | None:
        """None when the innovation passes, else the reason it was rejected."""
        self.test_ratio = nis / self.threshold
        if nis <= self.threshold:
            self.consecutive_rejections = 0
            return None
        self.consecutive_rejections += 1
        return f"{self.name} rejected: innovation {nis:.1f} > {self.threshold:.1f}"

    @property
    def locked_out(self) -> bool:
        """True when enough rejections in a row call for a reset to the measurement."""
        return self.consecutive_rejections >= self.reset_after

    def clear(self) -> None:
        self.consecutive_rejections = 0
