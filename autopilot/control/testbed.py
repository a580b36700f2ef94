"""The paper's testbed (sections 9-11): a digital PID closing the loop on 1/s.

The plant is an integrator behind a zero-order hold, eq. (60):
C(z) = M(z) T_s z^-1 / (1 - z^-1), i.e. c[n] = c[n-1] + T_s m[n-1].

Each loop is computed twice, as the paper verifies it:
- block by block (Fig. 16 for the positional form, Fig. 19 for the velocity
  form), running the `PositionalPID` / `VelocityPID` classes the autopilot
  flies with, so the testbed verifies that code and not a copy of it;
- by the closed-loop difference equations (67) and (72).
The analog reference is the step response of eq. (76) for any gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from autopilot.control.pid import PositionalPID, VelocityPID

ANALOG_GRID_S = 1e-3  # the analog peak is searched on this grid, not only at the samples
# Longer runs are typos, and would not fit in memory (the analog curve is on a 1 ms grid).
MAX_SAMPLES = 1e6
MAX_DURATION_S = 1e4


@dataclass(frozen=True)
class LoopResult:
    block: np.ndarray
    equation: np.ndarray
    poles: np.ndarray
    stable: bool
    peak: float
    peak_time: float
    block_vs_equation_max_abs: float


@dataclass(frozen=True)
class TestbedResult:
    ts: float
    kp: float
    ki: float
    kd: float
    duration: float
    t: np.ndarray
    r: np.ndarray
    analog: np.ndarray  # at the sample instants
    analog_peak: float
    analog_peak_time: float
    positional: LoopResult
    velocity: LoopResult


def check_arguments(kp: float, ki: float, kd: float, ts: float, duration: float) -> None:
    for name, value in (("kp", kp), ("ki", ki), ("kd", kd), ("ts", ts), ("duration", duration)):
        if not np.isfinite(value):
            raise ValueError(f"{name} must be a finite number, got {value}")
    if ts <= 0.0:
        raise ValueError(f"ts must be > 0, got {ts}")
    if duration < ts:
        raise ValueError(f"duration must be at least one sample ({ts} s), got {duration}")
    if duration / ts > MAX_SAMPLES:
        raise ValueError(
            f"duration/ts must be at most {MAX_SAMPLES:.0e} samples, got {duration / ts:.3g}"
        )
    if duration > MAX_DURATION_S:
        raise ValueError(f"duration must be at most {MAX_DURATION_S:g} s, got {duration:g}")
    if kd <= -1.0:
        raise ValueError(f"kd must be > -1 for the analog loop (1 + kd) s^2 to exist, got {kd}")


def sample_count(ts: float, duration: float) -> int:
    """Samples n = 0..round(duration/ts), inclusive."""
    return round(duration / ts) + 1


def simulate_block(
    pid: PositionalPID | VelocityPID, ts: float, n_samples: int, r: float = 1.0
) -> np.ndarray:
    """Close the loop of Fig. 16 / Fig. 19 around `pid`, from rest, for a step r."""
    c = np.empty(n_samples)
    y = 0.0
    for n in range(n_samples):
        c[n] = y
        m = pid.update(r, y)
        y = y + ts * m  # the ZOH integrator: c[n+1] = c[n] + T_s m[n]
    return c


def _denominator(kp: float, ki: float, kd: float, ts: float) -> tuple[float, float, float]:
    """a1, a2, a3 of 1 + a1 z^-1 + a2 z^-2 + a3 z^-3, shared by eq. (66) and (71)."""
    return kp * ts - 2.0 + kd, 1.0 - kp * ts + ki * ts * ts - 2.0 * kd, kd


def equation_positional(
    kp: float, ki: float, kd: float, ts: float, n_samples: int, r: float = 1.0
) -> np.ndarray:
    """Eq. (67): the positional-form loop at the sampling instants."""
    b1, b2, b3 = kp * ts + kd, ki * ts * ts - kp * ts - 2.0 * kd, kd
    a1, a2, a3 = _denominator(kp, ki, kd, ts)
    c = np.zeros(n_samples + 3)  # three leading zeros hold c[-3..-1]
    rr = np.zeros(n_samples + 3)
    rr[3:] = r
    for k in range(3, n_samples + 3):
        c[k] = (
            b1 * rr[k - 1]
            + b2 * rr[k - 2]
            + b3 * rr[k - 3]
            - a1 * c[k - 1]
            - a2 * c[k - 2]
            - a3 * c[k - 3]
        )
    return c[3:]


def equation_velocity(
    kp: float, ki: float, kd: float, ts: float, n_samples: int, r: float = 1.0
) -> np.ndarray:
    """Eq. (72): the velocity-form loop at the sampling instants."""
    b1 = ki * ts * ts
    a1, a2, a3 = _denominator(kp, ki, kd, ts)
    c = np.zeros(n_samples + 3)
    rr = np.zeros(n_samples + 3)
    rr[3:] = r
    for k in range(3, n_samples + 3):
        c[k] = b1 * rr[k - 1] - a1 * c[k - 1] - a2 * c[k - 2] - a3 * c[k - 3]
    return c[3:]


def closed_loop_poles(kp: float, ki: float, kd: float, ts: float) -> np.ndarray:
    """Roots of z^3 + a1 z^2 + a2 z + a3, the characteristic polynomial of both forms."""
    a1, a2, a3 = _denominator(kp, ki, kd, ts)
    return np.roots([1.0, a1, a2, a3])


def analog_step(kp: float, ki: float, kd: float, t: np.ndarray, r: float = 1.0) -> np.ndarray:
    """Step response of eq. (76): (K_dc s^2 + K_pc s + K_ic) / ((1 + K_dc) s^2 + K_pc s + K_ic)."""
    numerator = np.trim_zeros(np.array([kd, kp, ki]), "f")  # a leading 0 upsets scipy
    system = signal.lti(numerator if numerator.size else [0.0], [1.0 + kd, kp, ki])
    _, y = signal.step(system, T=t)
    return r * np.asarray(y)


def _peak(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    k = int(np.argmax(y))
    return float(y[k]), float(t[k])


def _loop(
    pid: PositionalPID | VelocityPID,
    equation: np.ndarray,
    t: np.ndarray,
    kp: float,
    ki: float,
    kd: float,
    ts: float,
) -> LoopResult:
    block = simulate_block(pid, ts, len(t))
    poles = closed_loop_poles(kp, ki, kd, ts)
    peak, peak_time = _peak(t, block)
    return LoopResult(
        block=block,
        equation=equation,
        poles=poles,
        stable=bool(np.all(np.abs(poles) < 1.0)),
        peak=peak,
        peak_time=peak_time,
        block_vs_equation_max_abs=float(np.max(np.abs(block - equation))),
    )


def run(
    ts: float = 0.03, kp: float = 2.0, ki: float = 1.0, kd: float = 0.0, duration: float = 10.0
) -> TestbedResult:
    """The whole testbed for one set of continuous gains and one sampling period."""
    check_arguments(kp, ki, kd, ts, duration)
    n = sample_count(ts, duration)
    t = np.arange(n) * ts
    fine = np.arange(round(t[-1] / ANALOG_GRID_S) + 1) * ANALOG_GRID_S
    analog_fine = analog_step(kp, ki, kd, fine)
    analog_peak, analog_peak_time = _peak(fine, analog_fine)
    positional = _loop(
        PositionalPID(kp, ki, kd, ts), equation_positional(kp, ki, kd, ts, n), t, kp, ki, kd, ts
    )
    velocity = _loop(
        VelocityPID(kp, ki, kd, ts), equation_velocity(kp, ki, kd, ts, n), t, kp, ki, kd, ts
    )
    return TestbedResult(
        ts=ts,
        kp=kp,
        ki=ki,
        kd=kd,
        duration=duration,
        t=t,
        r=np.ones(n),
        analog=analog_step(kp, ki, kd, t),
        analog_peak=analog_peak,
        analog_peak_time=analog_peak_time,
        positional=positional,
        velocity=velocity,
    )


def _finite_or_none(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def to_json_dict(result: TestbedResult) -> dict[str, object]:
    """The testbed's JSON object, as CONTRACT.md lays it out."""

    def loop(lr: LoopResult) -> dict[str, object]:
        return {
            "peak": _finite_or_none(round(lr.peak, 4)),
            "peak_time": round(lr.peak_time, 6),
            "stable": lr.stable,
            "poles": [[float(p.real), float(p.imag)] for p in lr.poles],
            "block_vs_equation_max_abs": _finite_or_none(lr.block_vs_equation_max_abs),
        }

    return {
        "ts": result.ts,
        "kp": result.kp,
        "ki": result.ki,
        "kd": result.kd,
        "duration": result.duration,
        "analog": {
            "peak": round(result.analog_peak, 4),
            "peak_time": round(result.analog_peak_time, 6),
        },
        "positional": loop(result.positional),
        "velocity": loop(result.velocity),
    }


CSV_COLUMNS = (
    "t",
    "r",
    "analog",
    "positional_block",
    "positional_equation",
    "velocity_block",
    "velocity_equation",
)


def write_csv(result: TestbedResult, path: str) -> None:
    columns = np.column_stack(
        [
            result.t,
            result.r,
            result.analog,
            result.positional.block,
            result.positional.equation,
            result.velocity.block,
            result.velocity.equation,
        ]
    )
    with open(path, "w", encoding="utf-8") as f:
        f.write(",".join(CSV_COLUMNS) + "\n")
        for row in columns:
            f.write(",".join(repr(float(v)) for v in row) + "\n")


def plot(result: TestbedResult, path: str) -> None:
    """Figures 21 to 25 of the paper as five panels, and the poles as a sixth."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = result.t
    fig, axes = plt.subplots(3, 2, figsize=(12, 12))
    pos, vel = result.positional, result.velocity
    panels = [
        ("Fig. 21  Continuous-time step response", [(result.analog, "analog", "-")]),
        (
            "Fig. 22  Positional form vs continuous time",
            [(pos.block, "positional (block)", "-"), (result.analog, "analog", "--")],
        ),
        (
            "Fig. 23  Positional: equation (67) vs block",
            [(pos.equation, "equation (67)", "-"), (pos.block, "block (Fig. 16)", ":")],
        ),
        (
            "Fig. 24  Velocity form vs continuous time",
            [(vel.block, "velocity (block)", "-"), (result.analog, "analog", "--")],
        ),
        (
            "Fig. 25  Velocity: equation (72) vs block",
            [(vel.equation, "equation (72)", "-"), (vel.block, "block (Fig. 19)", ":")],
        ),
    ]
    for ax, (title, curves) in zip(axes.flat, panels, strict=False):
        for y, label, style in curves:
            ax.plot(t, y, style, label=label)
        ax.set_title(title)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("c(t)")
        ax.grid(True)
        ax.legend(loc="lower right")
    ax = axes.flat[5]
    circle = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(np.cos(circle), np.sin(circle), "k-", linewidth=0.8, label="unit circle")
    ax.plot(pos.poles.real, pos.poles.imag, "x", markersize=10, label="closed-loop poles")
    ax.set_aspect("equal")
    ax.set_title(
        f"Poles (both forms), T_s = {result.ts:g} s: {'stable' if pos.stable else 'UNSTABLE'}"
    )
    ax.grid(True)
    ax.legend(loc="lower left")
    fig.suptitle(
        f"Testbed: K_pc={result.kp:g}, K_ic={result.ki:g}, K_dc={result.kd:g}, T_s={result.ts:g} s"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
