"""Wheeled inverted pendulum with yaw: the robot the balance board drives.

Generalised coordinates are the axle's travel along its heading ``s``, the body pitch ``theta``
(positive leaning forward) and the heading ``psi`` (positive turning left). The equations come
from the Lagrangian of a rigid body on two rolling wheels (no lateral slip), which is the
standard wheeled-inverted-pendulum model::

    T = 1/2 a11 v^2 + M l cos(theta) v theta' + 1/2 a22 theta'^2 + 1/2 J(theta) psi'^2
    V = M g l cos(theta)
    a11 = M + 2 m_w + 2 I_w / r^2,   a22 = I_b + M l^2
    J(theta) = I_zz cos^2 + (I_xx + M l^2) sin^2 + 2 m_w b^2 + 2 I_w b^2 / r^2 + I_w

Rolling without slip is a nonholonomic constraint, so the travel and yaw equations also get
the coupling ``M l sin(theta) psi'^2`` (travel) and ``-M l sin(theta) v psi'`` (yaw), as in
Kim, Kim & Kwak (2005), "Dynamic analysis of a nonholonomic two-wheeled inverted pendulum
robot"; they do no work, which the energy test checks with the robot spinning.

Each wheel is a DC motor (the hoverboard ESC's field-oriented drive behaves like one at this
time scale): winding current ``i = (duty * V_bus - k_e * omega) / R`` clamped to the ESC
current limit, torque ``k_t * i`` on the wheel and its reaction on the body. The bus voltage
sags through the pack's internal resistance, solved in closed form with the motor currents.
An exactly zero command disables the bridge (``esc_zero_coasts``): the wheel free-wheels, as
FOC ESCs and VESCs do at zero current, so a robot whose motors are cut falls over instead of
being short-braked upright. The hub encoders measure the rotor against the stator (the body),
which is what :meth:`Robot.wheel_speeds` reports.

The hot loop is plain floats (no small numpy arrays: they cost 5-10x per step), integrated
at ``substep_hz`` with the explicit midpoint rule (RK2, ``integrator = "rk2"``) or classic RK4.
Semi-implicit Euler was tried first: it is not symplectic for this non-separable Lagrangian
(the mass matrix depends on pitch) and drifted 3 % of the energy in 5 s at 1 kHz; RK2 costs
one more evaluation and holds it to 0.004 % (RK4: 1e-7 %), about 4 us per 1 ms step.

Ground contact is a unilateral constraint: at ``fall_limit_deg`` the frame lies on the ground,
its pitch stops there (inelastic impact) and it drags on the floor; motors that tip it back up
lift it off again.

The floor may slope (:meth:`set_floor`): gravity's component along it acts on the travel, a
slope across the heading rolls the body (the IMU sees it; the pitch stays measured from the
true vertical). The tyres may have finite grip (:meth:`set_traction`): each substep the
no-slip solution's contact force is compared with ``mu * m g``; past it the wheels slip, and
the wheels' surface speed becomes a state of its own, driven by the motors and held back by
the kinetic friction ``mu m g``, until it meets the body's speed again and they grip. The
odometry (:meth:`wheel_speeds`) then reads the wheels, not the ground speed. While slipping
the yaw keeps its gripping equations and the integrator is the midpoint rule. With both off
(the default) none of this runs and a step is bit for bit what it was.

Supports (``hold``/``release``) model an operator's hand or a stand: a held
robot does not move (a new hold angle is reached at a hand's pace, ``hold_rate_dps``, so the
gyro sees the motion), its wheels spin free in the air.
"""

from __future__ import annotations

import math
import struct
from typing import Final

from esp32emu.config import RobotConfig, SupportConfig

__all__ = ["GRAVITY", "Robot"]

#: Standard gravity, m/s^2.
GRAVITY: Final = 9.80665

# Final: the compiled build (esp32emu.build) reads these as constants, not module globals.
# Pays: the hot path's module constants without Final cost 1.8 k instructions an armed step more (callgrind).
_DEG: Final = 180.0 / math.pi
_RAD: Final = math.pi / 180.0
#: Speed over which Coulomb-like friction ramps from zero to full (regularises the sign()).
_V_SLIP: Final = 0.02
_INV_SLIP: Final = 1.0 / _V_SLIP
#: Pitch rate (rad/s) a free robot found exactly balanced with its motors off is given: the
#: floor's vibration, a draft, the stand's last touch. Without it the model stays forever on
#: its unstable balance point, which no real robot does; with it the robot falls in about a
#: second, as one does. 0.06 deg/s is far below what the IMU or a person could notice.
_BALANCE_POINT_NUDGE: Final = 1e-3
#: How long a free robot rests bit-exactly on its balance point before it gets that nudge (s).
_BALANCE_POINT_HOLD_S: Final = 0.1
#: Everything a step reads of the robot's state, packed for a bit-exact comparison.
_STATE: Final = struct.Struct("13d?")
#: The same, as plain values: what a rest's steps compare (natively, item by item, compiled).
_State = tuple[float, float, float, float, float, float, float, float, float, float, float, float, float, bool]


class Robot:
    """The physical robot: body, two hub motors, battery, ground and supports.

    Args:
        params: the profile's ``[robot]`` table.
        support: the profile's ``[support]`` table (starts held or not, at which angle).
        contact: False removes the ground (energy tests let the pendulum swing through).
        skip_rest: False integrates every step, even at rest: the reference that the rest
            skip of :meth:`step` is tested against.
    """

    def __init__(
        self, params: RobotConfig, support: SupportConfig, *, contact: bool = True, skip_rest: bool = True
    ) -> None:
        self.params = params
        p = params
        self._m = p.body_mass_kg
        self._l = p.com_height_m
        self._r = p.wheel_radius_m
        self._b = 0.5 * p.track_m
        self._iw = p.wheel_inertia_kgm2
        self._a11 = p.body_mass_kg + 2.0 * p.wheel_mass_kg + 2.0 * p.wheel_inertia_kgm2 / self._r**2
        self._a22 = p.body_pitch_inertia_kgm2 + p.body_mass_kg * self._l**2
        self._ml = p.body_mass_kg * self._l
        self._mgl = self._ml * GRAVITY
        self._jz0 = p.body_yaw_inertia_kgm2
        self._jx = p.body_roll_inertia_kgm2 + p.body_mass_kg * self._l**2
        self._jw = 2.0 * p.wheel_mass_kg * self._b**2 + 2.0 * self._iw * self._b**2 / self._r**2 + self._iw
        self._n_wheel = 0.5 * (p.body_mass_kg + 2.0 * p.wheel_mass_kg) * GRAVITY
        self._limit = p.fall_limit_deg * _RAD if (contact and p.fall_limit_deg < 180.0) else math.inf
        self._h_imu = p.imu_height_m
        self._sub_hz = float(p.substep_hz)
        self._jd = self._jx - self._jz0
        self._crr = p.rolling_resistance * self._n_wheel
        self._cyaw = p.yaw_friction_nms
        self._drag = p.ground_friction * 0.5 * p.body_mass_kg * GRAVITY
        # Motor and battery constants, referred to the wheel.
        self._ke = p.motor_ke_vs * p.gear_ratio
        self._kt = p.motor_kt_nm_a * p.gear_ratio
        self._cb = p.bearing_friction_nms
        self._res = p.motor_r_ohm
        self._rb = p.battery_r_ohm
        self._rb_r = p.battery_r_ohm / p.motor_r_ohm
        self._voc = p.battery_v
        self._imax = p.motor_i_max_a
        self._coast = p.esc_zero_coasts
        self._m_total = p.body_mass_kg + 2.0 * p.wheel_mass_kg
        # The floor's slope (rad) toward the start heading and to its left, and what it does at
        # the present heading: gravity along the travel (N) and the body's roll (rad).
        self._slope_x = self._slope_y = 0.0
        self._sloped = False
        self._f_slope = 0.0
        self._roll = 0.0
        # Traction limit of both tyres (N, 0: they never slip); while slipping, the friction
        # force the floor gives (N, + forward) and the wheels' surface speed (m/s).
        self._mu_n = 0.0
        self._slipping = False
        self._f_slip = 0.0
        self._u = 0.0
        self._rk4 = p.integrator == "rk4"
        self._skip_rest = skip_rest
        # The current rest (see step()): its token, the state it holds and the inputs it
        # was proven for. The token is None while moving.
        self._rest_token: object | None = None
        self._balanced_s = 0.0  # how long the current rest has been on the balance point (s)
        self._rest_dt = 0.0
        self._rest_sag = 0.0
        self._rest_held = False
        self._rest_dead: frozenset[str] | None = None

        # State (SI): travel, forward speed, pitch, pitch rate, heading, yaw rate.
        self._s = 0.0
        self._v = 0.0
        self._th = 0.0
        self._thd = 0.0
        self._psi = 0.0
        self._psid = 0.0
        self._xw = 0.0
        self._yw = 0.0
        # Wheel speeds relative to the body (rad/s), the state while held in the air.
        self._wl = 0.0
        self._wr = 0.0
        # Last accelerations, for the accelerometer.
        self._sdd = 0.0
        self._thdd = 0.0
        self._contact = False

        #: Held by the support: body fixed, wheels spin in the air.
        self.held = False
        #: Motors that produce no torque (open windings): subset of {"left", "right"}.
        self.motor_dead: set[str] = set()
        #: Extra pack voltage drop injected by a fault, volts.
        self.battery_sag_v = 0.0
        #: Bus voltage at the ESCs, volts (sags with load).
        self.battery_v = p.battery_v
        #: Motor winding currents, amps (left, right).
        self.current_a: tuple[float, float] = (0.0, 0.0)
        self._hold_rate = support.hold_rate_dps * _RAD
        self._hold_target = 0.0
        if support.start_held:
            self.hold(support.start_angle_deg, instant=True)
        self._rest_state: _State = self._state()  # the rest's state: read only while a token is set

    # ------------------------------------------------------------------ truth
    @property
    def pitch_deg(self) -> float:
        """Body pitch, degrees, + leaning forward."""
        return self._th * _DEG

    @property
    def pitch_rate_dps(self) -> float:
        """Body pitch rate, deg/s, + pitching forward."""
        return self._thd * _DEG

    @property
    def roll_deg(self) -> float:
        """Body roll, degrees, + left side up: both wheels stay on the floor, so the floor's
        slope across the heading (0 on a level floor)."""
        return self._roll * _DEG

    @property
    def floor_slope_deg(self) -> tuple[float, float]:
        """The floor's rise toward the start heading and to its left, degrees (:meth:`set_floor`)."""
        return (self._slope_x * _DEG, self._slope_y * _DEG)

    @property
    def slipping(self) -> bool:
        """Whether the wheels are slipping on the floor (their speed is not the body's)."""
        return self._slipping

    @property
    def yaw_rate_dps(self) -> float:
        """Heading rate, deg/s, + turning left."""
        return self._psid * _DEG

    @property
    def heading_deg(self) -> float:
        """Heading in degrees, wrapped to [-180, 180), + counter-clockwise from the start."""
        return (self._psi * _DEG + 180.0) % 360.0 - 180.0

    @property
    def x_m(self) -> float:
        """Distance travelled along the heading (odometry-like), metres."""
        return self._s

    @property
    def position_xy(self) -> tuple[float, float]:
        """Axle position on the floor in the start frame, metres."""
        return (self._xw, self._yw)

    @property
    def v_mps(self) -> float:
        """True forward ground speed of the axle, m/s."""
        return self._v

    @property
    def on_ground(self) -> bool:
        """True while the fallen frame lies on the ground at its limit angle."""
        return self._contact

    @property
    def accel_body(self) -> tuple[float, float, float]:
        """Specific force at the IMU in the body frame, m/s^2 (upright at rest: (0, 0, +g))."""
        ax, ay, az, _, _, _ = self.imu_body()
        return (ax, ay, az)

    @property
    def gyro_body(self) -> tuple[float, float, float]:
        """Angular velocity in the body frame, deg/s (roll, pitch, yaw axes)."""
        _, _, _, wx, wy, wz = self.imu_body()
        return (wx, wy, wz)

    # Pays: accel_body and gyro_body computed apart instead cost 142 instructions a step, compiled (callgrind).
    def imu_body(self) -> tuple[float, float, float, float, float, float]:
        """What the IMU reads every control tick: :attr:`accel_body` then :attr:`gyro_body`.

        The specific force is gravity plus the acceleration of the IMU point, which sits
        ``imu_height_m`` above the axle and so also feels pitch (tangential and centripetal)
        accelerations. Both share one cos/sin of the pitch.
        """
        th, thd, thdd, h, psid = self._th, self._thd, self._thdd, self._h_imu, self._psid
        c, sn = math.cos(th), math.sin(th)
        ax = self._sdd + h * (c * thdd - sn * thd * thd)
        az = GRAVITY - h * (sn * thdd + c * thd * thd)
        if self._sloped:
            return self._rolled(ax * c - az * sn, self._v * psid, ax * sn + az * c, thd, psid, c, sn)
        return (
            ax * c - az * sn,
            self._v * psid,
            ax * sn + az * c,
            -sn * psid * _DEG,
            thd * _DEG,
            c * psid * _DEG,
        )

    def _rolled(
        self, ax: float, ay: float, az: float, thd: float, psid: float, c: float, sn: float
    ) -> tuple[float, float, float, float, float, float]:
        """The IMU reading of a body rolled by the floor's cross slope (about its forward axis)."""
        cr, sr = math.cos(self._roll), math.sin(self._roll)
        wy, wz = thd * _DEG, c * psid * _DEG
        return (ax, ay * cr + az * sr, -ay * sr + az * cr, -sn * psid * _DEG, wy * cr + wz * sr, -wy * sr + wz * cr)

    def wheel_speeds(self) -> tuple[float, float]:
        """Left and right wheel speeds as the ESC odometry reports them, m/s.

        Hub-motor Hall sensors measure the rotor relative to the stator, i.e. the body; that is
        the ground speed minus ``r * pitch_rate`` (a few mm/s while balancing). A held robot's
        wheels report their spin in the air.
        """
        if self.held:
            return (self._wl * self._r, self._wr * self._r)
        r = self._r
        v, yb = (self._u if self._slipping else self._v), self._b * self._psid
        rt = r * self._thd
        return (v - yb - rt, v + yb - rt)

    def energy_j(self) -> float:
        """Total mechanical energy (kinetic + potential about the axle height), joules."""
        c, sn = math.cos(self._th), math.sin(self._th)
        v, thd, psid = self._v, self._thd, self._psid
        jz = self._jz0 * c * c + self._jx * sn * sn + self._jw
        ke = 0.5 * self._a11 * v * v + self._ml * c * v * thd + 0.5 * self._a22 * thd * thd
        ke += 0.5 * jz * psid * psid
        if self.held:
            ke += 0.5 * self._iw * (self._wl**2 + self._wr**2)
        return ke + self._mgl * c

    # --------------------------------------------------------------- supports
    def hold(self, angle_deg: float, *, instant: bool = False) -> None:
        """Picked up and held still at ``angle_deg`` of pitch; the wheels keep their spin.

        The hand turns the body there at ``support.hold_rate_dps`` (the gyro sees that motion,
        as it would on the bench) unless ``instant`` or the rate is 0.
        """
        self._rest_token = None
        if not self.held:
            r = self._r
            self._wl = (self._v - self._b * self._psid) / r - self._thd
            self._wr = (self._v + self._b * self._psid) / r - self._thd
        self.held = True
        self._hold_target = angle_deg * _RAD
        if instant or self._hold_rate <= 0.0:
            self._th = self._hold_target
        self._thd = self._v = self._psid = 0.0
        self._sdd = self._thdd = 0.0
        self._contact = False
        self._slipping = False

    def stand(self) -> None:
        """Picked up and set upright on the stand, as a person would: held at 0 deg, wheels stopped.

        The hand turns the body upright at ``support.hold_rate_dps``, like :meth:`hold`; the
        stand's brake stops the wheels, so nothing spins while it stands there.
        """
        self.hold(0.0)
        self._wl = self._wr = 0.0

    def release(self) -> None:
        """Let go: the wheels touch the ground and skid to rest, the body is free."""
        if self.held:
            self._rest_token = None
            self.held = False
            self._v = self._thd = self._psid = 0.0
            self._wl = self._wr = 0.0

    def push(self, impulse_ns: float) -> None:
        """Horizontal impulse at the body's centre of mass, N*s, + forward.

        The generalised impulse is ``(J, J l cos(theta))`` on (travel, pitch); solving the
        mass matrix gives the jump in both velocities. A held robot is not moved.
        """
        self._impulse(impulse_ns, self._l)

    def strike(self, impulse_ns: float) -> None:
        """Horizontal impulse at the axle, N*s, + forward: a bump of the floor under the wheels.

        The body above is not struck, so it pitches back against the jump of its axle.
        """
        self._impulse(impulse_ns, 0.0)

    def strike_to_speed(self, v_mps: float) -> None:
        """The impulse at the axle that sets its speed to ``v_mps`` (a wheel meeting an edge)."""
        if self.held:
            return
        c = math.cos(self._th)
        mlc = self._ml * c
        det = self._a11 * self._a22 - mlc * mlc
        self._impulse((v_mps - self._v) * det / self._a22, 0.0)
        if self._slipping:
            self._u = self._v

    def climb_energy_j(self, v_mps: float) -> float:
        """Kinetic energy of the robot moving at ``v_mps`` (wheels rolling, body along), J."""
        return 0.5 * self._a11 * v_mps * v_mps

    def lift_energy_j(self, height_m: float) -> float:
        """Energy to lift the whole robot by ``height_m``, J."""
        return self._m_total * GRAVITY * height_m

    def _impulse(self, impulse_ns: float, height_m: float) -> None:
        """A horizontal impulse ``height_m`` above the axle along the body: the generalised
        impulse ``(J, J h cos(theta))`` on (travel, pitch) through the mass matrix."""
        if self.held:
            return
        self._rest_token = None
        c = math.cos(self._th)
        mlc = self._ml * c
        det = self._a11 * self._a22 - mlc * mlc
        j_s, j_th = impulse_ns, impulse_ns * height_m * c
        self._v += (self._a22 * j_s - mlc * j_th) / det
        self._thd += (self._a11 * j_th - mlc * j_s) / det

    @staticmethod
    def clamp_duty(duty: float) -> float:
        """A duty as :meth:`step` applies it: within [-1, 1]."""
        return -1.0 if duty < -1.0 else (1.0 if duty > 1.0 else duty)

    def set_floor(self, slope_deg: float, cross_slope_deg: float) -> None:
        """Slope the floor: rising ``slope_deg`` toward the start heading, ``cross_slope_deg``
        to its left (0, 0: level, the default)."""
        self._rest_token = None
        self._slope_x = slope_deg * _RAD
        self._slope_y = cross_slope_deg * _RAD
        self._sloped = slope_deg != 0.0 or cross_slope_deg != 0.0
        self._f_slope = 0.0
        self._roll = 0.0
        if self._sloped:
            self._update_slope()

    def set_traction(self, mu: float) -> None:
        """The tyres' friction coefficient on the floor (0: they never slip, the default)."""
        self._mu_n = mu * self._m_total * GRAVITY
        if mu <= 0.0:
            self._slipping = False

    def set_open_circuit_v(self, volts: float) -> None:
        """The pack's open-circuit voltage now (a pack that empties, esp32emu.plant.battery)."""
        if volts != self._voc:
            self._rest_token = None
            self._voc = volts

    def _update_slope(self) -> None:
        """Gravity along the travel and the roll at the present heading."""
        c, sn = math.cos(self._psi), math.sin(self._psi)
        along = self._slope_x * c + self._slope_y * sn
        self._roll = -self._slope_x * sn + self._slope_y * c
        self._f_slope = -self._m_total * GRAVITY * math.sin(along)

    def sag_battery(self, volts: float) -> None:
        """Drop the pack's open-circuit voltage by ``volts`` (0: no sag), down to 0 V at most.

        A pack cannot sag below empty: a drop larger than its open-circuit voltage
        (``robot.battery_v``) leaves it at 0 V, a dead pack, rather than a negative voltage no
        battery produces. Clamping the fault's range instead would make ``battery_sag volts=30``
        valid on one profile and refused on another, and the catalogue's range is one per
        fault. The clamp is applied here, once, where the sag is set: the per-step equations
        read ``battery_sag_v`` as they always did, and a run without sag is bit-identical.
        """
        self.battery_sag_v = volts if volts < self._voc else self._voc

    # ---------------------------------------------------------------- physics
    def step(self, dt: float, duty_left: float, duty_right: float) -> None:
        """Advance ``dt`` seconds with the given motor duties in [-1, 1] (held constant).

        With both duties zero the step is skipped while the robot is provably at rest: a
        step is a pure function of the state and its inputs, so once one left the state
        bit-for-bit unchanged (held still on the stand, lying still on the floor), every
        further step with the same state and inputs would too.

        That proof compares the packed state bit for bit; the skipped steps compare plain
        values, a tenth of the cost. Only a write that flips a zero's sign and changes no
        value could pass that unseen, so the supports and the push, which write the state,
        end the rest themselves. Any other change (a fault's input, a test poking the
        state) shows in the compared values and ends it too.
        """
        if dt <= 0.0:
            return
        dl = -1.0 if duty_left < -1.0 else (1.0 if duty_left > 1.0 else duty_left)
        dr = -1.0 if duty_right < -1.0 else (1.0 if duty_right > 1.0 else duty_right)
        if dl == 0.0 and dr == 0.0 and not self._slipping:
            # Pays: a held robot integrated every step instead costs 5.6 k instructions a step, compiled (callgrind).
            if not self._skip_rest:
                self._step_unpowered_reference(dt)
                return
            dead = frozenset(self.motor_dead) if self.motor_dead else None
            sag, held = self.battery_sag_v, self.held
            if (
                self._rest_token is not None
                and dt == self._rest_dt
                and sag == self._rest_sag
                and held == self._rest_held
                and dead == self._rest_dead
                # Pays: packed bytes compared here instead cost 2.8 k instructions a rest step, compiled (callgrind).
                and self._state() == self._rest_state
            ):
                if held or self._contact:
                    return
                self._balance_point_rest(dt)
                return
            before = self._state_bytes()
            self._integrate(dt, dl, dr)
            if self._state_bytes() == before:
                self._balanced_s = 0.0
                self._rest_token = object()
                self._rest_state = self._state()
                self._rest_dt, self._rest_sag, self._rest_held, self._rest_dead = dt, sag, held, dead
            else:
                self._rest_token = None
            return
        self._rest_token = None
        self._integrate(dt, dl, dr)

    def _step_unpowered_reference(self, dt: float) -> None:
        """An unpowered step of a robot that never skips (``skip_rest=False``): always
        integrated, with the same balance-point nudge as a skipping robot gets, at the same step.

        ``_rest_token`` marks "the last step was a fixed point" here, as it does when skipping,
        so both robots count the same steps of rest before the nudge.
        """
        before = self._state_bytes()
        self._integrate(dt, 0.0, 0.0)
        if self._state_bytes() != before:
            self._rest_token = None
        elif self._rest_token is None:
            self._balanced_s = 0.0
            self._rest_token = object()
        elif not self.held and not self._contact:
            self._balance_point_rest(dt)

    def _balance_point_rest(self, dt: float) -> None:
        """A step of rest while free and off the floor: exactly on the unstable balance point.

        No real robot stays there with its motors off: after :data:`_BALANCE_POINT_HOLD_S` of
        it, the robot gets :data:`_BALANCE_POINT_NUDGE` of pitch rate and falls as it should
        (after ``E``, ``D`` or a Jetson timeout that cut the motors of a robot the stand had
        just let go). Only a bit-exact rest counts, so a balancing robot, whose controller moves
        it every step, is never touched, and a seeded run stays reproducible.
        """
        self._balanced_s += dt
        if self._balanced_s >= _BALANCE_POINT_HOLD_S:
            self._balanced_s = 0.0
            self._thd += _BALANCE_POINT_NUDGE  # forward
            self._rest_token = None

    @property
    def at_rest(self) -> bool:
        """Whether the last step found the robot at a fixed point (and skipped integrating)."""
        return self._rest_token is not None

    @property
    def rest_token(self) -> object | None:
        """The same object for as long as one rest lasts (None while moving): lets sensors
        reuse what they derived from the state instead of deriving it again."""
        return self._rest_token

    def _state(self) -> _State:
        return (
            self._s,
            self._v,
            self._th,
            self._thd,
            self._psi,
            self._psid,
            self._xw,
            self._yw,
            self._wl,
            self._wr,
            self._sdd,
            self._thdd,
            self._hold_target,
            self._contact,
        )

    def _state_bytes(self) -> bytes:
        return _STATE.pack(*self._state())

    def _integrate(self, dt: float, dl: float, dr: float) -> None:
        n = dt * self._sub_hz
        if n <= 1.000001:
            self._substep(dt, dl, dr)
            return
        k = math.ceil(n - 1e-6)
        h = dt / k
        for _ in range(k):
            self._substep(h, dl, dr)

    def _motors(self, dl: float, dr: float, wl: float, wr: float) -> tuple[float, float]:
        """Wheel torques from duties and relative wheel speeds (rad/s); updates the bus voltage.

        Winding current ``i = (d V - e) / R`` with back-EMF ``e = ke * gear * omega``; the bus
        voltage ``V = Voc - Rb * sum(d_k i_k)`` (PWM bridges draw ``d * i`` from the pack) is
        solved together with the currents in closed form. Currents are then clamped to the
        ESC limit and the bus voltage recomputed for the clamped draw.
        """
        el = self._ke * wl
        er = self._ke * wr
        if self._coast:
            # An exactly zero command disables the bridge: no current, the wheel free-wheels.
            if dl == 0.0:
                el = 0.0
            if dr == 0.0:
                er = 0.0
        dead = self.motor_dead
        if len(dead) != 0:  # Pays: `if dead:` is a generic call compiled, 72 instructions a step more (callgrind).
            if "left" in dead:
                dl = el = 0.0
            if "right" in dead:
                dr = er = 0.0
        voc = self._voc - self.battery_sag_v
        rb_r = self._rb_r
        res = self._res
        vbus = (voc + rb_r * (dl * el + dr * er)) / (1.0 + rb_r * (dl * dl + dr * dr))
        imax = self._imax
        il = (dl * vbus - el) / res
        ir = (dr * vbus - er) / res
        if il > imax or il < -imax or ir > imax or ir < -imax:
            il = imax if il > imax else (-imax if il < -imax else il)
            ir = imax if ir > imax else (-imax if ir < -imax else ir)
            vbus = voc - self._rb * (dl * il + dr * ir)
        self.battery_v = vbus
        self.current_a = (il, ir)
        k, cb = self._kt, self._cb
        return (k * il - cb * wl, k * ir - cb * wr)

    def _accel(
        self, v: float, th: float, thd: float, psid: float, dl: float, dr: float
    ) -> tuple[float, float, float, float]:
        """Equations of motion ``f(v, theta, theta', psi', dl, dr) -> (theta', s'', theta'', psi'')``.

        ``theta'`` is returned because the floor can hold it at zero (lying at the limit).
        Evaluated twice per control step (four times with RK4): the plant's hot path. A method
        rather than a closure over the constants: in the compiled build (``esp32emu.build``) a
        method call and its attribute reads are direct, a closure's call is a generic one.
        """
        b, r = self._b, self._r
        bp = b * psid
        vl = v - bp
        vr = v + bp
        tl, tr = self._motors(dl, dr, vl / r - thd, vr / r - thd)
        c, sn = math.cos(th), math.sin(th)
        # Rolling resistance, sign() regularised over _V_SLIP.
        crr = self._crr
        x = vl * _INV_SLIP
        frl = -crr * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        x = vr * _INV_SLIP
        frr = -crr * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        tsum = tl + tr
        q_s = tsum / r + frl + frr
        if self._sloped:
            q_s += self._f_slope
        q_psi = b * ((tr - tl) / r + frr - frl) - self._cyaw * psid
        jd = self._jd
        jz = self._jz0 + jd * sn * sn + self._jw
        djz = 2.0 * jd * sn * c
        ml = self._ml
        mlc = ml * c
        mls = ml * sn
        rhs1 = q_s + mls * (thd * thd + psid * psid)
        rhs2 = self._mgl * sn - tsum + 0.5 * djz * psid * psid
        # Centrifugal push on a CoM ahead of the axle while turning (above) and its
        # gyroscopic partner in yaw (below): a power-neutral pair from the rolling constraint.
        q_psi -= mls * v * psid
        a11, a22 = self._a11, self._a22
        det = a11 * a22 - mlc * mlc
        sdd = (a22 * rhs1 - mlc * rhs2) / det
        thdd = (a11 * rhs2 - mlc * rhs1) / det
        lim = self._limit
        if (th >= lim and thdd >= 0.0) or (th <= -lim and thdd <= 0.0):
            # Lying on the ground: the floor holds the pitch, the frame drags.
            thd = thdd = 0.0
            drag = self._drag
            x = v * _INV_SLIP
            sdd = (q_s - drag * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))) / a11
            x = bp * _INV_SLIP
            q_psi -= drag * b * (-1.0 if x < -1.0 else (1.0 if x > 1.0 else x))
        return thd, sdd, thdd, (q_psi - djz * thd * psid) / jz

    def _substep(self, h: float, dl: float, dr: float) -> None:
        if self.held:
            tl, tr = self._motors(dl, dr, self._wl, self._wr)
            iw = self._iw if self._iw > 0.0 else 1e-6
            self._wl += h * tl / iw
            self._wr += h * tr / iw
            d = self._hold_target - self._th
            if d != 0.0:
                step = self._hold_rate * h
                if -step <= d <= step:
                    self._th = self._hold_target
                    self._thd = 0.0
                else:
                    self._thd = self._hold_rate if d > 0.0 else -self._hold_rate
                    self._th += h * self._thd
            return
        if self._sloped:
            self._update_slope()
        if self._slipping:
            self._substep_slipping(h, dl, dr)
            return
        v, th, thd, psi, psid = self._v, self._th, self._thd, self._psi, self._psid
        if self._rk4:
            h2 = 0.5 * h
            d1, a1, b1, c1 = self._accel(v, th, thd, psid, dl, dr)
            v2, t2, w2, p2 = v + h2 * a1, th + h2 * d1, thd + h2 * b1, psid + h2 * c1
            d2, a2, b2, c2 = self._accel(v2, t2, w2, p2, dl, dr)
            v3, t3, w3, p3 = v + h2 * a2, th + h2 * d2, thd + h2 * b2, psid + h2 * c2
            d3, a3, b3, c3 = self._accel(v3, t3, w3, p3, dl, dr)
            v4, t4, w4, p4 = v + h * a3, th + h * d3, thd + h * b3, psid + h * c3
            d4, a4, b4, c4 = self._accel(v4, t4, w4, p4, dl, dr)
            h6 = h / 6.0
            ds = h6 * (v + 2.0 * v2 + 2.0 * v3 + v4)
            dpsi = h6 * (psid + 2.0 * p2 + 2.0 * p3 + p4)
            sdd = (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
            thdd = (b1 + 2.0 * b2 + 2.0 * b3 + b4) / 6.0
            th_n = th + h6 * (d1 + 2.0 * d2 + 2.0 * d3 + d4)
            thd_n = thd + h * thdd
            psid_n = psid + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
            v_mid, psi_mid = v2, psi + 0.5 * dpsi
        else:
            # Explicit midpoint (RK2): second order, two evaluations per substep.
            h2 = 0.5 * h
            d1, a1, b1, c1 = self._accel(v, th, thd, psid, dl, dr)
            v_mid, t2, w2, p2 = v + h2 * a1, th + h2 * d1, thd + h2 * b1, psid + h2 * c1
            d2, sdd, thdd, c2 = self._accel(v_mid, t2, w2, p2, dl, dr)
            ds = h * v_mid
            dpsi = h * p2
            th_n = th + h * d2
            thd_n = thd + h * thdd
            psid_n = psid + h * c2
            psi_mid = psi + h2 * p2
        self._advance(h, th, thd, psi, ds, dpsi, psi_mid, v + h * sdd, th_n, thd_n, psid_n, sdd, thdd)
        if self._mu_n > 0.0 and not self._contact:
            self._check_grip()

    def _advance(
        self,
        h: float,
        th: float,
        thd: float,
        psi: float,
        ds: float,
        dpsi: float,
        psi_mid: float,
        v_n: float,
        th_n: float,
        thd_n: float,
        psid_n: float,
        sdd: float,
        thdd: float,
    ) -> None:
        """Take a substep's result as the new state, with the floor's impact at the fall limit."""
        lim = self._limit
        contact = False
        # The floor: reaching the limit within this substep (the free motion would, or the
        # integrated one did) is an inelastic impact; resting there holds the pitch. A stage
        # that touched the floor zeroes its own pitch rate, so the impact must be applied here
        # or the body would hover just short of the limit.
        pred = th + h * thd
        if pred >= lim or pred <= -lim or th_n >= lim or th_n <= -lim:
            side = lim if pred + th_n > 0.0 else -lim
            th_n = side
            if thd_n * side >= 0.0:
                thd_n = 0.0
                contact = True
        self._s += ds
        self._xw += ds * math.cos(psi_mid)
        self._yw += ds * math.sin(psi_mid)
        self._v, self._th, self._thd = v_n, th_n, thd_n
        self._psi, self._psid = psi + dpsi, psid_n
        self._sdd, self._thdd = sdd, thdd
        self._contact = contact

    def _contact_force(self) -> float:
        """Horizontal force the floor gives both tyres in the last substep's motion, N (+ forward)."""
        c, sn = math.cos(self._th), math.sin(self._th)
        thd, psid = self._thd, self._psid
        return self._m_total * self._sdd + self._ml * (c * self._thdd - sn * (thd * thd + psid * psid)) - self._f_slope

    def _check_grip(self) -> None:
        """A gripping substep that needed more than the tyres' friction: from now on they slip."""
        force = self._contact_force()
        if force > self._mu_n or force < -self._mu_n:
            self._slipping = True
            self._f_slip = self._mu_n if force > 0.0 else -self._mu_n
            self._u = self._v

    def _accel_slipping(
        self, v: float, th: float, thd: float, psid: float, u: float, dl: float, dr: float
    ) -> tuple[float, float, float, float, float]:
        """Equations of motion while slipping: ``-> (theta', s'', theta'', psi'', u')``.

        The floor gives the kinetic friction ``_f_slip``; the wheels (both spin inertias, at
        the surface speed ``u``) are driven by the motors and held back by it.
        """
        b, r = self._b, self._r
        bp = b * psid
        tl, tr = self._motors(dl, dr, (u - bp) / r - thd, (u + bp) / r - thd)
        c, sn = math.cos(th), math.sin(th)
        tsum = tl + tr
        force = self._f_slip
        ml = self._ml
        mlc, mls = ml * c, ml * sn
        jd = self._jd
        jz = self._jz0 + jd * sn * sn + self._jw
        djz = 2.0 * jd * sn * c
        rhs1 = force + self._f_slope + mls * (thd * thd + psid * psid)
        rhs2 = self._mgl * sn - tsum + 0.5 * djz * psid * psid
        m, a22 = self._m_total, self._a22
        det = m * a22 - mlc * mlc
        sdd = (a22 * rhs1 - mlc * rhs2) / det
        thdd = (m * rhs2 - mlc * rhs1) / det
        iw = self._iw if self._iw > 0.0 else 1e-6
        udd = r * (tsum - force * r) / (2.0 * iw)
        q_psi = b * (tr - tl) / r - self._cyaw * psid - mls * v * psid
        return thd, sdd, thdd, (q_psi - djz * thd * psid) / jz, udd

    def _substep_slipping(self, h: float, dl: float, dr: float) -> None:
        """A midpoint substep of slipping wheels; they grip again once their speed meets the body's."""
        v, th, thd, psi, psid, u = self._v, self._th, self._thd, self._psi, self._psid, self._u
        h2 = 0.5 * h
        d1, a1, b1, c1, e1 = self._accel_slipping(v, th, thd, psid, u, dl, dr)
        v_mid, t2, w2, p2, u2 = v + h2 * a1, th + h2 * d1, thd + h2 * b1, psid + h2 * c1, u + h2 * e1
        d2, sdd, thdd, c2, e2 = self._accel_slipping(v_mid, t2, w2, p2, u2, dl, dr)
        self._advance(
            h,
            th,
            thd,
            psi,
            h * v_mid,
            h * p2,
            psi + h2 * p2,
            v + h * sdd,
            th + h * d2,
            thd + h * thdd,
            psid + h * c2,
            sdd,
            thdd,
        )
        self._u = u + h * e2
        if (self._u - self._v) * self._f_slip <= 0.0 or self._contact:
            self._slipping = False
            self._u = self._v

    def linearized(self) -> tuple[list[list[float]], list[list[float]]]:
        """Linearised pitch-plane model about upright at rest, motors as voltage sources.

        Returns ``(A, B)`` for state ``(s, theta, v, theta')`` and input ``duty`` (both wheels
        equal), with the battery at its open-circuit voltage and friction ignored. Used by the
        eigenvalue test and for controller design.
        """
        p = self.params
        g = p.gear_ratio
        k = p.motor_kt_nm_a * g
        ke = p.motor_ke_vs * g
        res = p.motor_r_ohm
        # Total torque of both wheels: 2 k (d V - ke (v/r - thd)) / R - 2 cb (v/r - thd)
        cw = 2.0 * (k * ke / res + p.bearing_friction_nms)
        bu = 2.0 * k * p.battery_v / res
        r = self._r
        a11, a22, ml = self._a11, self._a22, self._ml
        det = a11 * a22 - ml * ml
        # Mass-matrix inverse rows.
        i11, i12, i22 = a22 / det, -ml / det, a11 / det

        # Generalised forces: Q_s = tau/r, Q_th = -tau + mgl th, tau = bu d - cw (v/r - thd).
        # d/dt v   = i11 Q_s + i12 Q_th ; d/dt thd = i12 Q_s + i22 Q_th
        def row(ia: float, ib: float) -> tuple[list[float], float]:
            tau_coef_v = -cw / r
            tau_coef_thd = cw
            coef_tau = ia / r - ib
            return (
                [0.0, ib * self._mgl, coef_tau * tau_coef_v, coef_tau * tau_coef_thd],
                coef_tau * bu,
            )

        rv, bv = row(i11, i12)
        rt, bt = row(i12, i22)
        a = [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], rv, rt]
        bm = [[0.0], [0.0], [bv], [bt]]
        return a, bm
