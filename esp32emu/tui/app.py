"""The live dashboard: ``esp32emu tui --control PATH`` and ``esp32emu --pty --tui``.

The TUI is a control client like any other, so it can never slow the board or touch its state
except through requests: one thread reads the subscription stream (telemetry, events, motor
frames, control actions), one thread owns the request connection (key presses, plus a ``state``
poll at 10 Hz for the timers the stream does not carry), and rich's ``Live`` redraws from an
immutable :class:`~esp32emu.tui.model.Snapshot` at :data:`REFRESH_HZ`. A daemon that goes away
is shown as disconnected and reconnected to when it comes back.

``q`` ends the TUI only. In the combined mode the daemon's loop keeps the main thread (its
signal handlers and clean shutdown stay exactly as in ``esp32emu --pty``) and the TUI runs in a
thread, talking to the board through the same control socket as an external TUI would; when
the TUI ends it stops the loop, because that daemon belongs to it, so there ``q`` asks first.

Tab opens a one-line serial console: what is typed there goes to the board as a Jetson line
(the control socket's ``send``), and the answers appear in the event log.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import itertools
import os
import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from rich.console import Console, RenderableType
from rich.live import Live

from esp32emu.control.client import ControlClient, default_control_path
from esp32emu.errors import ControlError, ControlRefused
from esp32emu.streams import Stream
from esp32emu.tui.keys import QUIT, RcThresholds, Request, decode_keys, request_for
from esp32emu.tui.model import Model
from esp32emu.tui.panels import render
from esp32emu.tui.terminal import RawTerminal, restore_all

if TYPE_CHECKING:
    from esp32emu.daemon import Daemon

__all__ = ["POLL_HZ", "REFRESH_HZ", "TuiApp", "main", "run_with_daemon"]

#: Frames per second drawn by rich's refresh thread (rich sleeps this period between frames,
#: so the drawn rate is ~10 % lower).
REFRESH_HZ = 15.0
#: The ``--fps`` a user may ask for. Below 1 the dashboard is too stale to steer a board by;
#: above 60 frames outrun any terminal and only take CPU from the board (rich redraws in a thread).
FPS_RANGE = (1.0, 60.0)
#: The combined mode draws less often: its frames share the interpreter with the board's loop.
COMBINED_REFRESH_HZ = 12.0
#: ``state`` polls per second (hold progress, link ages, faults, RC transmitter).
POLL_HZ = 10.0
_STREAMS = [Stream.TELEMETRY, Stream.EVENT, Stream.MOTOR, Stream.CONTROL]
_RETRY_S = 0.5


class TuiApp:
    """One dashboard attached to one control socket.

    Args:
        control_path: the daemon's control socket.
        endpoint: the port clients open, shown in the header when known.
        on_exit: called once when the dashboard ends (the combined mode stops its daemon).
        handle_signals: turn SIGTERM/SIGHUP into a clean exit (only from the main thread).
        input_fd: where keys come from (stdin by default).
    """

    def __init__(
        self,
        control_path: str,
        *,
        endpoint: str = "",
        on_exit: Callable[[], None] | None = None,
        handle_signals: bool = True,
        input_fd: int | None = None,
        refresh_hz: float = REFRESH_HZ,
        confirm_quit: bool = False,
    ) -> None:
        self.control_path = control_path
        self.model = Model(endpoint=endpoint, control_path=control_path)
        self.on_exit = on_exit
        self.handle_signals = handle_signals
        self.input_fd = input_fd
        self.refresh_hz = refresh_hz
        self.stopping = threading.Event()
        #: ``q`` asks first when quitting also stops the board (``--pty --tui``).
        self.confirm_quit = confirm_quit
        self._quit_asked = False
        self._console: str | None = None  # the line being typed while the console has the keys
        self._keys: queue.Queue[str | Request] = queue.Queue()
        self._stream_client: ControlClient | None = None
        self._frames: deque[float] = deque(maxlen=64)
        self.frames_drawn = 0
        env = {k: v for k, v in os.environ.items() if k not in ("COLUMNS", "LINES")}  # else no resize
        self.console = Console(_environ=env)

    # ------------------------------------------------------------------ threads
    def _stream_loop(self) -> None:
        """Subscribe and feed every stream message to the model; reconnect when it drops.

        The subscription asks for the daemon's history, so the event log starts at the board's
        first ``boot`` however late the dashboard attached (the replay comes right after the
        reply, before any live message).
        """
        while not self.stopping.is_set():
            try:
                client = ControlClient(self.control_path, timeout=5.0)
            except ControlError as exc:
                self.model.set_connected(False, str(exc))
                self.stopping.wait(_RETRY_S)
                continue
            self._stream_client = client
            try:
                reply = client.subscribe(_STREAMS, history=True)
                messages = client.messages()
                replayed = int((reply.get("history") or {}).get("replayed", 0))
                self.model.on_subscribed(reply, list(itertools.islice(messages, replayed)))
                self.model.set_connected(True)
                client.sock.settimeout(None)  # blocking; close() from stop() wakes it
                for msg in messages:
                    self.model.on_message(msg)
            except (ControlError, OSError, ValueError) as exc:
                if not self.stopping.is_set():
                    self.model.set_connected(False, str(exc))
            finally:
                self._stream_client = None
                client.close()
            self.stopping.wait(_RETRY_S)

    def _request_loop(self) -> None:
        """Own the request connection: queued key presses first, else a ``state`` poll.

        A key becomes a request here, not when it is pressed, and each reply updates the model
        at once: a second press of a toggle sees the first one's effect, not a stale poll.
        """
        client: ControlClient | None = None
        rc = RcThresholds()  # the board's own, once connected
        period = 1.0 / POLL_HZ
        next_poll = 0.0
        while not self.stopping.is_set():
            try:
                key: str | Request | None = self._keys.get(timeout=max(0.0, next_poll - time.monotonic()))
            except queue.Empty:
                key = None
            req: Request | None = None
            try:
                if client is None:
                    client = ControlClient(self.control_path, timeout=2.0)
                    rc = RcThresholds.from_profile(client.request("profile")["profile"])
                if isinstance(key, tuple):  # a line from the serial console
                    req = key
                    self._perform(client, req)
                elif key is not None:
                    snap = self.model.snapshot()
                    action = request_for(key, snap.state, snap.faults, rc)
                    if isinstance(action, tuple):
                        req = action
                        self._perform(client, req)
                    elif action is None and key not in ("\r", "\n"):
                        self.model.set_status(f"key {key!r} is not bound (see the legend)")
                if time.monotonic() >= next_poll:
                    next_poll = time.monotonic() + period
                    self.model.on_state(client.request("state")["state"])
            except (ControlError, OSError, ValueError) as exc:  # daemon gone: reconnect later
                if req is not None:
                    self.model.set_status(f"✗ {req[0]} not sent: {exc}")
                if client is not None:
                    client.close()
                    client = None
                next_poll = time.monotonic() + _RETRY_S
        if client is not None:
            client.close()

    def _perform(self, client: ControlClient, req: Request) -> None:
        cmd, fields = req
        detail = _describe(fields)
        try:
            reply = client.request(cmd, **fields)
        except ControlRefused as exc:  # unreachable / timeout / OSError: the caller reconnects
            self.model.set_status(f"✗ {cmd} {detail}: {exc}")
            self.model.log(f"refused: {cmd} {detail}: {exc}", "bold red")
            return
        self.model.on_reply(cmd, fields, reply)
        self.model.set_status(f"› {cmd} {detail}".rstrip())

    # ------------------------------------------------------------------ keys
    def press(self, key: str) -> bool:
        """Handle one key; returns False when it asks to quit."""
        if self._console is not None and key != QUIT:
            self._console_key(key)
            return True
        if self._quit_asked:
            self._quit_asked = False
            if key in ("q", "y", QUIT):
                return False
            self.model.set_status("quit cancelled: the board keeps running")
            return True
        if key == "tab":
            self._console = ""
            self.model.set_console(True, "")
            self.model.set_status("serial console: type a line (A D E Z H C200,0 ...), Enter sends, Esc/Tab leaves")
            return True
        if request_for(key, {}, {}) == QUIT:
            if not self.confirm_quit:
                return False
            self._quit_asked = True
            self.model.set_status("quit stops the board too: press q or y to stop it, any other key to stay")
            return True
        self._keys.put(key)
        return True

    def _console_key(self, key: str) -> None:
        """Line editing in the serial console; Enter sends the line as the Jetson would."""
        text = self._console or ""
        if key in ("esc", "tab"):
            self._console = None
            self.model.set_console(False)
            self.model.set_status("serial console closed: keys inject faults again")
            return
        if key == "enter":
            if text.strip():
                self._keys.put(("send", {"line": text}))
                self.model.console_sent(text)
            text = ""
        elif key == "backspace":
            text = text[:-1]
        elif len(key) == 1:
            text = (text + key)[:80]
        self._console = text
        self.model.set_console(True, text)

    # ------------------------------------------------------------------ drawing
    def _frame(self) -> RenderableType:
        now = time.monotonic()
        self._frames.append(now)
        self.frames_drawn += 1
        recent = [t for t in self._frames if now - t <= 2.0]
        fps = (len(recent) - 1) / (recent[-1] - recent[0]) if len(recent) > 1 and recent[-1] > recent[0] else 0.0
        width, height = self.console.size
        return render(self.model.snapshot(fps=fps), width, height)

    # ------------------------------------------------------------------ run
    def stop(self) -> None:
        """Ask the dashboard to end (from any thread)."""
        self.stopping.set()
        client = self._stream_client
        if client is not None:
            with contextlib.suppress(OSError):
                client.sock.shutdown(2)

    def run(self) -> int:
        """Draw and read keys until ``q``, :meth:`stop`, end of input or a signal."""
        threads = [
            threading.Thread(target=self._stream_loop, name="tui-stream", daemon=True),
            threading.Thread(target=self._request_loop, name="tui-requests", daemon=True),
        ]
        for t in threads:
            t.start()
        try:
            with (
                RawTerminal(self.input_fd, handle_signals=self.handle_signals) as term,
                Live(
                    console=self.console,
                    screen=True,
                    auto_refresh=True,
                    refresh_per_second=self.refresh_hz,
                    get_renderable=self._frame,
                    redirect_stdout=False,
                    redirect_stderr=False,
                ),
            ):
                while not self.stopping.is_set():
                    try:
                        data = term.read(0.05)
                    except EOFError:
                        break
                    if not all(self.press(k) for k in decode_keys(data)):
                        break
        except KeyboardInterrupt:
            pass
        finally:
            self.stop()
            for t in threads:
                t.join(2.0)
            restore_all()
            if self.on_exit is not None:
                self.on_exit()
        return 0


def _describe(fields: dict[str, Any]) -> str:
    """``{"name": "serial_drop", "params": {"rate": 1}}`` as ``serial_drop rate=1``."""
    words = [str(fields["name"])] if "name" in fields else []
    for k, v in fields.items():
        if k == "name":
            continue
        items = v.items() if isinstance(v, dict) else [(k, v)]
        words += [f"{ik}={iv}" for ik, iv in items]
    return " ".join(words)


class _LogWriter(io.TextIOBase):
    """A ``sys.stderr`` for the combined mode: daemon messages go to the event log."""

    def __init__(self, model: Model) -> None:
        self.model = model
        self._buf = ""

    def write(self, s: str) -> int:
        self._buf += s
        while "\n" in self._buf:
            line, self._buf = self._buf.split("\n", 1)
            if line.strip():
                self.model.log(line, "yellow")
        return len(s)


def run_with_daemon(daemon: Daemon) -> int:
    """``esp32emu --pty --tui``: serve the board and show its dashboard in this terminal.

    The daemon's loop runs here, in the main thread, with its usual signal handlers (SIGINT,
    SIGTERM and SIGHUP end it cleanly); the TUI runs in a thread as a control-socket client.
    Both share one interpreter lock, so drawing a frame can delay the board's next output: the
    switch interval is shortened (the loop thread gets the lock back within ~0.1 ms instead of
    5 ms) and frames are drawn at :data:`COMBINED_REFRESH_HZ`. Measured: p99 period error of
    the 50 Hz output ~2-3 ms here against ~1 ms with ``esp32emu tui`` attached from another
    process, which is the mode to use when output timing matters.
    """
    endpoints = daemon.start()
    endpoint = endpoints[0] if endpoints else ""
    print(endpoint, flush=True)
    app = TuiApp(
        daemon.opts.control,
        endpoint=endpoint,
        on_exit=daemon.loop.stop,
        handle_signals=False,
        refresh_hz=COMBINED_REFRESH_HZ,
        confirm_quit=True,
    )
    old_stderr, old_switch = sys.stderr, sys.getswitchinterval()
    sys.stderr = _LogWriter(app.model)
    sys.setswitchinterval(0.0001)
    ui = threading.Thread(target=app.run, name="tui", daemon=True)
    try:
        ui.start()
        daemon.serve()
    finally:
        app.stop()
        ui.join(5.0)
        restore_all()
        sys.stderr = old_stderr
        sys.setswitchinterval(old_switch)
        daemon.close()
    for e in endpoints:
        print(f"esp32emu: served {e}", file=sys.stderr)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``esp32emu tui``: attach to a running daemon. Quitting never stops that daemon."""
    p = argparse.ArgumentParser(
        prog="esp32emu tui",
        description="Live dashboard of a running esp32emu board, with single-key fault injection.",
        epilog="Keys are listed at the foot of the screen; q quits the dashboard (the board keeps running).",
    )
    p.add_argument("--control", metavar="PATH", default=None, help=f"socket (default: {default_control_path()})")
    p.add_argument(
        "--fps",
        type=_fps,
        default=REFRESH_HZ,
        help=f"frames per second, {FPS_RANGE[0]:g} to {FPS_RANGE[1]:g} (default: %(default)s)",
    )
    args = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    path = args.control or default_control_path()
    try:
        ControlClient(path, timeout=2.0).close()
    except ControlError as exc:
        print(f"esp32emu tui: {exc}", file=sys.stderr)
        return 1
    if not sys.stdin.isatty() or not sys.stdout.isatty():
        print("esp32emu tui: needs a terminal (stdin and stdout)", file=sys.stderr)
        return 2
    return TuiApp(path, refresh_hz=args.fps).run()


def _fps(word: str) -> float:
    """``--fps``'s value, refused with the allowed range rather than clamped.

    A silent clamp ran ``--fps 0`` at 1 fps (and ``--fps inf`` with no pause between frames);
    a usage error tells the user what they will get.
    """
    lo, hi = FPS_RANGE
    try:
        fps = float(word)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {word!r}") from None
    if not lo <= fps <= hi:  # NaN included
        raise argparse.ArgumentTypeError(f"{word}: out of range, allowed {lo:g} to {hi:g} frames per second")
    return fps
