"""How a scenario reaches the board: a real daemon in real time, or an in-process virtual clock.

``RealtimeDriver`` (the default, and the only choice with a client command) starts the real
daemon as a subprocess on a pty through :class:`~esp32emu.testing.BoardHandle`: the client
opens a real port, bytes and timing are what the Jetson would see, and the runner acts
through the control socket like ``esp32emu ctl``. ``VirtualDriver`` (``--virtual``) steps
the same firmware and plant in this process on a :class:`~esp32emu.clock.VirtualClock`:
no pty, no client, many times faster than real time and bit-for-bit repeatable, for
scenarios that only script the board.

Both expose the same small surface: scenario time in ms (board uptime), advancing it, the
actions, and append-only lists of what the board emitted.
"""

from __future__ import annotations

import abc
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, overload

from esp32emu.control.actions import Request
from esp32emu.errors import ControlRefused
from esp32emu.streams import Stream
from esp32emu.testing.handle import BoardHandle, MotorFrame, format_event

if TYPE_CHECKING:
    from esp32emu.invariants import SafetyInvariants, Violation

__all__ = ["Driver", "RealtimeDriver", "VirtualDriver"]


class Driver(abc.ABC):
    """The runner's view of a board."""

    mode = "base"
    #: How often (ms of scenario time) the runner re-checks conditions while waiting.
    poll_ms = 10.0
    port: str | None = None
    control_path: str | None = None

    @abc.abstractmethod
    def now_ms(self) -> float:
        """Scenario time: ms since the board process started."""

    @abc.abstractmethod
    def advance_to(self, ms: float) -> None:
        """Let scenario time reach ``ms`` (sleep, or step the emulator)."""

    def board_time_ms(self) -> float:
        """Board time the board's own output has shown passing, in ms (resets included).

        The same as :meth:`now_ms` where the board cannot fall behind its clock (the virtual
        one); a real daemon starved of CPU runs late, and its output says by how much.
        """
        return self.now_ms()

    def alive(self) -> bool:
        """Whether the board still runs and reports: a board that is gone shows no more time."""
        return True

    def act(self, requests: Sequence[Request]) -> None:
        """Send a step's control requests (``send``, ``fault``, ``clear``, ``rc``, ``push``, ...).

        The requests were built and checked by the action catalogue when the scenario was
        loaded, and both drivers apply them through the control socket's own dispatch
        (:func:`esp32emu.control.protocol.handle_request`).
        """
        for cmd, fields in requests:
            self.request(cmd, fields)

    def violation(self) -> Violation | None:
        """The first safety invariant the board broke, when this driver checks them (else None)."""
        return None

    @abc.abstractmethod
    def request(self, cmd: str, fields: dict[str, Any]) -> dict[str, Any]:
        """One control request; raises ControlRefused with the board's reason (ControlError if the board is gone)."""

    @abc.abstractmethod
    def stream(self, kind: str) -> Sequence[dict[str, Any]]:
        """Append-only list of ``event``/``telemetry``/``motor`` items emitted so far."""

    @abc.abstractmethod
    def last_events(self, n: int = 10) -> str:
        """The last events for a failure report."""

    @abc.abstractmethod
    def close(self) -> None:
        """Stop the board."""


class RealtimeDriver(Driver):
    """The real daemon as a subprocess, driven through its control socket."""

    mode = "realtime"

    def __init__(self, *, profile: str, seed: int, link: str | None = None, record: str | None = None) -> None:
        self.board = BoardHandle(profile=profile, seed=seed, record=record, link=link)
        self.board.start()
        self.port = link or self.board.port
        self.control_path = self.board.control_path

    def now_ms(self) -> float:
        return float(self.board.uptime_ms())

    def board_time_ms(self) -> float:
        return float(self.board.board_time_ms)

    def alive(self) -> bool:
        return self.board.reader_alive and self.board.returncode is None

    def advance_to(self, ms: float) -> None:
        delay = (ms - self.now_ms()) / 1000
        if delay > 0:
            time.sleep(delay)

    def request(self, cmd: str, fields: dict[str, Any]) -> dict[str, Any]:
        return self.board.request(cmd, **fields)

    def stream(self, kind: str) -> Sequence[dict[str, Any]]:
        if kind == Stream.EVENT:
            return self.board.events
        if kind == Stream.TELEMETRY:
            return self.board.telemetry
        return _MotorFramesAsDicts(self.board.motor_frames)

    def last_events(self, n: int = 10) -> str:
        return self.board.last_events(n)

    def close(self) -> None:
        self.board.close()


class _MotorFramesAsDicts(Sequence[dict[str, Any]]):
    """The handle's growing list of motor frames, each read as a dict when asked for.

    A read-only sequence (length, indexing, slicing and iteration all see the same frames), so
    the runner scans it like the virtual driver's plain lists without copying every frame.
    """

    def __init__(self, frames: list[MotorFrame]) -> None:
        self._frames = frames

    def __len__(self) -> int:
        return len(self._frames)

    @overload
    def __getitem__(self, i: int) -> dict[str, Any]: ...

    @overload
    def __getitem__(self, i: slice) -> list[dict[str, Any]]: ...

    def __getitem__(self, i: int | slice) -> dict[str, Any] | list[dict[str, Any]]:
        if isinstance(i, slice):
            return [f._asdict() for f in self._frames[i]]
        return self._frames[i]._asdict()


class VirtualDriver(Driver):
    """Firmware and plant in this process on a virtual clock: fast and repeatable."""

    mode = "virtual"
    poll_ms = 1.0

    def __init__(
        self,
        *,
        profile: str,
        seed: int,
        record: str | None = None,
        overrides: Sequence[tuple[str, float]] = (),
        invariants: bool = False,
    ) -> None:
        from esp32emu.clock import VirtualClock
        from esp32emu.emulator import Emulator
        from esp32emu.profile import load_profile
        from esp32emu.profile_overrides import apply_overrides

        self.emu = Emulator(apply_overrides(load_profile(profile), overrides), clock=VirtualClock(), seed=seed)
        self.checker: SafetyInvariants | None = None
        if invariants:
            from esp32emu.invariants import SafetyInvariants

            self.checker = SafetyInvariants.attach(self.emu)
        self.emu.keep_outputs = False  # the driver keeps its own lists
        self._lists: dict[str, list[dict[str, Any]]] = {"event": [], "telemetry": [], "motor": []}
        self._event_t: list[int] = []
        self.recorder = None
        if record:
            from esp32emu.record import open_recorder

            self.recorder = open_recorder(record, self.emu)
        self.emu.add_listener(self._on_emission)

    def _on_emission(self, item: Any) -> None:
        if item.kind in self._lists:
            self._lists[item.kind].append(item.data)
            if item.kind == "event":
                self._event_t.append(item.t)

    def now_ms(self) -> float:
        return float(self.emu.now_ms)

    def advance_to(self, ms: float) -> None:
        ahead_s = (ms - self.emu.now_ms) / 1000
        if ahead_s > 0:
            # At least one control step: a wait shorter than a step (``wait = 0.1``, or 1 ms on
            # a 500 Hz profile) rounded to no step at all, and the runner spun at one instant.
            self.emu.run_for(max(ahead_s, self.emu.dt))

    def violation(self) -> Violation | None:
        return self.checker.first if self.checker is not None else None

    def request(self, cmd: str, fields: dict[str, Any]) -> dict[str, Any]:
        from esp32emu.control.protocol import handle_request

        reply = handle_request(self.emu, {"cmd": cmd, **fields})
        if not reply.get("ok"):
            raise ControlRefused(str(reply.get("error")))
        return reply

    def stream(self, kind: str) -> Sequence[dict[str, Any]]:
        return self._lists[kind]

    def last_events(self, n: int = 10) -> str:
        pairs = list(zip(self._event_t, self._lists["event"], strict=True))[-n:]
        return "\n".join("  " + format_event(t, ev) for t, ev in pairs) or "  (no events yet)"

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
