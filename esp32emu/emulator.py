"""Firmware + plant + faults under one clock: the deterministic heart of esp32emu.

``Emulator.step()`` advances exactly one control period (1 ms by default): RC frames that are
due, one IMU sample into the firmware's control tick, then the plant integrates the motor
frame the ESCs last received. Nothing here sleeps or reads the wall clock directly; the
real-time daemon calls :meth:`sync` when its clock says time has passed, a test with a
:class:`~esp32emu.clock.VirtualClock` calls :meth:`run_for`.

Everything that acts on the board from outside (the control socket, ``ctl``, scenarios, the
TUI, the pytest handle, a dashboard) goes through one entry point, :meth:`Emulator.apply`
``(command, args)``: it validates the command's arguments against the catalogue
(:data:`esp32emu.commands.COMMANDS`) and applies it. :meth:`hold`, :meth:`push`,
:meth:`set_fault` and the other action methods are that call with Python arguments.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Mapping
from typing import Any

from esp32emu.boundary import Emission
from esp32emu.clock import Clock, VirtualClock
from esp32emu.errors import ControlRefused
from esp32emu.firmware.banner import ResetKind
from esp32emu.firmware.board import Board
from esp32emu.plant.imu import Imu
from esp32emu.plant.robot import Robot
from esp32emu.plant.world import World, world_needed
from esp32emu.profile import Profile, load_profile
from esp32emu.rc_link import RcLink
from esp32emu.serial_link import SerialLink

__all__ = ["Emulator", "Emission"]

Listener = Callable[[Emission], None]


class Emulator:
    """One emulated robot: the board, the physical robot, the RC link and active faults.

    Args:
        profile: a loaded profile (default: ``esp32s3-balance``).
        clock: the time source; a ``VirtualClock`` by default, so library use is deterministic.
        seed: seeds every random source (IMU noise and bias, serial faults).
    """

    def __init__(self, profile: Profile | None = None, *, clock: Clock | None = None, seed: int = 0) -> None:
        self.profile: Profile = profile or load_profile()
        self.clock: Clock = clock if clock is not None else VirtualClock()
        self.seed = seed
        self._rng_imu = random.Random(f"imu:{seed}")
        self.rng_serial = random.Random(f"serial:{seed}")
        self.control_hz = self.profile.firmware.control_hz
        self.dt = 1.0 / self.control_hz
        self._dt_us = 1_000_000 // self.control_hz
        self._inv_motor_max = 1.0 / self.profile.motor.max
        #: Emulator time: microseconds since the emulator started, monotonic across board resets.
        self.now_us = 0
        self._t0 = self.clock.now()
        self._halt_us = self.profile.firmware.stall_halt_ms * 1000
        #: Host stalls the board halted through (see :meth:`sync`), and their total length.
        self.stalls = 0
        self.stalled_ms = 0.0
        self.last_stall_ms = 0.0
        #: Called with the length in ms of every host stall (the daemon reports it on stderr).
        self.stall_listeners: list[Callable[[float], None]] = []
        self.robot = Robot(self.profile.robot, self.profile.support)
        floor = self.profile.floor
        if floor.slope_deg or floor.cross_slope_deg:
            self.robot.set_floor(floor.slope_deg, floor.cross_slope_deg)
        self.robot.set_traction(floor.tyre_friction)
        #: The realistic world's ESC, odometry, floor events and pack (None: the ideal world).
        self.world: World | None = World(self.profile, self.robot, seed) if world_needed(self.profile) else None
        self.imu = Imu(
            self.profile.imu,
            self._rng_imu,
            sample_hz=self.control_hz,
            world_rng=random.Random(f"imu_world:{seed}"),
        )
        self.rc = RcLink(self.profile.rc.frame_hz)
        self.faults: dict[str, dict[str, Any]] = {}
        #: The ``rc_loss`` fault: RC frames fall due but never reach the board.
        self.rc_frames_lost = False
        #: What clients open (set by the daemon: link, pty, network endpoints), for dashboards.
        self.ports: list[str] = []
        #: The files the daemon writes (``--record``, ``--log``) and whether it still does (set by
        #: :class:`esp32emu.served_files.ServedFiles`; empty in library use).
        self.files: dict[str, dict[str, Any]] = {}
        #: Figures of the host around the board, by ``state`` key (the daemon's control server
        #: adds ``control``): each is called for every snapshot.
        self.state_sections: dict[str, Callable[[], dict[str, Any]]] = {}
        self._listeners: list[Listener] = []
        self.serial = SerialLink(
            self.profile.serial,
            now_us=lambda: self.now_us,
            rng=self.rng_serial,
            deliver=self.deliver_to_board,
            on_open=self.clear_partial_command,
            err_suppressed=lambda: self.board.err_limit.total,
            board=self,
        )
        self.board_on_us: int | None = None  # board held in reset until then (brownout)
        self.board = self._new_board("poweron")
        self.boots = 1
        self.outputs: list[Emission] = []
        self.keep_outputs = self.clock.stepped
        self._board_boot_us = 0
        #: What the first boot emitted here, before anyone could listen (the control server's
        #: history starts with it, so a late subscriber still sees the ``boot`` event).
        self.boot_emissions: list[Emission] = []
        self._listeners.append(self.boot_emissions.append)
        self.board.boot()
        self._dispatch()
        self._listeners.clear()

    # ================================================================== time
    @property
    def now_ms(self) -> int:
        """Emulator time in ms since start."""
        return self.now_us // 1000

    @property
    def board_ms(self) -> int:
        """Board time: ms since the board last booted (the ``t`` of telemetry)."""
        return (self.now_us - self._board_boot_us) // 1000

    def step(self) -> None:
        """Advance one control period."""
        if self.board_on_us is not None:
            if self.now_us >= self.board_on_us:
                self.board_on_us = None
                self.boot_new_board("brownout")
            else:
                self.robot.step(self.dt, 0.0, 0.0)
                self.now_us += self._dt_us
                return
        board, robot, us = self.board, self.robot, self.now_us
        t = (us - self._board_boot_us) // 1000
        if self.rc.up:
            frames = self.rc.frames_due(us)
            if not self.rc_frames_lost:
                for _ in range(frames):
                    board.rc_frame(t, self.rc.channels)
        dt = self.dt
        world = self.world
        wheels = robot.wheel_speeds() if world is None else world.wheel_speeds(robot, dt)
        board.tick(t, self.imu.sample(robot, dt), wheels, robot.battery_v)
        if board.pending:
            self._dispatch()
        left, right = board.motor_sent
        inv = self._inv_motor_max
        if world is None:
            robot.step(dt, left * inv, right * inv)
        else:
            world.step(robot, us, dt, left, right, inv)
        self.now_us = us + self._dt_us
        self.serial.poll()

    def run_for(self, seconds: float) -> None:
        """Step the emulator ``seconds`` of board time (advancing a virtual clock to match)."""
        steps = round(seconds * self.control_hz)
        self.clock.advance(steps * self.dt)
        for _ in range(steps):
            self.step()

    def run_until(self, predicate: Callable[[Emulator], bool], timeout: float) -> bool:
        """Step until ``predicate(self)`` holds or ``timeout`` seconds of board time pass."""
        for _ in range(round(timeout * self.control_hz)):
            if predicate(self):
                return True
            self.clock.advance(self.dt)
            self.step()
        return predicate(self)

    def due_steps(self) -> int:
        """Control periods between emulator time and the clock (what :meth:`sync` would run)."""
        target_us = int((self.clock.now() - self._t0) * 1_000_000)
        return max(0, (target_us - self.now_us) // self._dt_us)

    def sync(self, planned_s: float = 0.0) -> int:
        """Catch up with the clock; returns the steps run.

        A host that fell more than ``firmware.stall_halt_ms`` behind (a suspended process, a
        swapped-out machine) does not get the lost time replayed in a burst: the board halts
        like a CPU under a debugger. Its clock pauses where it was, nothing runs for the gap,
        and input that arrived meanwhile is decoded at the resume instant in arrival order.

        ``planned_s``: how far behind the caller chose to let the board fall (the real-time
        loop's sleep). That much is run as usual; only lateness beyond it counts as a stall,
        and the board halts over that part of the gap.
        """
        lag_us = int((self.clock.now() - self._t0) * 1_000_000) - self.now_us
        late_us = lag_us - int(planned_s * 1_000_000)
        if late_us > self._halt_us:
            self._halt(late_us)
            lag_us -= late_us
        n = lag_us // self._dt_us if lag_us > 0 else 0
        for _ in range(n):
            self.step()
        return n

    def resume_clock(self) -> None:
        """Start counting board time from now (the real-time loop starts or restarts).

        Whatever passed since the emulator was made or last served (start-up work, a loop that
        was not running) is not board time and not a stall: the board was simply not running.
        """
        self._t0 = self.clock.now() - self.now_us / 1_000_000

    def _halt(self, lag_us: int) -> None:
        """The host stalled for ``lag_us``: pause board time over the gap and count it."""
        self._t0 += lag_us / 1_000_000
        ms = lag_us / 1000.0
        self.stalls += 1
        self.stalled_ms += ms
        self.last_stall_ms = ms
        for listener in list(self.stall_listeners):
            listener(ms)

    def seconds_to_next_step(self) -> float:
        """Wall seconds until the next control period is due."""
        next_us = self.now_us + self._dt_us
        return max(0.0, self._t0 + next_us / 1_000_000 - self.clock.now())

    def seconds_to_next_output(self) -> float:
        """Wall seconds until the next motor frame or telemetry line (the daemon's wake-up)."""
        hz = max(
            self.profile.firmware.motor_hz,
            self.profile.telemetry.hz,
            self.profile.rc.frame_hz if self.rc.up else 0,
        )
        period_us = 1_000_000 // hz
        phase = self.board_ms * 1000 % period_us if self.board_on_us is None else 0
        # The tick at board time T runs once the clock passes T + one control period.
        next_us = self.now_us + (period_us - phase if phase else 0) + self._dt_us
        delay = self._t0 + next_us / 1_000_000 - self.clock.now()
        return max(0.0, min(delay, self.serial.seconds_to_next_release()))

    # ================================================================== outputs
    def add_listener(self, listener: Listener) -> None:
        """Call ``listener`` with every emission from now on."""
        self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        if listener in self._listeners:
            self._listeners.remove(listener)

    def dispatch(self) -> None:
        """Send what the board has emitted so far (wire, listeners) now, not at the next step."""
        self._dispatch()

    def _dispatch(self) -> None:
        if not self.board.pending:
            return
        items = self.board.drain()
        for item in items:
            if (
                item.kind == "event" and item.data.get("ev") == "armed" and self.profile.support.release_on_arm
            ) and self.robot.held:
                self.robot.release()
            if self.keep_outputs:
                self.outputs.append(item)
            if item.wire is not None:
                self.serial.board_tx(item.wire)
            for listener in list(self._listeners):
                listener(item)

    def control_emission(self, data: dict[str, Any]) -> None:
        """Announce a control-plane action (fault set/clear, RC, supports) to every listener."""
        item = Emission("control", self.board_ms, data, None)
        if self.keep_outputs:
            self.outputs.append(item)
        for listener in list(self._listeners):
            listener(item)

    def events(self) -> list[dict[str, Any]]:
        """Events kept so far (virtual-clock emulators keep every emission)."""
        return [e.data for e in self.outputs if e.kind == "event"]

    def wire_bytes(self) -> bytes:
        """Everything the board sent on the serial port so far."""
        return b"".join(e.wire for e in self.outputs if e.wire is not None)

    # ================================================================== inputs
    def feed(self, data: bytes) -> None:
        """Bytes from the Jetson, arriving now (through the serial line and its faults)."""
        self.serial.from_client(data)

    def deliver_to_board(self, data: bytes) -> None:
        """Bytes that made it across the serial line: the firmware decodes them now."""
        if self.board_on_us is not None:
            return
        self.board.feed(data, self.board_ms)
        self._dispatch()

    def clear_partial_command(self) -> None:
        """Forget a half-received command line (``serial.clear_partial_on_open``: a new client)."""
        self.board.decoder.reset()

    # ================================================================== resets
    def _new_board(self, reset: ResetKind) -> Board:
        """A fresh firmware, handed every input pin a fault holds active (before it boots).

        A new board's lines are all inactive, so only the active ones are set.
        """
        board = Board(self.profile, reset=reset)
        if self.faults:
            from esp32emu.faults import FAULTS  # set by a command: loaded with esp32emu.commands

            for spec in FAULTS.values():
                if spec.board_pin is not None and spec.name in self.faults:
                    spec.board_pin(board, True, 0)
        return board

    def boot_new_board(self, reset: ResetKind) -> None:
        """Power the board up afresh after ``reset`` (banner, boot, recalibration, state lost)."""
        self.imu.reboot()  # every power cycle of the IMU draws a new gyro bias
        self.board = self._new_board(reset)
        self._board_boot_us = self.now_us
        self.boots += 1
        self.serial.board_reset()  # a USB CDC port vanishes before the new firmware prints
        self.board.boot()
        self._dispatch()

    def brownout(self, off_ms: float) -> None:
        """Supply dip: the board dies now and boots after ``off_ms``."""
        if off_ms <= 0:
            self.boot_new_board("brownout")
        else:
            self.board_on_us = self.now_us + int(off_ms * 1000)
            # A USB CDC port vanishes with the power; the boot's own reset restarts the
            # enumeration delay, so it is back off_ms + enumeration_ms from now.
            self.serial.board_reset()

    # ================================================================== commands
    def apply(self, command: str, args: Mapping[str, Any] | None = None) -> dict[str, Any]:
        """Validate and apply one command of :data:`esp32emu.commands.COMMANDS`; returns the reply's fields.

        The one way to act on the board from outside: the control socket, ``ctl``, scenarios,
        the TUI, the pytest handle and the methods below all come through here. ``args`` are
        the command's fields as JSON values (``{"deg": 5}``; a ``cmd`` key is ignored). Every
        field is checked before anything changes: a bad one raises ControlRefused (FaultError
        for a fault's) naming the verb, the field, the value and what is allowed.
        """
        # On first use, not at start-up: building the catalogues' dataclasses costs 61 M of the
        # 638 M instructions of importing the emulator and the daemon (callgrind, Python 3.11).
        from esp32emu.commands import command as command_spec

        spec = command_spec(command)
        if spec.apply is None:  # pragma: no cover - every core command has one
            raise ControlRefused(f"cmd {command!r} is not a board command")
        return spec.apply(self, spec.validate(args or {}))

    def set_fault(self, name: str, **params: Any) -> dict[str, Any]:
        """Activate a fault (``fault``); returns its full parameters, defaults included."""
        full: dict[str, Any] = self.apply("fault", {"name": name, "params": params})["params"]
        return full

    def clear_fault(self, name: str) -> bool:
        """Deactivate a fault (``clear``); returns whether it was active."""
        return bool(self.apply("clear", {"name": name})["was_active"])

    def set_rc(self, *, up: bool | None = None, channels: dict[int, int] | None = None) -> None:
        """Bring the RC link up/down and/or set channels, 1-based number -> µs (``rc``)."""
        self.apply("rc", {"up": up, "channels": channels})

    def hold(self, angle_deg: float = 0.0) -> None:
        """Pick the robot up and hold it still at ``angle_deg`` pitch (``hold``)."""
        self.apply("hold", {"deg": angle_deg})

    def stand(self) -> None:
        """Pick the robot up and set it upright on its stand (``stand``: held still at 0 deg, wheels stopped).

        What a person does after an e-stop or a kill let it fall: it can then be armed again.
        """
        self.apply("stand")

    def release(self) -> None:
        """Let go of the robot (``release``)."""
        self.apply("release")

    def push(self, impulse_ns: float) -> None:
        """Horizontal impulse at the body's centre of mass, N·s, + forward (``push``)."""
        self.apply("push", {"ns": impulse_ns})

    def reset(self, kind: ResetKind = "software") -> None:
        """Reset the board (``reset``). ``software``: the firmware says ``disarmed reset`` first."""
        self.apply("reset", {"kind": kind})

    def ensure_world(self) -> World:
        """The realistic world's parts, built as the profile describes them if it had none (a live
        fault of the world on the ideal default profile)."""
        if self.world is None:
            self.world = World(self.profile, self.robot, self.seed)
        return self.world

    def set_state_of_charge(self, soc: float | None) -> None:
        """Set the pack's charge (``battery_low``); None puts back the charge it had before, with
        the ESC's cut-off re-armed, or the profile's pack that never empties."""
        world = self.ensure_world()
        if soc is None:
            world.restore_charge(self.robot)
        else:
            world.set_charge(self.robot, soc)

    # ================================================================== snapshot
    def state(self) -> dict[str, Any]:
        """An immutable-by-copy snapshot for ``ctl state``, the TUI and tests."""
        snap = self.board.snapshot()
        r = self.robot
        world = self.world
        snap.update(
            profile=self.profile.name,
            ports=list(self.ports),
            files={name: dict(entry) for name, entry in self.files.items()},
            board_on=self.board_on_us is None,
            uptime_ms=self.now_ms,
            boots=self.boots,
            faults={k: dict(v) for k, v in self.faults.items()},
            rc_up=self.rc.up,
            rc_tx_channels=list(self.rc.channels),
            robot={
                "pitch": round(r.pitch_deg, 3),
                "pitch_rate": round(r.pitch_rate_dps, 3),
                "x": round(r.x_m, 4),
                "v": round(r.v_mps, 4),
                "heading": round(r.heading_deg, 3),
                "yaw_rate": round(r.yaw_rate_dps, 3),
                "battery_v": round(r.battery_v, 3),
                "held": r.held,
                "roll": round(r.roll_deg, 3),
                "slipping": r.slipping,
                "soc": None if world is None or world.battery is None else round(world.battery.soc, 5),
                "esc_cut_out": world is not None and world.esc is not None and world.esc.cut_out,
            },
            serial=self.serial.stats(),
            stalls={
                "count": self.stalls,
                "total_ms": round(self.stalled_ms, 1),
                "last_ms": round(self.last_stall_ms, 1),
            },
        )
        for name, section in self.state_sections.items():
            snap[name] = section()
        return snap
