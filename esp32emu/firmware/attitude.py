"""Attitude estimation: pitch and roll from the IMU, as the balance board computes them.

Two filters behind one protocol, picked by ``imu.filter``:

* ``complementary`` (the real firmware's): integrate the gyro, pull slowly towards the
  accelerometer's gravity direction with weight ``1 - alpha`` per sample.
* ``kalman``: a two-state (angle, gyro bias) Kalman filter from filterpy for pitch, which also
  estimates the residual gyro bias, so a bias step after calibration does not tilt the
  set-point; roll stays complementary (it is only reported). filterpy pulls in scipy
  (~0.7 s), so it is imported only when a Kalman filter is made, and its small numpy arrays
  cost ~25 us per update (the emulator runs ~15x real time with it, ~70x without).

Which copes with what (tests/unit/test_closed_loop*.py): both keep the robot up with
``imu_noise`` x5; after a 2 deg/s gyro bias step the complementary filter's estimate is 4 deg
off (the robot still balances, the speed loop's integral compensates, after rolling ~0.5 m)
while the Kalman filter learns the bias (0.01 deg error); while driving, the complementary
filter tracks braking and accelerating better.

Both take samples already corrected by the board's boot gyro calibration. A non-finite sample
(a NaN fault) makes the outputs NaN, so the safety logic sees it; the next finite sample
restarts the estimate from the accelerometer.

Pure module: no I/O, no clock; time arrives as ``dt``.
"""

from __future__ import annotations

import math
from typing import Any, Final

from esp32emu.boundary import ImuSample
from esp32emu.config import ImuConfig

__all__ = [
    "AttitudeFilter",
    "ComplementaryFilter",
    "KalmanFilter",
    "accel_pitch_roll",
    "make_attitude_filter",
]

# Final: the compiled build (esp32emu.build) reads these as constants, not module globals.
# Pays: the hot path's module constants without Final cost 1.8 k instructions an armed step more (callgrind).
_DEG: Final = 180.0 / math.pi
_NAN: Final = float("nan")
# Pays: math.atan2 and math.hypot looked up at each call cost 827 instructions a step, compiled (callgrind).
_atan2: Final = math.atan2
_hypot: Final = math.hypot


def accel_pitch_roll(s: ImuSample) -> tuple[float, float]:
    """Pitch and roll in degrees from the accelerometer alone.

    Leaning forward tips the body x axis down, so gravity's reaction (up) shows as negative
    ``ax``: pitch = atan2(-ax, az). Roll + is the left side up: roll = atan2(ay, az).
    """
    return (
        _atan2(-s.ax, _hypot(s.ay, s.az)) * _DEG,
        _atan2(s.ay, s.az) * _DEG,
    )


# Pays: as a Protocol, the board's calls and reads cost 1.1 k instructions a step more, compiled (callgrind).
class AttitudeFilter:
    """What the board needs from an attitude estimator.

    A base class rather than a protocol: the board's 1 kHz call then compiles to a direct call
    in the compiled build (``esp32emu.build``), where a protocol goes through Python's generic
    method lookup.
    """

    def __init__(self) -> None:
        self.pitch_deg = 0.0
        self.roll_deg = 0.0
        self.pitch_rate_dps = 0.0

    def reset(self, pitch_deg: float, roll_deg: float) -> None:
        """Restart the estimate at the given attitude."""
        raise NotImplementedError

    def update(self, s: ImuSample, dt: float) -> None:
        """Fold in one bias-corrected sample taken ``dt`` seconds after the previous one."""
        raise NotImplementedError


class ComplementaryFilter(AttitudeFilter):
    """Gyro integration pulled towards the accelerometer angle with weight ``1 - alpha``.

    The accelerometer time constant is ``dt * alpha / (1 - alpha)``: 2 s at 1 kHz with the
    profile's 0.9995. It has to be long because a balancing robot leans into its own
    accelerations, so while it speeds up or brakes the accelerometer shows almost no tilt; the
    price is that a gyro bias of b deg/s offsets the estimate by 2 b degrees.
    """

    def __init__(self, alpha: float) -> None:
        super().__init__()
        self.alpha = alpha
        self._fresh = True

    def reset(self, pitch_deg: float, roll_deg: float) -> None:
        self.pitch_deg = pitch_deg
        self.roll_deg = roll_deg
        self.pitch_rate_dps = 0.0
        self._fresh = False

    def update(self, s: ImuSample, dt: float) -> None:
        if not s.is_finite():
            self.pitch_deg = self.roll_deg = self.pitch_rate_dps = _NAN
            self._fresh = True
            return
        gy = s.gy
        ap, ar = accel_pitch_roll(s)
        if self._fresh:
            self.reset(ap, ar)
        a = self.alpha
        self.pitch_rate_dps = gy
        self.pitch_deg = a * (self.pitch_deg + gy * dt) + (1.0 - a) * ap
        self.roll_deg = a * (self.roll_deg + s.gx * dt) + (1.0 - a) * ar


class KalmanFilter(AttitudeFilter):
    """Pitch from a filterpy Kalman filter over (angle, gyro bias); roll complementary.

    The gyro drives the prediction (``angle += (gy - bias) dt``), the accelerometer pitch is
    the measurement. Noise parameters come from ``imu.kalman_*``; ``bias_dps`` exposes the
    bias estimate. ``pitch_rate_dps`` is the bias-corrected gyro rate.
    """

    def __init__(self, imu: ImuConfig) -> None:
        import numpy as np
        from filterpy.kalman import KalmanFilter as _KF  # lazily: pulls scipy

        super().__init__()
        # Typed Any: numpy and filterpy are untyped here, and a compiled (mypyc) build keeps
        # only attributes whose types it knows.
        self._np: Any = np
        self._cfg = imu
        kf: Any = _KF(dim_x=2, dim_z=1, dim_u=1)
        kf.H = np.array([[1.0, 0.0]])
        kf.R = np.array([[imu.kalman_r_angle]])
        self._kf = kf
        self._dt = -1.0
        self._roll = ComplementaryFilter(imu.alpha)
        self.bias_dps = 0.0
        self._fresh = True
        self.reset(0.0, 0.0)
        self._fresh = True

    def _set_dt(self, dt: float) -> None:
        np = self._np
        kf = self._kf
        kf.F = np.array([[1.0, -dt], [0.0, 1.0]])
        kf.B = np.array([[dt], [0.0]])
        kf.Q = np.array([[self._cfg.kalman_q_angle * dt, 0.0], [0.0, self._cfg.kalman_q_bias * dt]])
        self._dt = dt

    def reset(self, pitch_deg: float, roll_deg: float) -> None:
        np = self._np
        self._kf.x = np.array([[pitch_deg], [0.0]])
        self._kf.P = np.array([[1.0, 0.0], [0.0, 1.0]])
        self._roll.reset(pitch_deg, roll_deg)
        self.pitch_deg = pitch_deg
        self.roll_deg = roll_deg
        self.pitch_rate_dps = 0.0
        self.bias_dps = 0.0
        self._fresh = False

    def update(self, s: ImuSample, dt: float) -> None:
        if not s.is_finite():
            self.pitch_deg = self.roll_deg = self.pitch_rate_dps = _NAN
            self._fresh = True
            return
        ap, ar = accel_pitch_roll(s)
        if self._fresh:
            self.reset(ap, ar)
        if dt != self._dt:
            self._set_dt(dt)
        kf = self._kf
        kf.predict(u=s.gy)
        kf.update(ap)
        x = kf.x
        self.pitch_deg = float(x[0, 0])
        self.bias_dps = float(x[1, 0])
        self.pitch_rate_dps = s.gy - self.bias_dps
        self._roll.update(s, dt)
        self.roll_deg = self._roll.roll_deg


def make_attitude_filter(imu: ImuConfig) -> AttitudeFilter:
    """The filter the profile asks for (``imu.filter``)."""
    if imu.filter == "kalman":
        return KalmanFilter(imu)
    return ComplementaryFilter(imu.alpha)
