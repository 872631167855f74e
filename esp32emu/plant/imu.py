"""IMU sensor model: accelerometer and gyro sampled at the control rate.

The accelerometer reports the specific force at the IMU (gravity plus linear and pitch
accelerations) from :attr:`Robot.accel_body`; the gyro reports body rates. On top: white
noise, a per-boot gyro bias (a real MEMS gyro comes up with a different zero-rate offset on
every power-up, which is why the board calibrates at boot), and an optional bias random walk.
Every random number comes from the ``random.Random`` handed in, so a seed reproduces a run.

The realistic world adds (``[imu]`` keys, all off by default): a mounting misalignment that
rotates both sensors against the body, a per-power-on accelerometer offset, a gyro noise given as
the datasheet's density, and a wandering gyro bias (first-order Gauss-Markov) that calibration at
boot cannot remove. These draw from a random source of their own, so the IMU's noise stream, and
with it a default run, is unchanged.

Noise is drawn with numpy (imported on first use, to keep start-up fast) and served as plain
floats, which is much cheaper per sample than six ``random.gauss`` calls. Every block of
:data:`_BLOCK` samples has its own generator, seeded from the board's random source; the block
is drawn in chunks of :data:`_CHUNK` samples as they are needed. numpy's normal draws are
sequential, so the chunks are the block's numbers exactly (a seeded run is unchanged), while the
work a refill puts into one control step is a sixteenth of the block's: drawing and converting
the whole block in one step took 2.4-5 ms (a late telemetry line, a late reply to a command
that arrived then), a chunk takes about 0.2 ms, and a board holds 1536 floats instead of 24576.
"""

from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING, Any, Final

from esp32emu.boundary import ImuSample
from esp32emu.config import ImuConfig

if TYPE_CHECKING:
    from esp32emu.plant.robot import Robot

__all__ = ["Imu", "ImuSample", "preload_noise"]

# Final: the compiled build (esp32emu.build) reads these as constants, not module globals.
# Pays: the hot path's module constants without Final cost 1.8 k instructions an armed step more (callgrind).
_BLOCK: Final = 4096
_CHUNK: Final = 256
_NAN: Final = float("nan")


def preload_noise() -> None:
    """Import numpy's generator now (~0.1-0.3 s), so the first IMU sample does not.

    The real-time daemon calls this once its port is announced and before its clock starts:
    an import inside the first control tick would look like a stalled host. No random number
    is drawn, so a seeded run is unchanged.
    """
    import numpy.random  # noqa: F401


NAN_SAMPLE: Final = ImuSample(_NAN, _NAN, _NAN, _NAN, _NAN, _NAN)


class Imu:
    """A seeded MEMS IMU attached to a :class:`Robot`.

    Fault knobs (plain attributes, set by the fault layer):
        noise_factor: multiplies both white-noise sigmas.
        extra_gyro_bias_dps: added to all three gyro axes (a bias step after calibration, as a
            temperature shift would cause; on the pitch axis it is what the filter must reject).
        stuck: the sensor repeats its last sample.
        nan: every axis reads NaN.

    Args:
        params: the profile's ``[imu]`` table.
        rng: the random source for bias and noise.
    """

    def __init__(
        self,
        params: ImuConfig,
        rng: random.Random,
        *,
        sample_hz: float = 1000.0,
        world_rng: random.Random | None = None,
    ) -> None:
        self.params = params
        # Read every sample: plain attributes are direct loads in the compiled build
        # (esp32emu.build), where the profile's dataclass is a generic look-up.
        # Pays: read from the profile's dataclass instead, 613 instructions a step more (callgrind).
        self._gyro_noise_dps = float(params.gyro_noise_dps)
        self._accel_noise_mps2 = float(params.accel_noise_mps2)
        self._gyro_drift_dps_per_s = float(params.gyro_drift_dps_per_s)
        if params.gyro_noise_density > 0.0:
            self._gyro_noise_dps = params.gyro_noise_density * math.sqrt(0.5 * sample_hz)
        self._mounted = params.mount_pitch_deg != 0.0 or params.mount_roll_deg != 0.0
        self._imperfect = self._mounted or params.accel_bias_mps2 > 0.0 or params.gyro_bias_instability_dps > 0.0
        self._world_rng = world_rng if world_rng is not None else random.Random(0)
        self.accel_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._wander = [0.0, 0.0, 0.0]
        self._rng = rng
        self.noise_factor = 1.0
        self.extra_gyro_bias_dps = 0.0
        self.stuck = False
        self.nan = False
        self._noise: list[float] = []
        self._k = 0
        self._gen: Any = None  # the current block's numpy Generator
        self._block_left = 0  # numbers of the current block not drawn yet
        # The gyro's random-walk drift on each axis, deg/s.
        self._walk_x = self._walk_y = self._walk_z = 0.0
        self._last: ImuSample | None = None
        # Body-frame readings of a robot at rest, reused while the same rest lasts.
        self._rest_token: object | None = None
        self._rest_body = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        self.bias_dps: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.reboot()

    def reboot(self) -> None:
        """Board reset: the gyro comes up with a new zero-rate offset, the drift restarts."""
        sd = self.params.gyro_bias_dps
        g = self._rng.gauss
        self.bias_dps = (g(0.0, sd), g(0.0, sd), g(0.0, sd))
        self._walk_x = self._walk_y = self._walk_z = 0.0
        self._last = None
        sa = self.params.accel_bias_mps2
        if sa > 0.0:
            ga = self._world_rng.gauss
            self.accel_bias_mps2 = (ga(0.0, sa), ga(0.0, sa), ga(0.0, sa))

    def _refill(self) -> None:
        if self._block_left <= 0:
            from numpy.random import default_rng  # lazily: keeps `import esp32emu` fast

            self._gen = default_rng(self._rng.getrandbits(64))
            self._block_left = _BLOCK * 6
        n = min(_CHUNK * 6, self._block_left)
        self._noise = self._gen.standard_normal(n).tolist()
        self._block_left -= n
        self._k = 0

    def sample(self, robot: Robot, dt: float) -> ImuSample:
        """Read the sensor once; ``dt`` is the time since the previous read (bias drift)."""
        if self.nan:
            return NAN_SAMPLE
        if self.stuck and self._last is not None:
            return self._last
        k = self._k
        if k + 6 > len(self._noise):
            self._refill()
            k = 0
        n = self._noise
        self._k = k + 6
        sg = self._gyro_noise_dps * self.noise_factor
        sa = self._accel_noise_mps2 * self.noise_factor
        drift = self._gyro_drift_dps_per_s
        if drift > 0.0 and dt > 0.0:
            sw = drift * math.sqrt(dt)
            g = self._rng.gauss
            self._walk_x += sw * g(0.0, 1.0)
            self._walk_y += sw * g(0.0, 1.0)
            self._walk_z += sw * g(0.0, 1.0)
        # Pays: held, imu_body() each sample costs 123 instructions a step more compiled; moving, 19 less (callgrind).
        token = robot.rest_token
        if token is not None and token is self._rest_token:
            ax, ay, az, wx, wy, wz = self._rest_body
        else:
            body = robot.imu_body()
            ax, ay, az, wx, wy, wz = body
            self._rest_token = token
            self._rest_body = body
        if self._imperfect:
            ax, ay, az, wx, wy, wz = self._imperfections(ax, ay, az, wx, wy, wz, dt)
        bx, by, bz = self.bias_dps
        e = self.extra_gyro_bias_dps
        s = ImuSample(
            ax + sa * n[k],
            ay + sa * n[k + 1],
            az + sa * n[k + 2],
            wx + bx + self._walk_x + e + sg * n[k + 3],
            wy + by + self._walk_y + e + sg * n[k + 4],
            wz + bz + self._walk_z + e + sg * n[k + 5],
        )
        self._last = s
        return s

    def _imperfections(
        self, ax: float, ay: float, az: float, wx: float, wy: float, wz: float, dt: float
    ) -> tuple[float, float, float, float, float, float]:
        """The body's reading as an imperfect IMU gives it: mounted askew, offset, wandering."""
        p = self.params
        if self._mounted:
            cp, sp = math.cos(math.radians(p.mount_pitch_deg)), math.sin(math.radians(p.mount_pitch_deg))
            cr, sr = math.cos(math.radians(p.mount_roll_deg)), math.sin(math.radians(p.mount_roll_deg))
            ax, az = ax * cp - az * sp, ax * sp + az * cp
            wx, wz = wx * cp - wz * sp, wx * sp + wz * cp
            ay, az = ay * cr + az * sr, -ay * sr + az * cr
            wy, wz = wy * cr + wz * sr, -wy * sr + wz * cr
        bx, by, bz = self.accel_bias_mps2
        sigma = p.gyro_bias_instability_dps
        if sigma > 0.0 and dt > 0.0:
            keep = math.exp(-dt / p.gyro_bias_tau_s)
            kick = sigma * math.sqrt(1.0 - keep * keep)
            g = self._world_rng.gauss
            w = self._wander
            for axis in range(3):
                w[axis] = keep * w[axis] + kick * g(0.0, 1.0)
            wx, wy, wz = wx + w[0], wy + w[1], wz + w[2]
        return (ax + bx, ay + by, az + bz, wx, wy, wz)
