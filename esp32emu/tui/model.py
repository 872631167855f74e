"""What the dashboard knows about the board, and the immutable snapshots it renders from.

The TUI is just another control client: one connection streams telemetry, events, motor
frames and control actions, another polls ``state`` (timers, faults, RC) ten times a second
and carries the key presses. Those reader threads update a :class:`Model` under its lock; the
renderer asks for a :class:`Snapshot`, a frozen copy, so drawing never races an update and
never holds the lock while it draws.
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from esp32emu.streams import Stream

__all__ = ["LOG_LEN", "TRACE_LEN", "LogLine", "Model", "Snapshot", "describe_control", "describe_event"]

#: Telemetry samples kept for the pitch/roll trace (50 Hz: 40 s).
TRACE_LEN = 2000
#: Event-log lines kept.
LOG_LEN = 200

_EMPTY: Mapping[str, Any] = MappingProxyType({})


@dataclass(frozen=True, slots=True)
class LogLine:
    """One event-log entry: board time (ms, or None), what happened, and a style hint."""

    t: int | None
    text: str
    style: str = ""


@dataclass(frozen=True, slots=True)
class Snapshot:
    """Everything one frame shows; built by :meth:`Model.snapshot`, never mutated.

    Ages (heartbeat, RC, telemetry) are extrapolated from the poll time to ``now`` so the
    timers count up smoothly between the 10 Hz polls.
    """

    now: float
    connected: bool
    error: str | None
    state: Mapping[str, Any]
    state_age_s: float
    telemetry: Mapping[str, Any]
    motor: tuple[int, int]
    motor_hz: float
    trace: tuple[tuple[float | None, float | None], ...]
    log: tuple[LogLine, ...]
    faults: Mapping[str, Mapping[str, Any]]
    dropped: int
    status: str
    endpoint: str
    control_path: str
    fps: float = 0.0
    #: The serial console: whether it has the keyboard, the line being typed, lines sent.
    console_active: bool = False
    console_text: str = ""
    console_sent: tuple[str, ...] = ()

    def age_ms(self, key: str) -> float | None:
        """A ``*_age_ms`` value of the state, advanced by the time since the poll."""
        value = self.state.get(key)
        if value is None:
            return None
        return float(value) + (self.state_age_s * 1000.0 if self.connected else 0.0)

    def value(self, key: str, default: Any = None) -> Any:
        """A telemetry field, else the same field of the last state poll."""
        if key in self.telemetry:
            return self.telemetry[key]
        return self.state.get(key, default)


def describe_event(ev: Mapping[str, Any]) -> tuple[str, str]:
    """One board event as log text and a style (red for what stops the robot)."""
    name = str(ev.get("ev", "?"))
    rest = " ".join(f"{k}={v}" for k, v in ev.items() if k != "ev")
    style = {
        "disarmed": "bold red",
        "estop": "bold red",
        "arm_aborted": "red",
        "arm_refused": "yellow",
        "err": "yellow",
        "armed": "bold green",
        "arming": "green",
        "ready": "green",
        "boot": "bold cyan",
    }.get(name, "")
    if name == "rc" or name == "jetson":
        style = "green" if ev.get("link") in ("live", "active") else "yellow"
    return (f"{name} {rest}".strip(), style)


def describe_control(data: Mapping[str, Any]) -> tuple[str, str]:
    """A control-plane action (fault set/clear, RC, supports, reset) as log text."""
    action = data.get("action")
    if action == "fault":
        params = data.get("params") or {}
        detail = " ".join(f"{k}={v}" for k, v in params.items())
        verb = "set" if data.get("set") else "clear"
        style = "bold magenta" if data.get("set") else "magenta"
        return (f"fault {verb} {data.get('fault')} {detail}".strip(), style)
    if action == "rc":
        chans = " ".join(f"ch{k}={v}" for k, v in (data.get("channels") or {}).items())
        return (f"rc {'up' if data.get('up') else 'down'} {chans}".strip(), "cyan")
    rest = " ".join(f"{k}={v}" for k, v in data.items() if k != "action")
    return (f"{action} {rest}".strip(), "cyan")


#: Stream messages the daemon keeps in its history, and counts there: the log's position in it.
_HISTORY_KINDS = ("event", "text", "control")


def _board_message(msg: Mapping[str, Any]) -> dict[str, Any]:
    """A history message as the board emitted it, without the stream's per-delivery marks."""
    return {k: v for k, v in msg.items() if k not in ("history", "dropped")}


def _is_boot(msg: Mapping[str, Any]) -> bool:
    return msg.get("type") == Stream.EVENT and (msg.get("data") or {}).get("ev") == "boot"


@dataclass
class _Counters:
    frames: collections.deque[float] = field(default_factory=lambda: collections.deque(maxlen=64))

    def rate(self, now: float) -> float:
        recent = [t for t in self.frames if now - t <= 1.0]
        return float(len(recent))


class Model:
    """Mutable dashboard state, updated by the reader threads, read as snapshots.

    Args:
        endpoint: what clients open (the pty path), when known.
        control_path: the control socket the TUI talks to.
        clock: a monotonic time source (injected for tests).
    """

    def __init__(
        self, *, endpoint: str = "", control_path: str = "", clock: Callable[[], float] = time.monotonic
    ) -> None:
        self._lock = threading.Lock()
        self._clock = clock
        self.endpoint = endpoint
        self.control_path = control_path
        self._connected = False
        self._error: str | None = None
        self._state: Mapping[str, Any] = _EMPTY
        self._state_at = 0.0
        self._telemetry: Mapping[str, Any] = _EMPTY
        self._motor = (0, 0)
        self._motor_times = _Counters()
        self._trace: collections.deque[tuple[float | None, float | None]] = collections.deque(maxlen=TRACE_LEN)
        self._log: collections.deque[LogLine] = collections.deque(maxlen=LOG_LEN)
        self._faults: Mapping[str, Mapping[str, Any]] = _EMPTY
        self._dropped = 0
        self._status = ""
        self._boots: int | None = None
        #: Where the log stands in the daemon's event history: the index of the next event,
        #: text or control message, and the last one filed (to recognise it on a reconnect).
        self._board_index = 0
        self._last_board_msg: Mapping[str, Any] | None = None
        self._console_active = False
        self._console_text = ""
        self._console_sent: collections.deque[str] = collections.deque(maxlen=8)

    # ------------------------------------------------------------------ writers
    def set_connected(self, connected: bool, error: str | None = None) -> None:
        with self._lock:
            if connected != self._connected:
                text = "connected to esp32emu" if connected else f"lost esp32emu: {error or 'closed'}"
                self._log.append(LogLine(None, text, "green" if connected else "bold red"))
            self._connected = connected
            self._error = error

    def on_state(self, state: Mapping[str, Any]) -> None:
        """A fresh ``state`` reply (the poll, or the one a ``subscribe`` returns)."""
        frozen = MappingProxyType(dict(state))
        faults = MappingProxyType({k: MappingProxyType(dict(v)) for k, v in (state.get("faults") or {}).items()})
        with self._lock:
            self._state = frozen
            self._state_at = self._clock()
            self._faults = faults
            if self._boots is None and isinstance(state.get("boots"), int):
                self._boots = state["boots"]

    def on_subscribed(self, reply: Mapping[str, Any], history: Sequence[Mapping[str, Any]]) -> None:
        """A ``subscribe`` with history: its reply, and the messages it replayed.

        The log shows the board's events since boot, as a late subscriber sees them. On a
        reconnect to the same daemon the replay starts with what the log already has (the
        daemon's history keeps every message since it started): those are skipped. A replay
        that does not hold the last message filed, at its place, comes from another daemon (or
        follows a stream that lost messages) and is shown whole. The faults are the reply's:
        replayed fault actions are history, not news.
        """
        state = reply.get("state") or {}
        self.on_state(state)
        lost = int((reply.get("history") or {}).get("lost", 0))
        with self._lock:
            last = self._board_index - 1 - lost  # where the last message filed sits in this replay
            known = 0 <= last < len(history) and _board_message(history[last]) == self._last_board_msg
            seen = last + 1 if known else 0
            boots = state.get("boots")
            if isinstance(boots, int):  # number the replayed boots up to the current one
                self._boots = boots - sum(1 for msg in history if _is_boot(msg))
            for i, msg in enumerate(history):
                self._file_board_message(msg, show=i >= seen)
            self._board_index = lost + len(history)

    def on_message(self, msg: Mapping[str, Any]) -> None:
        """One message of the control stream."""
        kind = msg.get("type")
        with self._lock:
            dropped = msg.get("dropped")
            if isinstance(dropped, int):
                self._dropped = dropped
            if kind == Stream.TELEMETRY:
                data = msg.get("data") or {}
                self._telemetry = MappingProxyType(dict(data))
                self._trace.append((data.get("p"), data.get("r")))
            elif kind == Stream.MOTOR:
                self._motor = (int(msg.get("l", 0)), int(msg.get("r", 0)))
                self._motor_times.frames.append(self._clock())
            elif kind in _HISTORY_KINDS:
                self._file_board_message(msg)
                self._board_index += 1
                if kind == Stream.CONTROL:
                    self._apply_control(msg.get("data") or {})

    def _file_board_message(self, msg: Mapping[str, Any], *, show: bool = True) -> None:
        """An event, banner line or control action, live or replayed (``_lock`` held)."""
        kind = msg.get("type")
        data = msg.get("data") or {}
        self._last_board_msg = _board_message(msg)
        if kind == Stream.EVENT:
            if data.get("ev") == "boot" and self._boots is not None:
                self._boots += 1
                if show and self._boots > 1:  # board time restarts at 0 with every boot: say so
                    self._log.append(
                        LogLine(None, f"──── boot {self._boots}: board time restarts at 0 ────", "bold cyan")
                    )
            if show:
                self._log.append(LogLine(msg.get("t"), *describe_event(data)))
        elif kind == Stream.CONTROL and show:
            self._log.append(LogLine(msg.get("t"), *describe_control(data)))

    def _apply_control(self, data: Mapping[str, Any]) -> None:
        """Show a fault change at once, before the next state poll confirms it."""
        if data.get("action") != "fault" or not isinstance(data.get("fault"), str):
            return
        faults = dict(self._faults)
        name = data["fault"]
        if data.get("set") and name not in ("hangup", "brownout"):
            faults[name] = MappingProxyType(dict(data.get("params") or {}))
        else:
            faults.pop(name, None)
        self._faults = MappingProxyType(faults)

    def on_reply(self, cmd: str, fields: Mapping[str, Any], reply: Mapping[str, Any]) -> None:
        """A request of ours succeeded: show its effect now, before the next poll."""
        with self._lock:
            if cmd == "rc" and isinstance(reply.get("channels"), list):
                state = dict(self._state)
                state.update(rc_up=reply.get("up"), rc_tx_channels=list(reply["channels"]))
                self._state = MappingProxyType(state)
            elif cmd in ("fault", "clear"):
                data = {"action": "fault", "fault": fields.get("name"), "set": cmd == "fault"}
                self._apply_control({**data, "params": reply.get("params") or {}})

    def log(self, text: str, style: str = "") -> None:
        """A line of the TUI's own (key feedback, errors, daemon messages)."""
        with self._lock:
            self._log.append(LogLine(None, text, style))

    def set_status(self, text: str) -> None:
        with self._lock:
            self._status = text

    def set_console(self, active: bool, text: str = "") -> None:
        """The serial console's line editor (drawn at the foot of the screen)."""
        with self._lock:
            self._console_active = active
            self._console_text = text

    def console_sent(self, line: str) -> None:
        with self._lock:
            self._console_sent.append(line)

    # ------------------------------------------------------------------ reader
    def snapshot(self, *, fps: float = 0.0) -> Snapshot:
        with self._lock:
            now = self._clock()
            return Snapshot(
                now=now,
                connected=self._connected,
                error=self._error,
                state=self._state,
                state_age_s=max(0.0, now - self._state_at) if self._state_at else 0.0,
                telemetry=self._telemetry,
                motor=self._motor,
                motor_hz=self._motor_times.rate(now),
                trace=tuple(self._trace),
                log=tuple(self._log),
                faults=self._faults,
                dropped=self._dropped,
                status=self._status,
                endpoint=self.endpoint,
                control_path=self.control_path,
                fps=fps,
                console_active=self._console_active,
                console_text=self._console_text,
                console_sent=tuple(self._console_sent),
            )
