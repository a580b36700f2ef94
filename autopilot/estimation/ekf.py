"""The boat's navigation filter: an extended Kalman filter on filterpy.

Why an EKF and not a UKF: the only nonlinearity is the rotation of the body
acceleration by the heading in the prediction, which is smooth and has a
one-line Jacobian; every measurement (GPS position, GPS velocity, magnetometer
heading) is linear in the state. A UKF would cost 2n+1 = 17 sigma-point
propagations per IMU sample for no gain in accuracy, and the predict step runs
at 100 Hz inside a control cycle with a 1 ms budget.

State x (column vector), in the local NED frame:

    0 north_m   1 east_m   2 vel_north_mps   3 vel_east_mps
    4 yaw_rad   5 gyro_bias_z_radps   6 accel_bias_fwd_mps2   7 accel_bias_right_mps2

The IMU is the process input (strapdown dead reckoning), not a measurement:
yaw integrates the gyro's yaw rate minus the bias, velocity integrates the
levelled accelerometer minus its bias rotated by yaw to NED, position
integrates velocity. The yaw rate is therefore an output (gyro minus the
estimated bias), not a state of its own: the gyro measures it directly at
100 Hz, and a state would only be a lagged copy of it.

filterpy's `ExtendedKalmanFilter` holds x, P, F, Q and does the covariance
algebra (P = F P F^T + Q; the Joseph-form update); the nonlinear state
propagation overrides `predict_x`, and F and Q are refilled in place each step
so the hot path allocates little.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from autopilot.estimation.attitude import wrap_angle

N, E, VN, VE, YAW, BG, BAX, BAY = range(8)
DIM_X = 8

_H_POS = np.zeros((2, DIM_X))
_H_POS[0, N] = _H_POS[1, E] = 1.0
_H_VEL = np.zeros((2, DIM_X))
_H_VEL[0, VN] = _H_VEL[1, VE] = 1.0
_H_YAW = np.zeros((1, DIM_X))
_H_YAW[0, YAW] = 1.0


def _constant(h: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def jacobian(_x: np.ndarray) -> np.ndarray:
        return h

    return jacobian


def _linear(h: np.ndarray) -> Callable[[np.ndarray], np.ndarray]:
    def measure(x: np.ndarray) -> np.ndarray:
        return h @ x

    return measure


_POS_J, _POS_H = _constant(_H_POS), _linear(_H_POS)
_VEL_J, _VEL_H = _constant(_H_VEL), _linear(_H_VEL)
_YAW_J, _YAW_H = _constant(_H_YAW), _linear(_H_YAW)
_EYE2 = np.eye(2)


def _angle_residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([[wrap_angle(float(a[0, 0] - b[0, 0]))]])


class _Strapdown(ExtendedKalmanFilter):
    """filterpy's EKF with the boat's nonlinear state propagation."""

    def predict_x(self, u: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> None:
        accel_fwd, accel_right, yaw_rate, dt = u
        x = self.x
        yaw = x[YAW, 0]
        c, s = math.cos(yaw), math.sin(yaw)
        af = accel_fwd - x[BAX, 0]
        ar = accel_right - x[BAY, 0]
        an = c * af - s * ar
        ae = s * af + c * ar
        x[N, 0] += (x[VN, 0] + 0.5 * an * dt) * dt
        x[E, 0] += (x[VE, 0] + 0.5 * ae * dt) * dt
        x[VN, 0] += an * dt
        x[VE, 0] += ae * dt
        x[YAW, 0] = wrap_angle(yaw + (yaw_rate - x[BG, 0]) * dt)


class NavFilter:
    """The Kalman algebra of the estimator; the caller validates inputs and gates."""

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
        self.kf = _Strapdown(dim_x=DIM_X, dim_z=1)
        self.kf.x = np.zeros((DIM_X, 1))
        # Position, velocity and yaw start unknown; they are set from their first measurement.
        self.kf.P = np.diag(
            [1e4, 1e4, 1e2, 1e2, math.pi**2, init_gyro_bias_std**2]
            + [init_accel_bias_std**2] * 2
        )
        self.kf.F = np.eye(DIM_X)
        self.kf.Q = np.zeros((DIM_X, DIM_X))

    # --- views -------------------------------------------------------------------------------

    @property
    def x(self) -> np.ndarray:
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        return self.kf.P

    def position_variance_max(self) -> float:
        return _largest_eigenvalue(self.P[N, N], self.P[N, E], self.P[E, E])

    def velocity_variance_max(self) -> float:
        return _largest_eigenvalue(self.P[VN, VN], self.P[VN, VE], self.P[VE, VE])

    # --- prediction --------------------------------------------------------------------------

    def _fill_q(self, dt: float) -> None:
        q = self.kf.Q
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
        x = self.kf.x
        f = self.kf.F
        yaw = x[YAW, 0]
        c, s = math.cos(yaw), math.sin(yaw)
        af = accel_fwd - x[BAX, 0]
        ar = accel_right - x[BAY, 0]
        an = c * af - s * ar
        ae = s * af + c * ar
        # Jacobian of the propagation at the prior state.
        f[N, VN] = f[E, VE] = dt
        f[VN, YAW] = -ae * dt
        f[VE, YAW] = an * dt
        f[VN, BAX] = -c * dt
        f[VN, BAY] = s * dt
        f[VE, BAX] = -s * dt
        f[VE, BAY] = -c * dt
        f[YAW, BG] = -dt
        self._fill_q(dt)
        self.kf.predict(u=(accel_fwd, accel_right, yaw_rate, dt))

    def inflate(self, dt: float) -> None:
        """Grow the covariance by `dt` of process noise without moving the state (an IMU gap)."""
        self._fill_q(dt)
        self.kf.P = self.kf.P + self.kf.Q

    # --- measurements ------------------------------------------------------------------------

    def position_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        """(y_n, y_e, S_nn, S_ne, S_ee) of a position fix with variance `var` per axis."""
        x, p = self.kf.x, self.kf.P
        return (zn - x[N, 0], ze - x[E, 0], p[N, N] + var, p[N, E], p[E, E] + var)

    def velocity_innovation(self, zn: float, ze: float, var: float) -> tuple[float, ...]:
        x, p = self.kf.x, self.kf.P
        return (zn - x[VN, 0], ze - x[VE, 0], p[VN, VN] + var, p[VN, VE], p[VE, VE] + var)

    def yaw_innovation(self, z: float, var: float) -> tuple[float, float]:
        """(wrapped y, S) of a heading measurement."""
        return wrap_angle(z - self.kf.x[YAW, 0]), self.kf.P[YAW, YAW] + var

    def fuse_position(self, zn: float, ze: float, var: float) -> None:
        self.kf.update(np.array([[zn], [ze]]), _POS_J, _POS_H, _EYE2 * var)

    def fuse_velocity(self, zn: float, ze: float, var: float) -> None:
        self.kf.update(np.array([[zn], [ze]]), _VEL_J, _VEL_H, _EYE2 * var)

    def fuse_yaw(self, z: float, var: float) -> None:
        self.kf.update(
            np.array([[z]]),
            _YAW_J,
            _YAW_H,
            np.array([[var]]),
            residual=_angle_residual,
        )
        self.kf.x[YAW, 0] = wrap_angle(self.kf.x[YAW, 0])

    # --- resets: jump states to a measurement, forgetting their correlations -----------------

    def reset(self, values: dict[int, float], var: float) -> None:
        for index, value in values.items():
            self.kf.x[index, 0] = value
            self.kf.P[index, :] = 0.0
            self.kf.P[:, index] = 0.0
            self.kf.P[index, index] = var


def _largest_eigenvalue(a: float, b: float, c: float) -> float:
    """Largest eigenvalue of the symmetric matrix [[a, b], [b, c]]."""
    half_sum = 0.5 * (a + c)
    return float(half_sum + math.sqrt((0.5 * (a - c)) ** 2 + b * b))
