"""The realistic world around the robot: its ESC, odometry, floor and pack, as the profile asks.

Each part is built only when its profile keys turn it on (every default is off), and the
emulator only goes through a :class:`World` when some part is on or a live fault asked for
one: the default profile's control step stays what it was, bit for bit. The order a step
takes is the real one: the ESC turns the board's frame into the motor commands, the robot
moves under them, the floor's events act, then the pack gives up the charge that drew.
"""

from __future__ import annotations

import random

from esp32emu.plant.battery import Battery
from esp32emu.plant.esc import Esc, esc_is_ideal
from esp32emu.plant.floor import Floor
from esp32emu.plant.hall import HallOdometry
from esp32emu.plant.robot import Robot
from esp32emu.profile import Profile

__all__ = ["World", "world_needed"]


def world_needed(profile: Profile) -> bool:
    """Whether any realistic part is on in ``profile`` (slope and traction live in the robot)."""
    f = profile.floor
    return (
        not esc_is_ideal(profile.esc)
        or profile.robot.hall_counts_per_turn > 0
        or (f.bump_ns > 0.0 and f.bump_hz > 0.0)
        or f.step_height_m > 0.0
        or profile.battery.capacity_ah > 0.0
    )


class World:
    """The parts of the realistic world one robot lives in.

    Args:
        profile: the emulator's profile.
        robot: the robot (its floor slope and traction are set here).
        seed: the emulator's seed; the floor's bumps draw from ``floor:<seed>``.
    """

    def __init__(self, profile: Profile, robot: Robot, seed: int) -> None:
        self.profile = profile
        f = profile.floor
        self.esc: Esc | None = None if esc_is_ideal(profile.esc) else Esc(profile.esc)
        counts = profile.robot.hall_counts_per_turn
        self.hall = HallOdometry(counts, profile.robot.wheel_radius_m) if counts > 0 else None
        self.floor = Floor(f, random.Random(f"floor:{seed}"))
        self.battery: Battery | None = (
            Battery(profile.battery, profile.robot.battery_v) if profile.battery.capacity_ah > 0.0 else None
        )
        if self.battery is not None:
            robot.set_open_circuit_v(self.battery.open_circuit_v())
        # A live battery_low: whether it set the charge, and the charge it replaced (None: the
        # profile's pack never empties, and the fault's pack goes again when it is cleared).
        self._charge_set = False
        self._charge_before: float | None = None

    def ensure_esc(self) -> Esc:
        """The ESC model, built (as the profile describes it) if the profile had none."""
        if self.esc is None:
            self.esc = Esc(self.profile.esc)
        return self.esc

    def set_charge(self, robot: Robot, soc: float) -> None:
        """Drain (or fill) the pack to ``soc`` now; on a profile whose pack never empties, a
        pack at that charge that still does not drain. The charge before is kept for
        :meth:`restore_charge`."""
        if self.battery is None:
            self.battery = Battery(self.profile.battery, self.profile.robot.battery_v)
            self._charge_before = None
        elif not self._charge_set:
            self._charge_before = self.battery.soc
        self._charge_set = True
        self.battery.soc = soc
        robot.set_open_circuit_v(self.battery.open_circuit_v())

    def restore_charge(self, robot: Robot) -> None:
        """The charge :meth:`set_charge` replaced comes back, and the ESC's cut-off re-arms."""
        if self._charge_set:
            if self._charge_before is None:
                self.battery = None
                robot.set_open_circuit_v(self.profile.robot.battery_v)
            elif self.battery is not None:
                self.battery.soc = self._charge_before
                robot.set_open_circuit_v(self.battery.open_circuit_v())
        self._charge_set = False
        self._charge_before = None
        if self.esc is not None:
            self.esc.reset_cutoff()

    def wheel_speeds(self, robot: Robot, dt: float) -> tuple[float, float]:
        """What the ESC's odometry reports now, m/s."""
        true = robot.wheel_speeds()
        return true if self.hall is None else self.hall.read(true, dt)

    def step(self, robot: Robot, us: int, dt: float, left: float, right: float, inv_max: float) -> None:
        """One control period: the board's frame ``(left, right)`` in motor units through the ESC
        to the wheels, then the floor and the pack."""
        if self.esc is not None:
            left, right = self.esc.drive(us, left, right, robot.battery_v, dt)
        dl, dr = left * inv_max, right * inv_max
        robot.step(dt, dl, dr)
        self.floor.tick(robot, dt)
        if self.battery is not None:
            il, ir = robot.current_a
            clamp = robot.clamp_duty
            self.battery.draw(clamp(dl) * il + clamp(dr) * ir, dt)  # a bridge draws duty * current
            robot.set_open_circuit_v(self.battery.open_circuit_v())
