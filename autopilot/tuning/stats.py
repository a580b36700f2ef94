"""Goodness of fit and confidence intervals of a least-squares fit.

Variance accounted for (VAF), the usual figure of system identification:
VAF = 100 (1 - var(y - y_model) / var(y)) percent, 100 a perfect fit, 0 no
better than the mean, negative worse.

Confidence intervals come from the Jacobian at the optimum: cov = s^2 (J'J)^-1
with s^2 the residual variance. Residuals of an output-error fit are not
independent (interpolated measurements, unmodelled slow effects), which would
make those intervals too narrow, so the covariance is inflated by the
residuals' integrated autocorrelation 1 + 2 sum rho_k (summed until the first
lag where rho_k is no longer positive): N correlated residuals carry the
information of N / (1 + 2 sum rho_k) independent ones. 95 % is +-1.96 sigma.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.tuning.series import FloatArray

Z95 = 1.959964  # the standard normal's 97.5 % quantile


@dataclass(frozen=True)
class ParameterEstimate:
    value: float
    std: float  # one standard deviation; inf when the data do not determine it

    @property
    def ci95(self) -> tuple[float, float]:
        half = Z95 * self.std
        return self.value - half, self.value + half

    @property
    def half_width95(self) -> float:
        return Z95 * self.std

    @property
    def relative_half_width95(self) -> float:
        """The 95 % half-width as a fraction of the value (inf for a value of 0)."""
        return self.half_width95 / abs(self.value) if self.value != 0.0 else math.inf


def vaf_pct(measured: FloatArray, residual: FloatArray) -> float:
    variance = float(np.var(measured))
    if variance <= 0.0:
        return -math.inf
    return 100.0 * (1.0 - float(np.var(residual)) / variance)


def correlation_inflation(residual: FloatArray, max_lag: int | None = None) -> float:
    """1 + 2 sum rho_k over the leading positive autocorrelations of `residual`."""
    x = residual - np.mean(residual)
    n = x.size
    denominator = float(np.dot(x, x))
    if n < 4 or denominator <= 0.0:
        return 1.0
    max_lag = n // 4 if max_lag is None else min(max_lag, n - 1)
    # All lags at once through the FFT (numpy's correlate is O(n^2)).
    size = 1 << (2 * n - 1).bit_length()
    spectrum = np.fft.rfft(x, size)
    acf = np.fft.irfft(spectrum * np.conj(spectrum), size)[: max_lag + 1] / denominator
    total = 0.0
    for rho in acf[1:]:
        if rho <= 0.0:
            break
        total += float(rho)
    return 1.0 + 2.0 * total


def estimates_from_jacobian(
    params: FloatArray, jacobian: FloatArray, residual: FloatArray
) -> list[ParameterEstimate]:
    """A ParameterEstimate per parameter of a least-squares optimum."""
    n, p = jacobian.shape
    dof = max(n - p, 1)
    s2 = float(np.dot(residual, residual)) / dof * correlation_inflation(residual)
    jtj = jacobian.T @ jacobian
    try:
        # A singular J'J means a parameter the data do not see: its variance is infinite.
        if np.linalg.cond(jtj) > 1e14:
            raise np.linalg.LinAlgError("ill-conditioned")
        variances = np.diag(np.linalg.inv(jtj)) * s2
    except np.linalg.LinAlgError:
        return [ParameterEstimate(float(v), math.inf) for v in params]
    return [
        ParameterEstimate(float(v), math.sqrt(var) if var >= 0.0 else math.inf)
        for v, var in zip(params, variances, strict=True)
    ]
