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

Why not filterpy: the filter runs inside the autopilot, which runs in lockstep
with the simulator and has about 100 us per 30 ms frame for everything; the
estimator's share is 35 us for 3 predicts, 1.5 heading fusions and the GPS.
filterpy's `ExtendedKalmanFilter.update` measured 18-20 us per call (a matrix
inverse, the Joseph form as four 8x8 products, deep copies of z, x and P) and
its `predict` 8 us (fresh 8x8 arrays and prior copies each call). Here:

- x is a list of 8 Python floats: the mean is touched element by element, which
  is several times faster on floats than on numpy items.
- P is one 8x8 numpy array updated only in place, F and Q are preallocated;
  the predict is two `dot`s into scratch arrays.
- Every measurement is fused as scalar updates with H a unit row e_j (GPS
  position and velocity as two each, which is exact for a diagonal R and
  linear measurements): S is a number, so no inverse, and the gain is the
  column P[:, j] / S.
- The update is the textbook P = P - K S K^T, with K S K^T formed as
  (P H^T)(P H^T)^T / S so that it is exactly symmetric.
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.estimation.attitude import wrap_angle

N, E, VN, VE, YAW, BG, BAX, BAY = range(8)
DIM_X = 8


class NavFilter:
    """The Kalman algebra of the estimator; the caller validates inputs and gates.

    `x` (list of floats) and `P` (8x8 array) are the filter's own: read them, but
    change them only through the methods, which keep P in place (so views of it stay
    valid) and symmetric.
    """

    __slots__ = ("P", "_F", "_FP", "_FT", "_KSKt", "_PHt", "_PHt_col", "_PHt_row", "_P_cols",
                 "_Q", "_dt", "_f", "_qa", "_qba", "_qbg", "_qg", "x")  # fmt: skip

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
            [1e4, 1e4, 1e2, 1e2, math.pi**2, init_gyro_bias_std**2]
            + [init_accel_bias_std**2] * 2
        )
        self._F = np.eye(DIM_X)
        self._f = self._F.reshape(-1)  # a flat view: one index per entry set
        self._FT = self._F.T
        self._FP = np.empty((DIM_X, DIM_X))  # scratch for F P
        self._Q = np.zeros((DIM_X, DIM_X))
        self._dt = math.nan  # the step F's constant entries and Q were filled for
        # Views made once: creating a numpy view costs as much as the arithmetic on it.
        self._P_cols = [self.P[:, j] for j in range(DIM_X)]
        self._PHt = np.empty(DIM_X)  # scratch for P H^T of a scalar update
        self._PHt_col = self._PHt.reshape(DIM_X, 1)
        self._PHt_row = self._PHt.reshape(1, DIM_X)
        self._KSKt = np.empty((DIM_X, DIM_X))

    # --- views -------------------------------------------------------------------------------

    def position_variance_max(self) -> float:
        p = self.P
        return _largest_eigenvalue(p[N, N], p[N, E], p[E, E])

    def velocity_variance_max(self) -> float:
        p = self.P
        return _largest_eigenvalue(p[VN, VN], p[VN, VE], p[VE, VE])

    # --- prediction --------------------------------------------------------------------------

    def _set_step(self, dt: float) -> None:
        """Fill Q and the entries of F that depend on dt alone; IMU steps rarely change."""
        self._dt = dt
        f = self._f
        f[N * DIM_X + VN] = f[E * DIM_X + VE] = dt
        f[YAW * DIM_X + BG] = -dt
        q = self._Q
        qa = self._qa
        # Integrated white acceleration noise: the exact discrete position/velocity block.
        pp, pv, vv = qa * dt**3 / 3.0, qa * dt**2 / 2.0, qa * dt
        q[N, N] = q[E, E] = pp
        q[N, VN] = q[VN, N] = q[E, VE] = q[VE, E] = pv
        q[VN, VN] = q[VE, VE] = vv
        q[YAW, YAW] = self._qg * dt
        q[BG, BG] = self._qbg * dt
        q[BAX, BAX] = q[BAY, BAY] = self._qba * dt

    def predict(self, accel_fwd: float, accel_right: float, yaw_rate: float, dt: float) -> None:
        """Propagate by `dt` seconds with the levelled acceleration and the Euler yaw rate."""
        x = self.x
        yaw = x[YAW]
        c, s = math.cos(yaw), math.sin(yaw)
        af = accel_fwd - x[BAX]
        ar = accel_right - x[BAY]
        an = c * af - s * ar
        ae = s * af + c * ar
        if dt != self._dt:
            self._set_step(dt)
        # F: Jacobian of the propagation at the prior state (identity but for these).
        f = self._f
        f[VN * DIM_X + YAW] = -ae * dt
        f[VE * DIM_X + YAW] = an * dt
        f[VN * DIM_X + BAX] = -c * dt
        f[VN * DIM_X + BAY] = s * dt
        f[VE * DIM_X + BAX] = -s * dt
        f[VE * DIM_X + BAY] = -c * dt
        # P = F P F^T + Q
        np.dot(self._F, self.P, out=self._FP)
        np.dot(self._FP, self._FT, out=self.P)
        np.add(self.P, self._Q, out=self.P)
        # x = f(x, u)
        x[N] += (x[VN] + 0.5 * an * dt) * dt
        x[E] += (x[VE] + 0.5 * ae * dt) * dt
        x[VN] += an * dt
        x[VE] += ae * dt
        x[YAW] = wrap_angle(yaw + (yaw_rate - x[BG]) * dt)

    def inflate(self, dt: float) -> None:
        """Grow the covariance by `dt` of process noise without moving the state (an IMU gap)."""
        self._set_step(dt)
        np.add(self.P, self._Q, out=self.P)

    # --- measurements ------------------------------------------------------------------------

    def position_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        """(y_n, y_e, S_nn, S_ne, S_ee) of a position fix with variance `var` per axis."""
        x, p = self.x, self.P
        return (zn - x[N], ze - x[E], p[N, N] + var, p[N, E], p[E, E] + var)

    def velocity_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        x, p = self.x, self.P
        return (zn - x[VN], ze - x[VE], p[VN, VN] + var, p[VN, VE], p[VE, VE] + var)

    def yaw_innovation(self, z: float, var: float) -> tuple[float, float]:
        """(wrapped y, S) of a heading measurement."""
        return wrap_angle(z - self.x[YAW]), self.P[YAW, YAW] + var

    def _fuse_scalar(self, j: int, y: float, r: float) -> None:
        """Fuse a measurement of state j alone (H = e_j) with innovation y and variance R = r."""
        pht = self._PHt
        np.copyto(pht, self._P_cols[j])  # P H^T
        pht_list = pht.tolist()
        s = pht_list[j] + r  # S = H P H^T + R
        # x = x + K y, K = P H^T / S
        gain = y / s
        x = self.x
        for i in range(DIM_X):
            x[i] += pht_list[i] * gain
        # P = P - K S K^T = P - (P H^T)(P H^T)^T / S
        k_s_kt = np.multiply(self._PHt_col, self._PHt_row, out=self._KSKt)
        np.divide(k_s_kt, s, out=k_s_kt)
        np.subtract(self.P, k_s_kt, out=self.P)

    def fuse_position(self, zn: float, ze: float, var: float) -> None:
        self._fuse_scalar(N, zn - self.x[N], var)
        self._fuse_scalar(E, ze - self.x[E], var)

    def fuse_velocity(self, zn: float, ze: float, var: float) -> None:
        self._fuse_scalar(VN, zn - self.x[VN], var)
        self._fuse_scalar(VE, ze - self.x[VE], var)

    def fuse_yaw(self, z: float, var: float) -> None:
        x = self.x
        self._fuse_scalar(YAW, wrap_angle(z - x[YAW]), var)
        x[YAW] = wrap_angle(x[YAW])

    # --- resets: jump states to a measurement, forgetting their correlations -----------------

    def reset(self, values: dict[int, float], var: float) -> None:
        p = self.P
        for index, value in values.items():
            self.x[index] = value
            p[index, :] = 0.0
            p[:, index] = 0.0
            p[index, index] = var


def _largest_eigenvalue(a: float, b: float, c: float) -> float:
    """Largest eigenvalue of the symmetric matrix [[a, b], [b, c]]."""
    half_diff = 0.5 * (a - c)
    return float(0.5 * (a + c) + math.sqrt(half_diff * half_diff + b * b))
