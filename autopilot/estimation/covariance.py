"""The navigation filter's covariance algebra on its 8x8 P, compiled by numba.

Why compiled, and why here alone: P is touched four to five times per 30 ms
simulator frame (a batched prediction, one or two heading updates, now and then
a GPS fix). As numpy calls on 8x8 arrays each of those costs 2-4 us, nearly all
of it the calls' own overhead (two `dot`s and an `add` for F P F^T + Q, a
`divide` and a BLAS rank-one update for a scalar fusion); inside a whole frame of
the in-process harness they added up to about 50 us of its 250. Compiled, the
prediction costs about 1 us and a scalar fusion 0.3 us, the rest being numba's
call. Everything else of the estimator stays Python: it is scalar code on floats.

The arithmetic is spelled out element by element, in a fixed order, and numba
compiles it without fastmath (no fused multiply-adds, nothing reordered), so the
compiled functions give exactly the bits of the same functions interpreted
(tests/test_estimator_units.py checks it). Without numba (a declared dependency,
but an interpreter it does not support yet is possible) they run interpreted:
the same results, about a hundred times slower.

The state layout is ekf.py's: 0 north, 1 east, 2 vel_north, 3 vel_east, 4 yaw,
5 gyro_bias_z, 6 accel_bias_fwd, 7 accel_bias_right.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; see the module doc
    numba = None  # type: ignore[assignment]

_F = TypeVar("_F", bound=Callable[..., Any])


def _compiled(function: _F) -> _F:
    if numba is None:  # pragma: no cover
        return function
    return numba.njit(cache=True)(function)  # type: ignore[return-value]


N, E, VN, VE, YAW, BG, BAX, BAY = range(8)
DIM_X = 8


@_compiled
def _left_multiply_f(
    src: np.ndarray, dst: np.ndarray,
    dt: float, dvn: float, dve: float, c: float, s: float,
) -> None:  # fmt: skip
    """dst = F src for `propagate`'s F, column by column: each row of F has at most three
    entries off the diagonal. Given transposed views it is dst = src F^T."""
    for m in range(DIM_X):
        for i in range(DIM_X):
            dst[i, m] = src[i, m]
        dst[N, m] += dt * src[VN, m]
        dst[E, m] += dt * src[VE, m]
        dst[YAW, m] -= dt * src[BG, m]
        dst[VN, m] += -dve * src[YAW, m] - c * src[BAX, m] + s * src[BAY, m]
        dst[VE, m] += dvn * src[YAW, m] - s * src[BAX, m] - c * src[BAY, m]


@_compiled
def propagate(
    P: np.ndarray, A: np.ndarray, Q: np.ndarray,
    dt: float, dvn: float, dve: float, c: float, s: float,
) -> None:  # fmt: skip
    """P = F P F^T + Q in place, for the F of a batch of IMU steps (NavFilter._propagate_p):
    the identity but for F[N, VN] = F[E, VE] = dt, F[YAW, BG] = -dt, F[VN, YAW] = -dve,
    F[VE, YAW] = dvn, F[VN, BAX] = -c, F[VN, BAY] = s, F[VE, BAX] = -s, F[VE, BAY] = -c.
    `A` is scratch (8x8), for F P."""
    _left_multiply_f(P, A, dt, dvn, dve, c, s)  # A = F P
    _left_multiply_f(A.T, P.T, dt, dvn, dve, c, s)  # P = A F^T, as P^T = F A^T
    for m in range(DIM_X):
        for j in range(DIM_X):
            P[m, j] += Q[m, j]


@_compiled
def fuse_scalar(P: np.ndarray, j: int, r: float, v: np.ndarray) -> float:
    """The covariance side of fusing a measurement of state `j` alone (H = e_j, R = r).

    Fills `v` = P H^T / sqrt(S), subtracts v v^T from P (K S K^T, exactly symmetric) and
    returns sqrt(S), S = P[j, j] + r: the gain is v / sqrt(S), for the caller's state."""
    root_s = math.sqrt(P[j, j] + r)
    for i in range(DIM_X):
        v[i] = P[i, j] / root_s
    for a in range(DIM_X):
        for b in range(DIM_X):
            P[a, b] -= v[a] * v[b]
    return root_s


def warm() -> None:
    """Compile both functions now, or load them from numba's cache (in
    autopilot/estimation/__pycache__; compiling takes about 1.5 s, loading 0.5-1 s).

    numba does it at a function's first call, which would be the first GPS fix: a live
    autopilot would stall for that long in flight, its IMU failsafe tripping. So the
    filter calls this when it is made, before any sample; `make warm` fills the cache."""
    p, v = np.eye(DIM_X), np.empty(DIM_X)
    propagate(p, np.empty_like(p), np.zeros_like(p), 0.03, 0.0, 0.0, 0.03, 0.0)
    fuse_scalar(p, YAW, 0.01, v)
