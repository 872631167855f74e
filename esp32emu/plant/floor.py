"""The floor's events under the wheels: seeded roughness bumps and a threshold to drive into.

Slope and traction act inside the robot's equations (:class:`~esp32emu.plant.robot.Robot`);
what happens at an instant lives here. Bumps are horizontal impulses at the axle, Poisson in
time at ``floor.bump_hz`` with a normal size of ``floor.bump_ns``, drawn from the floor's own
random source (seeded from the emulator's seed, apart from the IMU's), so a seed reproduces them
and the IMU's noise is unchanged. The step is a line across the floor at ``floor.step_x_m``: a
wheel driving into it pivots on its edge and keeps ``(r - h) / r`` of its speed; with the
kinetic energy to rise ``h`` it climbs, else it is stopped there.
"""

from __future__ import annotations

import math
import random
from typing import TYPE_CHECKING

from esp32emu.config import FloorConfig

if TYPE_CHECKING:
    from esp32emu.plant.robot import Robot

__all__ = ["Floor"]


class Floor:
    """Bumps and a step for one robot.

    Args:
        params: the profile's ``[floor]`` table.
        rng: the floor's random source.
    """

    def __init__(self, params: FloorConfig, rng: random.Random) -> None:
        self._bump_ns = params.bump_ns
        self._bump_hz = params.bump_hz
        self._step_x = params.step_x_m
        self._step_h = params.step_height_m
        self._rng = rng
        #: Bumps so far, and whether the robot is up on the step.
        self.bumps = 0
        self.on_step = False
        #: Times the step stopped the robot, and times it climbed it.
        self.step_stops = 0
        self.step_climbs = 0

    def tick(self, robot: Robot, dt: float) -> None:
        """The floor's events over the next ``dt`` seconds."""
        if self._bump_ns > 0.0 and self._bump_hz > 0.0 and self._rng.random() < self._bump_hz * dt:
            self.bumps += 1
            robot.strike(self._rng.gauss(0.0, self._bump_ns))
        if self._step_h > 0.0:
            self._watch_step(robot)

    def _watch_step(self, robot: Robot) -> None:
        x = robot.position_xy[0]
        if x < self._step_x:
            self.on_step = False  # rolled back off it (a drop does not jolt the model)
            return
        toward = robot.v_mps * math.cos(math.radians(robot.heading_deg))
        if self.on_step or toward <= 0.0 or robot.held:
            return
        r = robot.params.wheel_radius_m
        kept = max(0.0, (r - self._step_h) / r)
        after = robot.v_mps * kept
        if robot.climb_energy_j(after) >= robot.lift_energy_j(self._step_h):
            self.on_step = True
            self.step_climbs += 1
            robot.strike_to_speed(after)
        else:
            self.step_stops += 1
            robot.strike_to_speed(0.0)
