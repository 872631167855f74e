"""Profile sections as frozen dataclasses, with the allowed range of every value.

Each section of a profile TOML file maps to one dataclass below. A field's metadata says what
values it accepts (``range`` for numbers, ``choices`` for strings, ``max_chars`` for free text,
which is also one line of printable ASCII); ``profile.py`` validates a
file against these declarations, so the error for a bad value can name the key, the value and
the allowed range without any section-specific code.
"""

from __future__ import annotations

import dataclasses
import reprlib
from dataclasses import dataclass, field
from typing import Any, Literal, get_args

from esp32emu.firmware.crsf import RC_MAX_US, RC_MIN_US

__all__ = [
    "BootConfig",
    "BalanceConfig",
    "BatteryConfig",
    "EscConfig",
    "FloorConfig",
    "EstopConfig",
    "FirmwareConfig",
    "ImuConfig",
    "JetsonConfig",
    "ModeConfig",
    "MotorConfig",
    "RcConfig",
    "RobotConfig",
    "SafetyConfig",
    "SerialConfig",
    "SupportConfig",
    "TelemetryConfig",
    "SECTIONS",
    "MAX_TEXT_CHARS",
    "MAX_DESCRIPTION_CHARS",
]


# Pays: the generated repr, == and hash instead cost 25 M instructions (7.5 %) of the daemon's start-up (callgrind).
class FieldwiseMethods:
    """``repr``, ``==`` and ``hash`` of a dataclass, written once instead of generated per class.

    ``@dataclass`` compiles every method it writes, a quarter of a millisecond each, and the
    daemon builds every section class below before it can print its port. A section declared
    ``@dataclass(frozen=True, slots=True, repr=False, eq=False)`` on this base keeps the
    generated ``__init__`` and frozen ``__setattr__``/``__delattr__`` and takes these three,
    which behave as the generated ones do: the same repr text, equality of same-class instances
    field by field (``NotImplemented`` otherwise), and the hash of the fields' tuple.
    """

    __slots__ = ()

    @reprlib.recursive_repr()
    def __repr__(self) -> str:
        names = _field_names(type(self))[0]
        return f"{type(self).__qualname__}({', '.join(f'{n}={getattr(self, n)!r}' for n in names)})"

    def __eq__(self, other: object) -> bool:
        if other is self:
            return True
        if other.__class__ is not self.__class__:
            return NotImplemented
        names = _field_names(type(self))[1]
        return tuple(getattr(self, n) for n in names) == tuple(getattr(other, n) for n in names)

    def __hash__(self) -> int:
        return hash(tuple(getattr(self, n) for n in _field_names(type(self))[2]))


#: Class -> the names its repr, == and hash use (in declaration order), found on first use.
_FIELD_NAMES: dict[type, tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]] = {}


def _field_names(cls: type) -> tuple[tuple[str, ...], tuple[str, ...], tuple[str, ...]]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        fields = dataclasses.fields(cls)
        names = (
            tuple(f.name for f in fields if f.repr),
            tuple(f.name for f in fields if f.compare),
            tuple(f.name for f in fields if (f.compare if f.hash is None else f.hash)),
        )
        _FIELD_NAMES[cls] = names
    return names


def _num(default: float | int, lo: float, hi: float, doc: str) -> Any:
    return field(default=default, metadata={"range": (lo, hi), "doc": doc})


def _world(default: float | int, lo: float, hi: float, unit: str, doc: str, source: str) -> Any:
    """A number of the realistic world: also its unit and where its realistic value comes from.

    Its default turns the effect off, so a profile that does not name it behaves bit for bit
    as before; ``docs/physical.md`` tabulates these with their unit and source.
    """
    return field(default=default, metadata={"range": (lo, hi), "doc": doc, "unit": unit, "source": source})


def _choice(default: str, choices: Any, doc: str) -> Any:
    """A string field whose allowed values are those of the ``Literal`` type ``choices``."""
    allowed = get_args(choices)
    assert default in allowed, (default, allowed)
    return field(default=default, metadata={"choices": allowed, "doc": doc})


#: The choice fields' vocabularies: the field's type and its allowed values, written once.
SerialKind = Literal["ch343", "usb_cdc"]
DialectName = Literal["json", "template"]
TimeoutAction = Literal["zero_drive", "cut", "disarm"]
Ch5OffAction = Literal["kill", "disarm"]
FailsafeAction = Literal["disarm", "ignore_if_jetson_armed"]
AttitudeFilter = Literal["complementary", "kalman"]
Integrator = Literal["rk2", "rk4"]
BatteryCurve = Literal["liion", "flat"]
FlashMode = Literal["QIO", "QOUT", "DIO", "DOUT", "OPI"]


def _flag(default: bool, doc: str) -> Any:
    return field(default=default, metadata={"doc": doc})


#: Longest value of a free-text profile field (``firmware.version``, ``boot.*``, ``name``).
#: These are printed into lines on the wire (boot event, ROM banner); a real build's strings
#: are a few dozen characters, and a bound keeps a typo from filling every boot with junk.
MAX_TEXT_CHARS = 64
#: Longest profile ``description`` (one line in ``esp32emu profiles``, never on the wire).
MAX_DESCRIPTION_CHARS = 256


def _text(default: str, doc: str, max_chars: int = MAX_TEXT_CHARS) -> Any:
    """A free-text string field: one line of printable ASCII, at most ``max_chars`` long.

    The board prints these verbatim inside its own lines, so a ``\\n`` or ``\\r`` in one would
    let a profile forge whole lines on the wire (a fake ``{"ev":"armed"}`` after a reset);
    ``profile.py`` refuses such a value at load, naming the key.
    """
    assert len(default) <= max_chars and default.isascii() and default.isprintable(), default
    return field(default=default, metadata={"doc": doc, "max_chars": max_chars})


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class SerialConfig(FieldwiseMethods):
    """The USB serial link to the Jetson (SPEC §2)."""

    kind: SerialKind = _choice("ch343", SerialKind, "USB-UART bridge or native USB CDC")
    baud: int = _num(115200, 300, 4_000_000, "UART baud rate of the CH343 bridge")
    enforce_baud: bool = _flag(True, "a client at another termios baud reads and writes garbage")
    pace: bool = _flag(False, "CH343: limit throughput to baud/10 bytes/s each way (usb_cdc: never paced)")
    reset_on_open: bool = _flag(False, "opening the port resets the board (DTR/RTS auto-reset), 50 ms after the open")
    max_line: int = _num(64, 8, 4096, "longest accepted command line in bytes")
    enumeration_ms: int = _num(800, 0, 30_000, "USB CDC: time for the port to come back after a reset")
    hangup_ms: int = _num(1000, 0, 60_000, "hangup fault: time before the port comes back")
    tx_buffer: int = _num(
        4096,
        64,
        1_048_576,
        "firmware TX buffer in bytes; on a paced line a line that does not fit is dropped",
    )
    clear_partial_on_open: bool = _flag(
        False,
        "forget a half-typed command line when a new client opens (a real UART keeps it; for CI)",
    )
    err_max_per_s: int = _num(
        20,
        0,
        100_000,
        "at most this many err events a second on the wire; the rest are counted and reported "
        "in a periodic err event with a suppressed count (0: no limit)",
    )


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class FirmwareConfig(FieldwiseMethods):
    """Fixed-rate loops of the firmware (SPEC §5)."""

    control_hz: int = _num(1000, 100, 10_000, "IMU, filter and safety loop rate")
    motor_hz: int = _num(50, 1, 1000, "motor frame rate")
    stall_halt_ms: int = _num(
        100,
        10,
        60_000,
        "a host this much later than it meant to run the board halts it (clock paused) instead of catching up",
    )
    version: str = _text("esp32emu-balance 1.0.0", "firmware version reported in the boot event")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class TelemetryConfig(FieldwiseMethods):
    """Telemetry stream (SPEC §4)."""

    hz: int = _num(50, 0, 1000, "telemetry lines per second (0: none)")
    dialect: DialectName = _choice(
        "json", DialectName, "wire format of board output (template: see the [dialect] table)"
    )


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class JetsonConfig(FieldwiseMethods):
    """The Jetson command link (SPEC §3, §5, §9)."""

    heartbeat_timeout_ms: int = _num(500, 1, 60_000, "link inactive after this long without H or C")
    drive_timeout_ms: int = _num(200, 1, 60_000, "a C older than this counts as zero drive")
    drive_max: int = _num(1000, 1, 100_000, "C arguments are clamped to +/- this")
    timeout_action: TimeoutAction = _choice("zero_drive", TimeoutAction, "what a Jetson link timeout does")
    arm_allowed: bool = _flag(True, "false: 'A' is refused with why rc_required (legacy)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class SafetyConfig(FieldwiseMethods):
    """Arming gates (SPEC §5)."""

    arm_tilt_deg: float = _num(10.0, 0.0, 90.0, "arming needs |pitch| and |roll| at most this")
    tilt_fault_deg: float = _num(35.0, 1.0, 90.0, "armed |pitch| beyond this cuts the motors")
    arm_hold_ms: int = _num(500, 0, 60_000, "arming hold before motors enable")
    imu_stuck_ms: int = _num(50, 0, 10_000, "identical IMU samples this long are an IMU fault (0: off)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class EstopConfig(FieldwiseMethods):
    """Emergency stop (SPEC §5, §9)."""

    disarms: bool = _flag(True, "E also disarms (false: cut and latch, state kept)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class RcConfig(FieldwiseMethods):
    """ELRS / CRSF receiver (SPEC §5, §7, §9)."""

    frame_hz: int = _num(150, 1, 1000, "CRSF frame rate while the link is up")
    failsafe_ms: int = _num(500, 1, 60_000, "RC lost after this long without a frame")
    ch5_on_us: int = _num(1500, RC_MIN_US, RC_MAX_US, "CH5 is ON above this")
    ch5_off_action: Ch5OffAction = _choice("kill", Ch5OffAction, "what a CH5 falling edge does")
    failsafe_action: FailsafeAction = _choice("disarm", FailsafeAction, "what an RC failsafe does")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class ModeConfig(FieldwiseMethods):
    """RC / Jetson blend (SPEC §5)."""

    rc_below_us: int = _num(1300, RC_MIN_US, RC_MAX_US, "CH6 below this selects RC mode")
    auto_above_us: int = _num(1700, RC_MIN_US, RC_MAX_US, "CH6 above this selects AUTO mode")
    assist_steer_rc_weight: float = _num(0.5, 0.0, 1.0, "ASSIST: share of steer from the RC stick")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class MotorConfig(FieldwiseMethods):
    """Motor frames (SPEC §5)."""

    max: int = _num(1000, 1, 100_000, "motor frame values are clamped to +/- this")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class ImuConfig(FieldwiseMethods):
    """IMU sensor model and the firmware's use of it (SPEC §6).

    Noise figures are of the order of an MPU6050/ICM-42688-class MEMS IMU sampled at 1 kHz
    behind its digital low-pass filter.
    """

    cal_ms: int = _num(1000, 0, 60_000, "boot gyro calibration needs this long of stillness")
    cal_motion_dps: float = _num(3.0, 0.01, 1000.0, "gyro rate that counts as motion during calibration")
    alpha: float = _num(0.9995, 0.0, 1.0, "complementary filter weight of the gyro")
    filter: AttitudeFilter = _choice("complementary", AttitudeFilter, "attitude filter")
    gyro_noise_dps: float = _num(0.05, 0.0, 100.0, "gyro white noise, 1 sigma, deg/s")
    accel_noise_mps2: float = _num(0.05, 0.0, 100.0, "accelerometer white noise, 1 sigma, m/s^2")
    gyro_bias_dps: float = _num(0.5, 0.0, 100.0, "per-boot gyro bias, 1 sigma, deg/s")
    gyro_drift_dps_per_s: float = _num(0.0, 0.0, 10.0, "gyro bias random walk, deg/s per sqrt(s)")
    gyro_noise_density: float = _world(
        0.0,
        0.0,
        10.0,
        "deg/s/sqrt(Hz)",
        "gyro white noise as a density (0: gyro_noise_dps is used); 1 sigma a sample = density * sqrt(control_hz / 2)",
        "MPU-6050 datasheet (PS-MPU-6000A 6.1): rate noise spectral density 0.005 deg/s/sqrt(Hz)",
    )
    gyro_bias_instability_dps: float = _world(
        0.0,
        0.0,
        100.0,
        "deg/s",
        "1 sigma of a slowly wandering gyro bias (first-order Gauss-Markov, gyro_bias_tau_s) after calibration",
        "MEMS gyros of the MPU-6050 class: in-run bias instability of a few hundredths of a deg/s (Allan deviation)",
    )
    gyro_bias_tau_s: float = _world(
        100.0,
        0.1,
        100_000.0,
        "s",
        "correlation time of that wandering bias",
        "the Allan deviation minimum of consumer MEMS gyros lies at 10-1000 s",
    )
    accel_bias_mps2: float = _world(
        0.0,
        0.0,
        10.0,
        "m/s^2",
        "per-power-on accelerometer offset on each axis, 1 sigma (the board does not calibrate it away)",
        "MPU-6050 datasheet 6.2: zero-g output +/-50 mg on X and Y, +/-80 mg on Z",
    )
    mount_pitch_deg: float = _world(
        0.0,
        -10.0,
        10.0,
        "deg",
        "IMU mounted tilted forward by this against the body (the board reads it as a standing pitch offset)",
        "a hand-mounted board on a frame: within 1-3 deg",
    )
    mount_roll_deg: float = _world(
        0.0,
        -10.0,
        10.0,
        "deg",
        "IMU mounted rolled left side up by this against the body",
        "a hand-mounted board on a frame: within 1-3 deg",
    )
    kalman_q_angle: float = _num(0.000125, 0.0, 1000.0, "Kalman: pitch angle process noise, deg^2/s")
    kalman_q_bias: float = _num(0.0001, 0.0, 1000.0, "Kalman: gyro bias process noise, (deg/s)^2/s")
    kalman_r_angle: float = _num(0.5, 1e-9, 1000.0, "Kalman: accelerometer pitch measurement noise, deg^2")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class RobotConfig(FieldwiseMethods):
    """Physical parameters of the robot (SPEC §6).

    Defaults describe a hoverboard-wheel balance base carrying a Jetson: two 6.5-inch hoverboard
    hub motors (direct drive), a 6S/7S ~24 V pack, an aluminium frame. The profile's ``[robot]``
    table says where each number comes from.
    """

    body_mass_kg: float = _num(8.0, 0.1, 500.0, "mass of the body above the axle")
    com_height_m: float = _num(0.30, 0.01, 5.0, "axle to body centre of mass")
    body_pitch_inertia_kgm2: float = _num(0.20, 0.0, 500.0, "body inertia about its CoM, pitch axis")
    body_roll_inertia_kgm2: float = _num(0.25, 0.0, 500.0, "body inertia about its CoM, roll axis")
    body_yaw_inertia_kgm2: float = _num(0.15, 0.0, 500.0, "body inertia about its CoM, yaw axis")
    wheel_radius_m: float = _num(0.0825, 0.005, 2.0, "wheel radius (6.5 inch tyre)")
    wheel_mass_kg: float = _num(2.8, 0.0, 100.0, "mass of one wheel (whole hub motor, moves with the axle)")
    wheel_inertia_kgm2: float = _num(0.008, 0.0, 10.0, "spin inertia of one wheel (rotor, magnets, tyre)")
    track_m: float = _num(0.48, 0.05, 5.0, "distance between the two wheels' contact points")
    motor_ke_vs: float = _num(0.52, 0.001, 100.0, "motor back-EMF constant, V per rad/s (at the motor)")
    motor_kt_nm_a: float = _num(0.52, 0.001, 100.0, "motor torque constant, N*m per A (at the motor)")
    motor_r_ohm: float = _num(0.25, 0.001, 100.0, "motor winding resistance seen by the ESC")
    motor_i_max_a: float = _num(15.0, 0.1, 1000.0, "ESC phase current limit")
    gear_ratio: float = _num(1.0, 0.01, 1000.0, "motor turns per wheel turn (1: hub motor)")
    bearing_friction_nms: float = _num(0.02, 0.0, 100.0, "viscous wheel bearing friction, N*m per rad/s")
    rolling_resistance: float = _num(0.015, 0.0, 1.0, "tyre rolling resistance coefficient")
    yaw_friction_nms: float = _num(0.5, 0.0, 1000.0, "tyre scrub when turning, N*m per rad/s of yaw")
    fall_limit_deg: float = _num(75.0, 5.0, 180.0, "pitch at which the frame lies on the ground (180: none)")
    ground_friction: float = _num(0.6, 0.0, 5.0, "friction coefficient of a fallen frame on the floor")
    esc_zero_coasts: bool = _flag(True, "a zero command releases the motor (free-wheel), not a short brake")
    battery_v: float = _num(25.2, 1.0, 100.0, "battery open-circuit voltage")
    battery_r_ohm: float = _num(0.08, 0.0, 10.0, "battery internal resistance")
    imu_height_m: float = _num(0.15, -1.0, 5.0, "IMU height above the axle (it feels pitch accelerations)")
    hall_counts_per_turn: int = _world(
        0,
        0,
        100_000,
        "counts/turn",
        "wheel odometry from Hall edges: the ESC reports the speed of the last count period "
        "(0: a continuous, exact speed)",
        "ODrive hoverboard guide: 15 pole pairs, 6 Hall states each = 90 counts a turn (5.8 mm at 6.5 inch)",
    )
    integrator: Integrator = _choice("rk2", Integrator, "fixed-step integrator: midpoint or classic RK4")
    substep_hz: int = _num(1000, 100, 100_000, "physics integration rate (at least control_hz)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class BalanceConfig(FieldwiseMethods):
    """Balance controller gains (SPEC §6): speed loop -> target pitch -> pitch PID -> motors."""

    kp: float = _num(28.0, 0.0, 100_000.0, "pitch proportional gain, motor units per degree")
    ki: float = _num(0.0, 0.0, 100_000.0, "pitch integral gain, motor units per degree-second")
    kd: float = _num(5.3, 0.0, 100_000.0, "pitch rate gain, motor units per deg/s")
    speed_max_mps: float = _num(1.0, 0.0, 20.0, "target wheel speed at drive_speed = +drive_max")
    speed_kp: float = _num(32.0, 0.0, 1000.0, "speed loop: degrees of target pitch per m/s of speed error")
    speed_ki: float = _num(9.0, 0.0, 1000.0, "speed loop: degrees of target pitch per metre behind")
    accel_max_mps2: float = _num(1.2, 0.0, 100.0, "ramp of the target speed, m/s^2 (0: steps)")
    speed_i_band_mps: float = _num(0.1, 0.0, 100.0, "speed integral only runs within this error (0: always)")
    speed_ff: float = _num(250.0, -100_000.0, 100_000.0, "motor units per m/s of target speed (back-EMF)")
    speed_filter_hz: float = _num(0.0, 0.0, 1000.0, "low-pass on measured speed (0: none)")
    max_tilt_deg: float = _num(10.0, 0.0, 45.0, "limit of the target pitch the speed loop may ask for")
    integral_limit: float = _num(300.0, 0.0, 100_000.0, "anti-windup limit of the pitch integral term")
    yaw_rate_max_dps: float = _num(90.0, 0.0, 2000.0, "target yaw rate at drive_steer = +drive_max, + left")
    steer_kp: float = _num(2.0, 0.0, 100_000.0, "motor units per deg/s of yaw rate error")
    steer_ff: float = _num(1.05, 0.0, 100_000.0, "motor units per deg/s of target yaw rate")
    steer_max: float = _num(300.0, 0.0, 100_000.0, "limit of the differential steering term, motor units")
    schedule_mps: float = _num(0.0, 0.0, 100.0, "gain schedule: pitch gains +100 % per this speed (0: off)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class EscConfig(FieldwiseMethods):
    """The hoverboard ESC between the board's motor frames and the wheels (all off by default).

    Modelled on the EFeru hoverboard FOC firmware's input path: every ``loop_ms`` the ESC takes
    the last command that has arrived, rate-limits it, low-passes it, and below the deadband
    releases the bridge; past the low-voltage cut-off it stops the motors for good.
    """

    delay_ms: float = _world(
        0.0,
        0.0,
        1000.0,
        "ms",
        "transport delay of a motor frame from the board to the ESC acting on it",
        "EFeru hoverboard-firmware-hack-FOC issue #355: 10-150 ms end to end over USART",
    )
    loop_ms: float = _world(
        5.0,
        1.0,
        100.0,
        "ms",
        "the ESC's input loop period: rate limit and filter act once a loop",
        "EFeru Inc/config.h: DELAY_IN_MAIN_LOOP 5",
    )
    rate_per_loop: float = _world(
        0.0,
        0.0,
        100_000.0,
        "units/loop",
        "largest change of the command in one loop, motor units (0: no limit)",
        "EFeru Inc/config.h: DEFAULT_RATE 480 = 30.0 units/loop (0 to 1000 in 167 ms)",
    )
    filter: float = _world(
        1.0,
        0.001,
        1.0,
        "1/loop",
        "first-order low-pass weight of the new value each loop (1: no filter)",
        "EFeru Inc/config.h: DEFAULT_FILTER 6553 = 0.1 (time constant 47 ms at 5 ms a loop)",
    )
    deadband: float = _world(
        0.0,
        0.0,
        1000.0,
        "units",
        "commands smaller than this turn no wheel: the bridge is released (motor units)",
        "hub-motor cogging and the ESC's input deadband: a wheel does not turn below 10-30/1000",
    )
    cutoff_v: float = _world(
        0.0,
        0.0,
        100.0,
        "V",
        "the ESC stops its motors for good when the filtered bus voltage falls below this (0: never)",
        "EFeru Inc/config.h: BAT_DEAD 3.37 V a cell (6S here: 20.2 V), bus voltage filtered over 0.5 s",
    )


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class FloorConfig(FieldwiseMethods):
    """The floor under the wheels: slope, roughness, one step, traction (flat and gripping by default)."""

    slope_deg: float = _world(
        0.0,
        -20.0,
        20.0,
        "deg",
        "the floor rises by this toward the start heading (+: driving forward is uphill)",
        "ramps and sloped floors: a few degrees (wheelchair ramps at most 4.8 deg, ADA 1:12)",
    )
    cross_slope_deg: float = _world(
        0.0,
        -20.0,
        20.0,
        "deg",
        "the floor rises by this to the left of the start heading; the body rolls with it (+: left side up)",
        "pavements and yards: 1-2 deg of camber for drainage",
    )
    bump_ns: float = _world(
        0.0,
        0.0,
        100.0,
        "N*s",
        "roughness: 1 sigma of the horizontal impulse each bump gives the axle (0: smooth)",
        "tiles, joints and grit: 0.05-0.2 N*s every 50 ms shake a 14 kg robot as a real floor does",
    )
    bump_hz: float = _world(
        20.0,
        0.0,
        1000.0,
        "1/s",
        "mean rate of those bumps (Poisson, from the floor's own seeded random source)",
        "a joint or grain every few cm at walking speed",
    )
    step_x_m: float = _world(
        0.0,
        -1000.0,
        1000.0,
        "m",
        "a threshold across the floor this far ahead of the start, square to the start heading",
        "a door threshold or a cable cover",
    )
    step_height_m: float = _world(
        0.0,
        0.0,
        0.2,
        "m",
        "its height (0: no step); a wheel hitting it keeps (r - h) / r of its speed and climbs only with "
        "the energy to rise h, else it stops there",
        "door thresholds: 10-20 mm",
    )
    tyre_friction: float = _world(
        0.0,
        0.0,
        5.0,
        "-",
        "tyre-floor friction coefficient: past it the wheels spin or skid against the floor (0: they never slip)",
        "rubber tyres on indoor floors: mu 0.6-0.9 (dry concrete about 0.8, polished tiles about 0.5)",
    )


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class BatteryConfig(FieldwiseMethods):
    """The pack's charge: capacity, state of charge and its voltage curve (never empties by default)."""

    capacity_ah: float = _world(
        0.0,
        0.0,
        1000.0,
        "Ah",
        "charge of the full pack; the state of charge falls with the current the ESCs draw (0: never empties)",
        "hoverboard packs: 10S2P 18650, 4.4 Ah (a small 6S pack here: 2.2 Ah)",
    )
    start_soc: float = _world(
        1.0,
        0.0,
        1.0,
        "-",
        "state of charge at power-on",
        "a charged pack",
    )
    curve: BatteryCurve = field(
        default="liion",
        metadata={
            "choices": get_args(BatteryCurve),
            "doc": "open-circuit voltage against charge: robot.battery_v scaled by a Li-ion cell's curve "
            "(4.2 V full, 3.0 V empty) or flat at robot.battery_v",
            "unit": "-",
            "source": "typical NMC 18650 discharge curve at 0.2 C",
        },
    )


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class SupportConfig(FieldwiseMethods):
    """The operator's hand or stand that holds the robot (SPEC §6)."""

    start_held: bool = _flag(True, "the robot starts held upright")
    start_angle_deg: float = _num(0.0, -90.0, 90.0, "pitch at which the robot starts held")
    release_on_arm: bool = _flag(True, "arming releases the robot")
    hold_rate_dps: float = _num(120.0, 0.0, 100_000.0, "hand speed turning a held robot, deg/s (0: at once)")


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class BootConfig(FieldwiseMethods):
    """What the board prints when it boots."""

    banner: bool = _flag(True, "print the ESP32-S3 ROM boot banner before the boot event")
    idf_version: str = _text("v5.1.2", "ESP-IDF version the bootloader and app log lines name")
    chip_revision: str = _text("v0.2", "silicon revision the bootloader reports")
    flash_size: str = _text("8MB", "SPI flash size the bootloader reports")
    flash_mode: FlashMode = _choice("DIO", FlashMode, "SPI flash mode in the banner")
    compile_time: str = _text("Jan 12 2024 10:00:00", "build time printed by the bootloader and app")


#: Section name in the TOML file -> dataclass.
SECTIONS: dict[str, type] = {
    "serial": SerialConfig,
    "firmware": FirmwareConfig,
    "telemetry": TelemetryConfig,
    "jetson": JetsonConfig,
    "safety": SafetyConfig,
    "estop": EstopConfig,
    "rc": RcConfig,
    "mode": ModeConfig,
    "motor": MotorConfig,
    "imu": ImuConfig,
    "robot": RobotConfig,
    "esc": EscConfig,
    "floor": FloorConfig,
    "battery": BatteryConfig,
    "balance": BalanceConfig,
    "support": SupportConfig,
    "boot": BootConfig,
}
