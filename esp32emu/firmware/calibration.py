"""Boot gyro calibration: average the gyro over a window of stillness (SPEC §6).

Any motion during the window restarts it, as on the real board, so a robot that is being
handled at power-on simply takes longer to become ready.
"""

from __future__ import annotations

import math

from esp32emu.boundary import ImuSample

__all__ = ["GyroCalibrator", "ACCEL_MOTION_MPS2"]

#: An accelerometer reading this far from the window's mean counts as motion (being picked up
#: or tilted changes the gravity vector even when the gyro is quiet).
ACCEL_MOTION_MPS2 = 0.5


class GyroCalibrator:
    """Estimates the gyro bias from ``window_ms`` of still samples.

    Args:
        window_ms: stillness needed, in milliseconds.
        motion_dps: a sample further than this from the running mean counts as motion.
    """

    def __init__(self, *, window_ms: int, motion_dps: float) -> None:
        self.window_ms = window_ms
        self.motion_dps = motion_dps
        self.calibrated = False
        self.bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._start_ms: int | None = None
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._acc = [0.0, 0.0, 0.0]

    def restart(self) -> None:
        """Drop the current estimate and start a new window (boot, motion, lost calibration)."""
        self.calibrated = False
        self._start_ms = None
        self._n = 0
        self._sum = [0.0, 0.0, 0.0]
        self._acc = [0.0, 0.0, 0.0]

    def progress(self, now_ms: int) -> float:
        """Fraction of the window done, 0..1."""
        if self.calibrated:
            return 1.0
        if self._start_ms is None or self.window_ms == 0:
            return 0.0
        return min(1.0, (now_ms - self._start_ms) / self.window_ms)

    def update(self, now_ms: int, s: ImuSample) -> bool:
        """Feed one sample; returns True on the sample that completes calibration."""
        if self.calibrated:
            return False
        g = (s.gx, s.gy, s.gz)
        a = (s.ax, s.ay, s.az)
        if not all(math.isfinite(v) for v in (*g, *a)):
            self.restart()
            return False
        if self._n:
            n = self._n
            moved = any(abs(v - m / n) > self.motion_dps for v, m in zip(g, self._sum, strict=True))
            moved = moved or any(abs(v - m / n) > ACCEL_MOTION_MPS2 for v, m in zip(a, self._acc, strict=True))
            if moved:
                self.restart()
        if self._start_ms is None:
            self._start_ms = now_ms
        self._n += 1
        for i in range(3):
            self._sum[i] += g[i]
            self._acc[i] += a[i]
        if now_ms - self._start_ms >= self.window_ms:
            self.bias = (self._sum[0] / self._n, self._sum[1] / self._n, self._sum[2] / self._n)
            self.calibrated = True
            return True
        return False
