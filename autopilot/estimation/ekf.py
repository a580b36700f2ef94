"""The boat's navigation filter: an extended Kalman filter, hand-written for its sparsity.

Why an EKF and not a UKF: the only nonlinearity is the rotation of the body
acceleration by the heading in the prediction, which is smooth and has a
one-line Jacobian; every measurement (GPS position, GPS velocity, magnetometer
heading) is linear in the state. A UKF would cost 2n+1 = 17 sigma-point
propagations per IMU sample for no gain in accuracy.

State x, in the local NED frame:

    0 north_m   1 east_m   2 vel_north_mps   3 vel_east_mps
    4 yaw_rad   5 gyro_bias_z_radps   6 accel_bias_fwd_mps2   7 accel_bias_right_mps2

The IMU is the process input (strapdown dead reckoning), not a measurement:
yaw integrates the gyro's yaw rate minus the bias, velocity integrates the
levelled accelerometer minus its bias rotated by yaw to NED, position
integrates velocity. The yaw rate is therefore an output (gyro minus the
estimated bias), not a state of its own: the gyro measures it directly at
100 Hz, and a state would only be a lagged copy of it.

Why not filterpy: the filter runs inside the autopilot, in lockstep with the
simulator, with about 100 us per 30 ms frame for everything, and filterpy's
generic `ExtendedKalmanFilter.predict` costs 8 us and its `update` 18-20 us per
call (fresh 8x8 arrays, an inverse, deep copies), its `kalman.update` of a GPS
fix 50 us; at 100 Hz of prediction, 50 Hz of heading and 5 Hz of GPS that alone
would be 120 us a frame. filterpy's `kalman.update` stays the reference the
updates here are checked against (tests/test_estimator_units.py). So:

- x is a list of 8 Python floats: the mean is touched element by element, which
  is several times faster on floats than on numpy items.
- P is one 8x8 numpy array updated only in place, and Q is built once per step
  length. The algebra on P (the prediction, the scalar updates) is compiled by numba
  in `covariance.py`: as numpy calls on 8x8 arrays it cost 2-4 us a call, nearly all
  of it the calls' overhead.
- The state moves every IMU sample, but the covariance prediction is batched:
  done once for the samples since the last one, when a measurement is about to
  use P or after COVARIANCE_BATCH_MAX samples (see `_propagate_p`). With the
  magnetometer at half the IMU rate this halves the covariance work.
- Every measurement is fused as scalar updates with H a unit row e_j (GPS
  position and velocity as two each, which is exact for a diagonal R and
  linear measurements): S is a number, so no inverse, and the gain is the
  column P[:, j] / S.
- The update is the textbook (not Joseph) P = P - K S K^T, with K S K^T formed as v v^T,
  v = P H^T / sqrt(S), so that it is exactly symmetric, applied in place.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation import covariance
from autopilot.estimation.attitude import wrap_angle

N, E, VN, VE, YAW, BG, BAX, BAY = range(8)
DIM_X = 8


# IMU samples whose covariance prediction may be done as one (a 30 ms simulator frame).
COVARIANCE_BATCH_MAX = 3
_Q_CACHE_SIZE = 16
_ROW = DIM_X  # stride of a row in the flat view of P
# The entries of P behind the reported standard deviations, as indices into its flat view.
_STD_ENTRIES = np.array(
    [
        *(N * _ROW + N, N * _ROW + E, E * _ROW + E),
        *(VN * _ROW + VN, VN * _ROW + VE, VE * _ROW + VE),
        YAW * _ROW + YAW,
    ]
)


class NavFilter:
    """The Kalman algebra of the estimator; the caller validates inputs and gates.

    `x` (list of floats) and `P` (8x8 array) are the filter's own: read them, but
    change them only through the methods, which keep P in place (so views of it stay
    valid) and symmetric.
    """

    __slots__ = (
        "P",
        "_FP",
        "_batch_dt",
        "_batch_q",
        "_p",
        "_pending_c",
        "_pending_dt",
        "_pending_dve",
        "_pending_dvn",
        "_pending_s",
        "_pending_steps",
        "_q_by_dt",
        "_qa",
        "_qba",
        "_qbg",
        "_qg",
        "_v",
        "x",
    )

    def __init__(
        self,
        *,
        accel_noise: float,
        gyro_noise: float,
        gyro_bias_rw: float,
        accel_bias_rw: float,
        init_gyro_bias_std: float,
        init_accel_bias_std: float,
    ) -> None:
        self._qa = accel_noise**2
        self._qg = gyro_noise**2
        self._qbg = gyro_bias_rw**2
        self._qba = accel_bias_rw**2
        self.x = [0.0] * DIM_X
        # Position, velocity and yaw start unknown; they are set from their first measurement.
        self.P = np.diag(
            [1e4, 1e4, 1e2, 1e2, math.pi**2, init_gyro_bias_std**2] + [init_accel_bias_std**2] * 2
        )
        self._FP = np.empty((DIM_X, DIM_X))  # scratch for F P
        self._q_by_dt: dict[float, np.ndarray] = {}
        self._batch_dt = math.nan  # the batch length _batch_q is for
        self._batch_q = self._q(0.0)
        # The IMU steps whose covariance prediction is still to do, and their sums.
        self._pending_steps = 0
        self._pending_dt = self._pending_dvn = self._pending_dve = 0.0
        self._pending_c = self._pending_s = 0.0
        # A view made once: creating a numpy view costs as much as the arithmetic on it.
        self._p = self.P.reshape(-1)  # flat view: one index per entry read
        if not np.shares_memory(self._p, self.P):
            raise RuntimeError("P must be one C-contiguous array for the in-place updates")
        self._v = np.empty(DIM_X)  # scratch for P H^T / sqrt(S) of a scalar update
        covariance.warm()  # compiled or loaded now, not at the first fix (see there)

    # --- views -------------------------------------------------------------------------------

    def stds(self) -> tuple[float, float, float]:
        """(position, velocity, yaw) standard deviations: sqrt of the larger eigenvalue of
        the horizontal position and velocity covariances, and of the yaw variance.

        From P as of its last propagation, which may lag the state by up to
        COVARIANCE_BATCH_MAX - 1 IMU samples: reading must not change the batching.
        """
        nn, ne, ee, vn, vne, ve, yy = self._p[_STD_ENTRIES].tolist()  # floats: cheap math
        return (
            math.sqrt(_largest_eigenvalue(nn, ne, ee)),
            math.sqrt(_largest_eigenvalue(vn, vne, ve)),
            math.sqrt(yy),
        )

    # --- prediction --------------------------------------------------------------------------

    def _q(self, dt: float) -> np.ndarray:
        """Q for a step of `dt` seconds; the steps repeat, so each is built once."""
        q = self._q_by_dt.get(dt)
        if q is not None:
            return q
        if len(self._q_by_dt) >= _Q_CACHE_SIZE:
            self._q_by_dt.clear()
        q = np.zeros((DIM_X, DIM_X))
        qa = self._qa
        # Integrated white acceleration noise: the exact discrete position/velocity block.
        pp, pv, vv = qa * dt**3 / 3.0, qa * dt**2 / 2.0, qa * dt
        q[N, N] = q[E, E] = pp
        q[N, VN] = q[VN, N] = q[E, VE] = q[VE, E] = pv
        q[VN, VN] = q[VE, VE] = vv
        q[YAW, YAW] = self._qg * dt
        q[BG, BG] = self._qbg * dt
        q[BAX, BAX] = q[BAY, BAY] = self._qba * dt
        self._q_by_dt[dt] = q
        return q

    def predict(self, accel_fwd: float, accel_right: float, yaw_rate: float, dt: float) -> None:
        """Propagate by `dt` seconds with the levelled acceleration and the Euler yaw rate.

        The state moves now; the covariance's prediction is batched (see `_propagate_p`).
        """
        x = self.x
        yaw = x[YAW]
        c, s = math.cos(yaw), math.sin(yaw)
        af = accel_fwd - x[BAX]
        ar = accel_right - x[BAY]
        an = c * af - s * ar
        ae = s * af + c * ar
        # What the Jacobian needs, summed over the batch.
        self._pending_dt += dt
        self._pending_dvn += an * dt
        self._pending_dve += ae * dt
        self._pending_c += c * dt
        self._pending_s += s * dt
        self._pending_steps += 1
        # x = f(x, u)
        x[N] += (x[VN] + 0.5 * an * dt) * dt
        x[E] += (x[VE] + 0.5 * ae * dt) * dt
        x[VN] += an * dt
        x[VE] += ae * dt
        yaw += (yaw_rate - x[BG]) * dt
        x[YAW] = yaw if -math.pi < yaw <= math.pi else wrap_angle(yaw)
        if self._pending_steps >= COVARIANCE_BATCH_MAX:
            self._propagate_p()

    def _propagate_p(self) -> None:
        """P = F P F^T + Q over the IMU steps since P was last brought up to date (at least 1).

        F is the Jacobian for the whole batch to first order: I plus the sum of the steps'
        F - I, which is what each step's F holds with the step's velocity change, heading
        cosine and sine summed over the batch. The second-order terms left out are
        products of two steps' increments (~dt^2 * acceleration), as small as those the
        per-step F already leaves out. Q for the batch's total time is exact for the
        integrated white-noise model. Measurements bring P up to date before they use it,
        so the batch is never longer than the gap between two of them or
        COVARIANCE_BATCH_MAX samples, whichever is shorter.
        """
        dt = self._pending_dt
        if dt != self._batch_dt:  # batches mostly repeat their length
            self._batch_dt = dt
            self._batch_q = self._q(dt)
        # P = F P F^T + Q, F the identity but for dt, the velocity change and the heading's
        # cosine and sine summed over the batch (see covariance.propagate).
        covariance.propagate(
            self.P, self._FP, self._batch_q, dt, self._pending_dvn, self._pending_dve,
            self._pending_c, self._pending_s,
        )  # fmt: skip
        self._pending_steps = 0
        self._pending_dt = self._pending_dvn = self._pending_dve = 0.0
        self._pending_c = self._pending_s = 0.0

    def inflate(self, dt: float) -> None:
        """Grow the covariance by `dt` of process noise without moving the state (an IMU gap)."""
        if self._pending_steps:
            self._propagate_p()
        np.add(self.P, self._q(dt), out=self.P)

    # --- measurements ------------------------------------------------------------------------

    def position_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        """(y_n, y_e, S_nn, S_ne, S_ee) of a position fix with variance `var` per axis."""
        if self._pending_steps:
            self._propagate_p()
        x, p = self.x, self.P
        return (zn - x[N], ze - x[E], p[N, N] + var, p[N, E], p[E, E] + var)

    def velocity_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        if self._pending_steps:
            self._propagate_p()
        x, p = self.x, self.P
        return (zn - x[VN], ze - x[VE], p[VN, VN] + var, p[VN, VE], p[VE, VE] + var)

    def yaw_innovation(self, z: float, var: float) -> tuple[float, float]:
        """(wrapped y, S) of a heading measurement."""
        if self._pending_steps:
            self._propagate_p()
        return wrap_angle(z - self.x[YAW]), self.P[YAW, YAW] + var

    def _fuse_scalar(self, j: int, y: float, r: float) -> None:
        """Fuse a measurement of state j alone (H = e_j) with innovation y and variance R = r."""
        if self._pending_steps:
            self._propagate_p()
        # v = P H^T / sqrt(S), so that K = v / sqrt(S); P = P - K S K^T = P - v v^T.
        root_s = covariance.fuse_scalar(self.P, j, r, self._v)
        # x = x + K y
        gain = y / root_s
        x = self.x
        for i, v_i in enumerate(self._v.tolist()):
            x[i] += v_i * gain

    def _fuse_states(self, first: int, z0: float, z1: float, var: float) -> None:
        """Fuse a measurement of states `first` and `first + 1` themselves (a GPS position
        or velocity) whose two errors are independent with variance `var` each: as two
        scalar updates, the second's innovation taken after the first. For a diagonal R
        and a linear measurement that is exactly the joint update."""
        x = self.x
        self._fuse_scalar(first, z0 - x[first], var)
        self._fuse_scalar(first + 1, z1 - x[first + 1], var)

    def fuse_position(self, zn: float, ze: float, var: float) -> None:
        self._fuse_states(N, zn, ze, var)

    def fuse_velocity(self, zn: float, ze: float, var: float) -> None:
        self._fuse_states(VN, zn, ze, var)

    def fuse_position_velocity(
        self, pos: tuple[float, float], pos_var: float, vel: tuple[float, float], vel_var: float
    ) -> None:
        """A fix's position and velocity: the same result as one joint update (their errors
        are independent)."""
        self._fuse_states(N, *pos, pos_var)
        self._fuse_states(VN, *vel, vel_var)

    def fuse_yaw(self, y: float, var: float) -> None:
        """Fuse a heading measurement by its wrapped innovation y (from `yaw_innovation`)."""
        x = self.x
        self._fuse_scalar(YAW, y, var)
        x[YAW] = wrap_angle(x[YAW])

    # --- resets: jump states to a measurement, forgetting their correlations -----------------

    def reset(self, values: dict[int, float], var: float) -> None:
        if self._pending_steps:
            self._propagate_p()
        p = self.P
        for index, value in values.items():
            self.x[index] = value
            p[index, :] = 0.0
            p[:, index] = 0.0
            p[index, index] = var


def _largest_eigenvalue(a: float, b: float, c: float) -> float:
    """Largest eigenvalue of the symmetric matrix [[a, b], [b, c]]."""
    half_diff = 0.5 * (a - c)
    return 0.5 * (a + c) + math.sqrt(half_diff * half_diff + b * b)
