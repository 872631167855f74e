"""A board seen only through its serial port, as a scenario :class:`~esp32emu.scenario.drivers.Driver`.

:class:`PortLink` opens the port once (re-opening a real CH343 port can reset the board) and a
reader thread files every line the board prints: events, telemetry, and motor frames taken
from telemetry's ``ml``/``mr`` (the frames themselves never cross the serial line).
:class:`PortDriver` is one check's view of it: time 0 and empty streams at the check's start,
``send`` written to the port, and every other action (RC, faults, hold/push, reset) done
through a control socket when there is one, or asked of the person at the terminal.
"""

from __future__ import annotations

import contextlib
import json
import os
import select
import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

from esp32emu.control.client import ControlClient, default_control_path
from esp32emu.errors import ControlError, EmuError
from esp32emu.scenario.drivers import Driver
from esp32emu.testing.handle import board_ms_passed, format_event

__all__ = ["CONTROL_TIMEOUT_S", "CheckSkipped", "PortDriver", "PortLink", "Prompter", "discover_control"]

#: A loaded machine may keep a daemon from answering for seconds; a dead one is still noticed.
CONTROL_TIMEOUT_S = 30.0


class CheckSkipped(EmuError):
    """A step could not be done (no control socket, the person skipped or did not answer)."""


class PortLink:
    """The open port and everything the board printed on it since."""

    def __init__(self, port: str, *, baud: int = 115200) -> None:
        import serial

        try:
            self.ser = serial.Serial(port, baud, timeout=0.05)
        except (serial.SerialException, OSError, ValueError) as exc:
            raise EmuError(f"cannot open {port}: {exc}") from None
        self.port = port
        self.t0 = time.monotonic()
        self.events: list[dict[str, Any]] = []
        self.event_t: list[float] = []
        self.telemetry: list[dict[str, Any]] = []
        self.motor: list[dict[str, Any]] = []
        self.text: list[str] = []
        self._board_clock: tuple[float, int] | None = None  # (our ms, board t) of the last telemetry
        #: Board ms the telemetry's ``t`` has shown passing since the port was opened (resets
        #: included); None until a telemetry line carried one.
        self.board_elapsed_ms: int | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._reader = threading.Thread(target=self._read, name="esp32emu-conformance-port", daemon=True)
        self._reader.start()

    def now_ms(self) -> float:
        return (time.monotonic() - self.t0) * 1000.0

    def _read(self) -> None:
        buf = b""
        while not self._stop.is_set():
            try:
                chunk = self.ser.read(4096)
            except Exception:  # the port went away: the checks see silence and fail on it
                time.sleep(0.05)
                continue
            if not chunk:
                continue
            buf += chunk
            *lines, buf = buf.replace(b"\r", b"\n").split(b"\n")
            for raw in lines:
                self._file(raw.decode("latin-1").strip())

    def _file(self, text: str) -> None:
        if not text:
            return
        try:
            obj = json.loads(text) if text.startswith("{") else None
        except ValueError:
            obj = None
        if not isinstance(obj, dict):
            self.text.append(text)
        elif "ev" in obj:
            now = self.now_ms()
            # board ms since boot, from the last telemetry t (what the failure report prints)
            clock = self._board_clock
            self.event_t.append(clock[1] + now - clock[0] if clock else now)
            self.events.append(obj)
        elif "st" in obj:
            if isinstance(obj.get("t"), int):
                last = self._board_clock[1] if self._board_clock else None
                self.board_elapsed_ms = (self.board_elapsed_ms or 0) + board_ms_passed(last, obj["t"])
                self._board_clock = (self.now_ms(), obj["t"])
            self.telemetry.append(obj)
            if "ml" in obj and "mr" in obj:
                self.motor.append({"t": obj.get("t"), "l": obj["ml"], "r": obj["mr"]})

    def send(self, line: str) -> None:
        """One line to the board, as the Jetson writes it."""
        with self._write_lock:
            self.ser.write(line.encode("latin-1") + b"\n")
            self.ser.flush()

    def close(self) -> None:
        self._stop.set()
        self._reader.join(timeout=2)
        with contextlib.suppress(Exception):
            self.ser.close()


class _Tail(list):  # type: ignore[type-arg]
    """A growing list seen from index ``start`` on (what arrived since a check began)."""

    def __init__(self, items: list[Any]) -> None:
        super().__init__()
        self._items, self._start = items, len(items)

    def __len__(self) -> int:
        return len(self._items) - self._start

    def __getitem__(self, i: Any) -> Any:
        if isinstance(i, slice):
            return [self._items[self._start + j] for j in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        return self._items[self._start + i]


#: How a person does each action on real hardware. ``None``: no physical equivalent.
_PERSON: dict[str, Callable[[dict[str, Any]], str | None]] = {
    "rc": lambda f: _rc_words(f),
    "hold": lambda f: f"hold the robot still at {f['deg']:g} degrees of pitch",
    "release": lambda f: "let go of the robot",
    "push": lambda f: f"push the robot hard enough to tip it over ({f['ns']:g} N*s in the emulator)",
    "reset": lambda f: "press the board's reset (EN) button",
    "fault": lambda f: {"rc_loss": "switch the RC transmitter off (signal loss)"}.get(str(f.get("name"))),
    "clear": lambda f: {"rc_loss": "switch the RC transmitter back on"}.get(str(f.get("name"))),
}


def _rc_words(fields: dict[str, Any]) -> str:
    words = []
    if fields.get("up") is True:
        words.append("switch the RC transmitter on")
    if fields.get("up") is False:
        words.append("switch the RC transmitter off")
    names = {"5": "CH5 (arm switch)", "6": "CH6 (mode switch)"}
    for ch, us in (fields.get("channels") or {}).items():
        key = str(ch).lower().removeprefix("ch")
        pos = "ON" if int(us) > 1500 else "OFF"
        if key == "6":
            pos = "RC" if int(us) < 1300 else ("AUTO" if int(us) > 1700 else "ASSIST")
        words.append(f"set {names.get(key, 'CH' + key)} {pos} ({us} us)")
    return ", ".join(words) or "leave the RC transmitter as it is"


class Prompter:
    """Asks the person at the terminal to do a step; Enter = done, ``s`` = skip, or a timeout."""

    def __init__(self, *, timeout_s: float, stdin: TextIO | None = None, out: TextIO | None = None) -> None:
        self.timeout_s = timeout_s
        self.stdin = stdin or sys.stdin
        self.out = out or sys.stderr

    @property
    def interactive(self) -> bool:
        try:
            return os.isatty(self.stdin.fileno())
        except (AttributeError, OSError, ValueError):
            return False

    def ask(self, what: str, keepalive: Callable[[], None]) -> bool:
        """True when the person did it. ``keepalive`` runs every 200 ms meanwhile (heartbeats)."""
        self.out.write(f"\n  >>> {what}, then press Enter (s + Enter to skip; {self.timeout_s:g} s timeout): ")
        self.out.flush()
        deadline = time.monotonic() + self.timeout_s
        while time.monotonic() < deadline:
            keepalive()
            ready, _, _ = select.select([self.stdin], [], [], 0.2)
            if ready:
                answer = self.stdin.readline()
                return bool(answer) and not answer.strip().lower().startswith("s")
        self.out.write("(timed out)\n")
        return False


class PortDriver(Driver):
    """One conformance check on a :class:`PortLink`."""

    mode = "port"

    def __init__(self, link: PortLink, *, control: str | None, prompter: Prompter | None) -> None:
        self.link = link
        self.port = link.port
        self.control_path = control
        self.prompter = prompter
        self.t0 = link.now_ms()
        self._streams = {
            "event": _Tail(link.events),
            "telemetry": _Tail(link.telemetry),
            "motor": _Tail(link.motor),
        }
        self._event_start = len(link.events)
        self.skipped: str | None = None
        self.prompted = False

    def now_ms(self) -> float:
        return self.link.now_ms() - self.t0

    def board_time_ms(self) -> float:
        """The board's own time, from its telemetry ``t``: a board that runs late (an emulator
        starved of CPU) keeps a window open until its clock has passed it, as scenarios do.
        The wall clock only for a board that prints no telemetry stamps."""
        elapsed = self.link.board_elapsed_ms
        return self.now_ms() if elapsed is None else float(elapsed)

    def advance_to(self, ms: float) -> None:
        delay = (ms - self.now_ms()) / 1000
        if delay > 0:
            time.sleep(delay)

    def request(self, cmd: str, fields: dict[str, Any]) -> dict[str, Any]:
        if cmd == "send":
            self.link.send(str(fields["line"]))
            return {"ok": True}
        if self.control_path:
            with ControlClient(self.control_path, timeout=CONTROL_TIMEOUT_S) as client:
                return client.request(cmd, **fields)
        describe = _PERSON.get(cmd)
        words = describe(fields) if describe is not None else None
        if words is None:
            self.skipped = f"'{cmd} {fields.get('name', '')}'".replace(" '", "'") + " has no physical equivalent"
            raise CheckSkipped(self.skipped + " (give --control)")
        if self.prompter is None or not self.prompter.interactive:
            self.skipped = f"needs a person to {words} (no terminal; give --control)"
            raise CheckSkipped(self.skipped)
        self.prompted = True
        if not self.prompter.ask(words[0].upper() + words[1:], lambda: self.link.send("H")):
            self.skipped = f"the person did not {words}"
            raise CheckSkipped(self.skipped)
        return {"ok": True}

    def stream(self, kind: str) -> list[dict[str, Any]]:
        return self._streams[kind]

    def last_events(self, n: int = 10) -> str:
        start = max(self._event_start, len(self.link.events) - n)
        pairs = zip(self.link.event_t[start:], self.link.events[start:], strict=False)
        return "\n".join("  " + format_event(round(t), ev) for t, ev in pairs) or "  (no events in this check)"

    def close(self) -> None:
        """The port stays open for the next check."""


def _candidates(port: str, explicit: str | None) -> list[str]:
    if explicit:
        return [explicit]
    out: list[str] = []
    env = os.environ.get("ESP32EMU_CONTROL")
    if env:
        out.append(env)
    here = os.path.dirname(os.path.abspath(port))  # an emulator's --link dir holds its socket
    with contextlib.suppress(OSError):
        out += sorted(os.path.join(here, n) for n in os.listdir(here) if n.endswith(".sock"))
    out.append(default_control_path())
    return list(dict.fromkeys(out))


def discover_control(link: PortLink, explicit: str | None = None) -> str | None:
    """The control socket of the emulator behind ``link``'s port, or None (a real board).

    A socket counts only if it is provably this port's board: blank lines (which the firmware
    ignores) written to the port must show up in that daemon's ``rx_bytes``.
    """
    for path in _candidates(link.port, explicit):
        try:
            with ControlClient(path, timeout=CONTROL_TIMEOUT_S) as client:
                before = client.request("state")["state"]["serial"]["rx_bytes"]
                probe = b"\n" * 7
                with link._write_lock:
                    link.ser.write(probe)
                    link.ser.flush()
                deadline = time.monotonic() + 10.0
                while time.monotonic() < deadline:
                    after = client.request("state")["state"]["serial"]["rx_bytes"]
                    if after - before >= len(probe):
                        return path
                    time.sleep(0.05)
        except (ControlError, KeyError, TypeError, OSError):
            continue
        if explicit:
            raise EmuError(f"--control {explicit}: that daemon is not the board behind {link.port}")
    return None
