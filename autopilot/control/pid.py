"""The paper's two digital PID forms, with what a real controller adds.

`PositionalPID` is eq. (30), the block diagram of Fig. 12: three memory
elements hold m[n-1], e[n-1] and e[n-2], and

    m[n] = m[n-1] + (K_pc + K_dc/T_s) e[n]
                  + (K_ic T_s - K_pc - 2 K_dc/T_s) e[n-1]
                  + (K_dc/T_s) e[n-2].

`VelocityPID` is eq. (37), Fig. 13: proportional and derivative act on the
measurement c only, the integral on the error (the backward rectangle of
eq. (11), so it sees the measurement of the previous sample):

    m[n] = m[n-1] + K_ic T_s (R[n] - c[n-1]) - K_pc (c[n] - c[n-1])
                  - (K_dc/T_s) (c[n] - 2 c[n-1] + c[n-2]),

which is eq. (37) with its terms regrouped as differences, so an angle hook
can wrap each of them.

Both keep m[n-1] as the state, so a gain change only changes future
increments (bumpless) and starting from a given output is just setting
m[n-1]. With the derivative filter off (the default) and no limits, the
update is the paper's equation term for term.

Anti-windup differs by form, because their P and D differ:
- velocity form: m[n-1] is the limited output, so the state never leaves the
  limits and the output leaves saturation as soon as the increment changes
  sign. P and D act on the measurement, so a setpoint step gives no kick that
  the limit could distort.
- positional form: P and D act on the error, so a setpoint step kicks. If the
  stored state were the limited output, the clipped part of the kick would come
  back as an opposite swing on the next sample, and a long proportional
  saturation would wind the implied integral *down*. So m[n-1] stays the
  unlimited sum of eq. (30), and the integral is held (conditional
  integration): while the output is limited it takes no step further into the
  limit. The integral therefore stays what the limited output needs, and the
  output leaves saturation within one sample of the error changing sign.

Update cost matters (it runs every tick): plain floats, no allocation.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable

ErrorHook = Callable[[float], float]


def wrap_pi(angle: float) -> float:
    """Wrap an angle to (-pi, pi]."""
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def _check_finite(**values: float) -> None:
    for name, value in values.items():
        if not isinstance(value, int | float) or not math.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value!r}")


class _DiscretePID(ABC):
    """What both forms share: gains, period, limits, the derivative filter, the state."""

    _state_is_output = True  # m[n-1] holds the limited output (see the module doc)

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        ts: float,
        *,
        output_limits: tuple[float | None, float | None] = (None, None),
        derivative_tau_s: float = 0.0,
        error_hook: ErrorHook | None = None,
    ) -> None:
        self._error_hook = error_hook
        self._m1 = 0.0
        self._lo = -math.inf
        self._hi = math.inf
        self.set_output_limits(*output_limits)
        _check_finite(derivative_tau_s=derivative_tau_s)
        if derivative_tau_s < 0.0:
            raise ValueError(f"derivative_tau_s must be >= 0, got {derivative_tau_s}")
        self._tau = derivative_tau_s
        self._kp = self._ki = self._kd = self._ts = 0.0
        self._set_coefficients(kp, ki, kd, ts)
        self._d = 0.0
        self.reset()

    # --- configuration -------------------------------------------------------------------

    @property
    def gains(self) -> tuple[float, float, float]:
        return self._kp, self._ki, self._kd

    @property
    def ts(self) -> float:
        return self._ts

    @property
    def output_limits(self) -> tuple[float, float]:
        return self._lo, self._hi

    def set_gains(self, kp: float, ki: float, kd: float, ts: float | None = None) -> None:
        """Change gains (and the period) at run time; the output stays continuous.

        The stored output m[n-1] is kept, so the next output differs from the
        last by one increment computed with the new gains. The D filter state
        is rescaled with K_dc so that the derivative does not jump either.
        """
        old_kd = self._kd
        self._set_coefficients(kp, ki, kd, self._ts if ts is None else ts)
        if old_kd != 0.0:
            self._d *= self._kd / old_kd
        else:
            self._d = 0.0

    def set_output_limits(self, lo: float | None, hi: float | None) -> None:
        lo_f = -math.inf if lo is None else float(lo)
        hi_f = math.inf if hi is None else float(hi)
        if math.isnan(lo_f) or math.isnan(hi_f) or lo_f >= hi_f:
            raise ValueError(f"output limits must satisfy lo < hi, got ({lo}, {hi})")
        self._lo, self._hi = lo_f, hi_f
        if self._state_is_output:
            self._m1 = min(max(self._m1, lo_f), hi_f)

    def _set_coefficients(self, kp: float, ki: float, kd: float, ts: float) -> None:
        _check_finite(kp=kp, ki=ki, kd=kd, ts=ts)
        if ts <= 0.0:
            raise ValueError(f"sampling period ts must be > 0, got {ts}")
        self._kp, self._ki, self._kd, self._ts = float(kp), float(ki), float(kd), float(ts)
        self._ki_ts = self._ki * self._ts
        self._kd_ts = self._kd / self._ts
        # Eq. (30) coefficients of e[n], e[n-1], e[n-2].
        self._q0 = self._kp + self._kd_ts
        self._q1 = self._ki_ts - self._kp - 2.0 * self._kd_ts
        self._q2 = self._kd_ts
        # First-order filter on D, discretised by backward Euler: D[n] = a D[n-1] + (1-a) D_raw.
        self._alpha = self._tau / (self._tau + self._ts) if self._tau > 0.0 else 0.0

    # --- outputs of the last update ------------------------------------------------------

    @property
    @abstractmethod
    def output(self) -> float:
        """The (limited) output of the last update."""

    @property
    @abstractmethod
    def p_term(self) -> float:
        """The proportional contribution to the last output."""

    @property
    @abstractmethod
    def i_term(self) -> float:
        """The integral contribution to the last output."""

    @property
    def d_term(self) -> float:
        """The derivative contribution to the last output (filtered when the filter is on)."""
        return self._d

    def _limit(self, m: float) -> float:
        if m > self._hi:
            return self._hi
        if m < self._lo:
            return self._lo
        return m

    @abstractmethod
    def reset(
        self, output: float = 0.0, setpoint: float | None = None, measurement: float | None = None
    ) -> None:
        """Clear the memory elements, or start bumplessly from `output`."""

    @abstractmethod
    def update(self, setpoint: float, measurement: float) -> float:
        """One sample: the new (limited) output m[n]."""


class PositionalPID(_DiscretePID):
    """Eq. (29)/(30): the positional form, as the block diagram of Fig. 12."""

    _state_is_output = False

    def reset(
        self, output: float = 0.0, setpoint: float | None = None, measurement: float | None = None
    ) -> None:
        """Clear the memory elements, or start bumplessly from `output`.

        With no setpoint and measurement, e[n-1] = e[n-2] = 0 as the paper's
        causal signals are. With both, the memories hold the present error, so
        the first update adds only the integral increment to `output`.
        """
        _check_finite(output=output)
        e = 0.0
        if setpoint is not None and measurement is not None:
            e = self._error(setpoint, measurement)
        self._m1 = self._limit(float(output))
        self._e1 = self._e2 = e
        self._d = 0.0

    def _error(self, setpoint: float, measurement: float) -> float:
        hook = self._error_hook
        return setpoint - measurement if hook is None else hook(setpoint - measurement)

    def update(self, setpoint: float, measurement: float) -> float:
        hook = self._error_hook
        e = setpoint - measurement if hook is None else hook(setpoint - measurement)
        e1 = self._e1
        di = self._ki_ts * e1  # this sample's integral step: eq. (11) sees e[n-1]
        if self._alpha == 0.0:
            d = self._kd_ts * (e - e1)
            m = self._m1 + self._q0 * e + self._q1 * e1 + self._q2 * self._e2
        else:
            d_prev = self._d
            d = self._alpha * d_prev + (1.0 - self._alpha) * self._kd_ts * (e - e1)
            m = self._m1 + self._kp * (e - e1) + di + (d - d_prev)
        # Conditional integration: while limited, the integral takes no step further
        # into the limit. P and D stay in m[n-1], so a kick that was clipped is not
        # "undone" by an opposite swing on the next sample.
        hi = self._hi
        lo = self._lo
        if m > hi:
            if di > 0.0:
                m -= di
            out = hi if m > hi else m
        elif m < lo:
            if di < 0.0:
                m -= di
            out = lo if m < lo else m
        else:
            out = m
        self._d = d
        self._m1 = m
        self._e2 = e1
        self._e1 = e
        return out

    # The terms are derived on demand rather than stored every tick.

    @property
    def output(self) -> float:
        return min(max(self._m1, self._lo), self._hi)

    @property
    def p_term(self) -> float:
        return self._kp * self._e1

    @property
    def i_term(self) -> float:
        """The integral: the unlimited sum less P and D."""
        return self._m1 - self._kp * self._e1 - self._d


class VelocityPID(_DiscretePID):
    """Eq. (37)/(39): the velocity form, as the block diagram of Fig. 13."""

    def reset(
        self, output: float = 0.0, setpoint: float | None = None, measurement: float | None = None
    ) -> None:
        """Clear the memory elements, or start bumplessly from `output`.

        With a measurement, c[n-1] = c[n-2] = c, so the first update has no
        proportional or derivative kick; without, they are 0 as in the paper.
        (c[n-2] lives on as the D term of the last update, zero here.)
        """
        _check_finite(output=output)
        c = 0.0 if measurement is None else float(measurement)
        self._m1 = self._limit(float(output))
        self._c1 = c
        self._dc = self._d = 0.0

    def update(self, setpoint: float, measurement: float) -> float:
        c1 = self._c1
        hook = self._error_hook
        if hook is None:
            e_int = setpoint - c1
            dc = measurement - c1
        else:
            e_int = hook(setpoint - c1)
            dc = hook(measurement - c1)
        # D is kept as a term, not rebuilt from c[n-2]: with the filter off,
        # d[n] - d[n-1] = -(K_dc/T_s)(c[n] - 2c[n-1] + c[n-2]) exactly as eq. (37).
        d_prev = self._d
        d = -self._kd_ts * dc
        if self._alpha != 0.0:
            d = self._alpha * d_prev + (1.0 - self._alpha) * d
        m = self._m1 + self._ki_ts * e_int - self._kp * dc + d - d_prev
        # The limit is inlined, as in the positional form: a call to _limit would cost a
        # quarter of the update.
        if m > self._hi:
            m = self._hi
        elif m < self._lo:
            m = self._lo
        self._dc = dc
        self._d = d
        self._m1 = m
        self._c1 = measurement
        return m

    @property
    def output(self) -> float:
        return self._m1

    @property
    def p_term(self) -> float:
        return -self._kp * self._dc

    @property
    def i_term(self) -> float:
        """The integral's share: the limited output less P and D."""
        return self._m1 + self._kp * self._dc - self._d


FORM_POSITIONAL = 0
FORM_VELOCITY = 1


def make_pid(
    form: int,
    kp: float,
    ki: float,
    kd: float,
    ts: float,
    *,
    output_limits: tuple[float | None, float | None] = (None, None),
    derivative_tau_s: float = 0.0,
    error_hook: ErrorHook | None = None,
) -> PositionalPID | VelocityPID:
    """A PID of the given form: 0 positional (eq. 30), 1 velocity (eq. 37)."""
    if form == FORM_POSITIONAL:
        cls: type[PositionalPID] | type[VelocityPID] = PositionalPID
    elif form == FORM_VELOCITY:
        cls = VelocityPID
    else:
        raise ValueError(f"PID form must be 0 (positional) or 1 (velocity), got {form!r}")
    return cls(
        kp,
        ki,
        kd,
        ts,
        output_limits=output_limits,
        derivative_tau_s=derivative_tau_s,
        error_hook=error_hook,
    )
