"""Balance control: speed loop -> target pitch -> pitch PID -> two motor commands.

The cascade the real board runs:

1. ``drive_speed`` (+/- ``drive_max``) maps linearly to a target wheel speed, ``speed_max_mps``
   at full scale, ramped at ``accel_max_mps2`` (a step would throw the robot backwards hard,
   the non-minimum-phase kick of any balancer). The outer loop turns the speed error and its
   integral (the distance the robot is behind where the set-point would have put it, which is
   what holds it in place at zero set-point) into a target pitch, limited to
   ``max_tilt_deg``. To speed up the robot must first lean forward, so a positive speed error
   asks for forward pitch. The integral only runs while the speed error is within
   ``speed_i_band_mps`` (conditional integration): a set-point change would otherwise bank
   distance and overshoot; ``speed_ff`` carries the steady duty of a cruise speed instead.
2. The inner PD(+I) loop drives the pitch error to zero: leaning forward drives the wheels
   forward under the body. Derivative on the measured pitch rate (no kick on set-point steps).
3. Steering is a differential term: ``drive_steer`` maps to a target yaw rate
   (``yaw_rate_max_dps`` at full scale, + left), feed-forward plus a proportional correction on
   the measured yaw rate; the right wheel gets +, the left -.

Both integrators are clamped (anti-windup) and zeroed by :meth:`BalanceController.reset`,
which the board calls on every arming. An optional gain schedule raises the pitch gains with
speed (``schedule_mps``). Output is the motor frame, clamped to +/- ``motor_max``.

Pure module: no I/O, no clock.
"""

from __future__ import annotations

import math

from esp32emu.config import BalanceConfig

__all__ = ["BalanceController"]


class BalanceController:
    """The balance PID cascade.

    Args:
        gains: the profile's ``[balance]`` table.
        motor_max: motor frames are clamped to +/- this (``motor.max``).
        drive_max: full scale of the drive set-point (``jetson.drive_max``).
    """

    def __init__(self, gains: BalanceConfig, *, motor_max: int, drive_max: int) -> None:
        self.gains = gains
        # The gains as plain attributes: read every tick, and in the compiled build
        # (esp32emu.build) an attribute of this class is a direct load where one of the
        # profile's dataclass is a generic look-up.
        # Pays: read from the profile's dataclass instead, 3.5 k instructions an armed step more (callgrind).
        self._accel_max_mps2 = float(gains.accel_max_mps2)
        self._integral_limit = float(gains.integral_limit)
        self._kd = float(gains.kd)
        self._ki = float(gains.ki)
        self._kp = float(gains.kp)
        self._max_tilt_deg = float(gains.max_tilt_deg)
        self._schedule_mps = float(gains.schedule_mps)
        self._speed_ff = float(gains.speed_ff)
        self._speed_filter_hz = float(gains.speed_filter_hz)
        self._speed_i_band_mps = float(gains.speed_i_band_mps)
        self._speed_ki = float(gains.speed_ki)
        self._speed_kp = float(gains.speed_kp)
        self._speed_max_mps = float(gains.speed_max_mps)
        self._steer_ff = float(gains.steer_ff)
        self._steer_kp = float(gains.steer_kp)
        self._steer_max = float(gains.steer_max)
        self._yaw_rate_max_dps = float(gains.yaw_rate_max_dps)
        self.motor_max = motor_max
        self.drive_max = drive_max
        #: Last target pitch from the speed loop, degrees (for telemetry / tests).
        self.target_pitch_deg = 0.0
        #: Last target speed and yaw rate.
        self.target_speed_mps = 0.0
        self.target_yaw_rate_dps = 0.0
        self._v_f = 0.0
        self._v_ref = 0.0
        self._i_speed = 0.0
        self._i_pitch = 0.0

    def reset(self) -> None:
        """Zero the integrators and filters (on every arming)."""
        self._v_f = 0.0
        self._v_ref = 0.0
        self._i_speed = 0.0
        self._i_pitch = 0.0
        self.target_pitch_deg = 0.0

    def update(
        self,
        pitch_deg: float,
        pitch_rate_dps: float,
        speed_mps: float,
        yaw_rate_dps: float,
        drive_speed: int,
        drive_steer: int,
        dt: float,
    ) -> tuple[int, int]:
        """One control tick; returns the motor frame ``(left, right)``.

        Non-finite inputs (a faulted IMU) give ``(0, 0)`` and leave the state untouched.
        """
        chk = pitch_deg + pitch_rate_dps + speed_mps + yaw_rate_dps
        if chk - chk != 0.0:  # NaN or inf somewhere
            return (0, 0)
        full = float(self.drive_max)
        x = drive_speed / full
        v_cmd = self._speed_max_mps * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        x = drive_steer / full
        r_ref = self._yaw_rate_max_dps * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        v_ref = self._v_ref
        if self._accel_max_mps2 > 0.0:
            lim = self._accel_max_mps2 * dt
            x = v_cmd - v_ref
            v_ref = v_ref + (-lim if x < -lim else (lim if x > lim else x))
        else:
            v_ref = v_cmd
        self._v_ref = v_ref
        self.target_speed_mps = v_ref
        self.target_yaw_rate_dps = r_ref

        v_f = self._v_f
        if self._speed_filter_hz > 0.0:
            w = 2.0 * math.pi * self._speed_filter_hz * dt
            v_f += (speed_mps - v_f) * (w / (1.0 + w))
        else:
            v_f = speed_mps
        self._v_f = v_f
        err_v = v_ref - v_f

        tilt = self._max_tilt_deg
        ki_v = self._speed_ki
        if ki_v > 0.0:
            band = self._speed_i_band_mps
            if band <= 0.0 or -band < err_v < band:
                lim = tilt / ki_v
                x = self._i_speed + err_v * dt
                self._i_speed = -lim if x < -lim else (lim if x > lim else x)
        x = self._speed_kp * err_v + ki_v * self._i_speed
        target = -tilt if x < -tilt else (tilt if x > tilt else x)
        self.target_pitch_deg = target

        err = pitch_deg - target
        u = self._kp * err + self._kd * pitch_rate_dps
        if self._schedule_mps > 0.0:
            u *= 1.0 + abs(v_f) / self._schedule_mps
        u += self._speed_ff * v_ref
        if self._ki > 0.0:
            lim = self._integral_limit / self._ki
            x = self._i_pitch + err * dt
            self._i_pitch = -lim if x < -lim else (lim if x > lim else x)
            u += self._ki * self._i_pitch

        lim = self._steer_max
        x = self._steer_ff * r_ref + self._steer_kp * (r_ref - yaw_rate_dps)
        d = -lim if x < -lim else (lim if x > lim else x)
        m = float(self.motor_max)
        x = u - d
        left = -m if x < -m else (m if x > m else x)
        x = u + d
        right = -m if x < -m else (m if x > m else x)
        return (round(left), round(right))
