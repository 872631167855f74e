"""One board served in real time on a thread of the user's process: the daemon without a pty.

:class:`InProcessBoard` assembles what ``esp32emu --pty`` assembles — an emulator on the
monotonic clock, the daemon's selector :class:`~esp32emu.runtime.Loop` pacing it, a transport
on its serial line, a ``--record`` file — and runs the loop on a background thread instead
of the main one. Everything that touches the emulator runs on that thread, as in the daemon:
the client's bytes and every control request are handed to it
(:meth:`~esp32emu.runtime.Loop.call_soon_threadsafe`) and it hands the answers back. So the
board keeps its real-time behaviour (1 kHz control, 50 Hz telemetry, the 500 ms arming
hold) while the user's code blocks in ``read`` or does anything else.

The control plane is the control socket's, minus the socket: :meth:`InProcessBoard.request`
takes the same verbs with the same validation and gives the same replies (``esp32emu ctl``'s
words through :meth:`InProcessBoard.ctl`). ``subscribe`` is the socket's stream and has no
meaning here (read the port, or :meth:`InProcessBoard.call` an ``emu.add_listener``);
``shutdown`` stops the board, and the port then raises ``SerialException``.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import shlex
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from esp32emu.clock import MonotonicClock
from esp32emu.control.verbs import ControlVerbs
from esp32emu.emulator import Emulator
from esp32emu.errors import ControlError, ControlRefused, ControlUnreachable
from esp32emu.runtime import Loop
from esp32emu.served_files import ServedFiles
from esp32emu.transports.inprocess import InProcessTransport
from esp32emu.urlhandler.url import BoardUrl

__all__ = ["IN_PROCESS_REFUSED", "InProcessBoard", "STOP_TIMEOUT_S"]

T = TypeVar("T")

#: Seconds :meth:`InProcessBoard.close` waits for the board's thread to end.
STOP_TIMEOUT_S = 30.0
#: Control verbs of the socket that mean nothing without one, and what to do instead.
IN_PROCESS_REFUSED = {
    "subscribe": "subscribe: the control stream is the socket's; in process, read the port, or "
    "board.call(lambda emu: emu.add_listener(fn)) to have fn(emission) called on the board's thread",
}

log = logging.getLogger("esp32emu.urlhandler")


class InProcessBoard(ControlVerbs):
    """A board, its loop and the thread that runs it; :meth:`start` it, :meth:`close` it.

    The :class:`~esp32emu.control.verbs.ControlVerbs` methods (``state()``, ``fault(...)``,
    ``stand()``...) work as on a :class:`~esp32emu.testing.handle.BoardHandle`.
    """

    def __init__(self, settings: BoardUrl) -> None:
        self.settings = settings
        self.emu = Emulator(settings.load_profile(), clock=MonotonicClock(), seed=settings.seed)
        self.emu.keep_outputs = False
        # A wrong client baud shows up only as garbage on the wire: say it where a person looks.
        self.emu.serial.notice_handlers.append(log.warning)
        self.emu.stall_listeners.append(self._report_stall)
        self.loop = Loop(self.emu)
        self.transport = InProcessTransport(self.emu.serial, self.loop, endpoint=settings.url)
        self.files = ServedFiles(self.emu)
        self._closers: list[Callable[[], None]] = []
        self._thread = threading.Thread(target=self._serve, name=f"esp32emu board {settings.url}", daemon=True)
        self._lock = threading.Lock()
        self._stopped = False
        #: Why the board's loop ended by itself (an exception in it), or None.
        self.failure: BaseException | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Open the port and the record file, and start the board's thread."""
        self.emu.ports = [self.transport.start()]
        if self.settings.record:
            from esp32emu.record import open_recorder

            self.files.add("record", self.settings.record)
            recorder = open_recorder(
                self.settings.record, self.emu, on_error=lambda error: self.files.stopped("record", error)
            )
            self._closers.append(recorder.close)
        from esp32emu.plant.imu import preload_noise

        preload_noise()  # before the board's clock starts, as the daemon does
        import esp32emu.control.protocol  # noqa: F401  (the first request must not wait on the import)

        self._thread.start()

    def _serve(self) -> None:
        try:
            self.loop.run()
        except BaseException as exc:  # the board stops; the port says so instead of hanging
            self.failure = exc
            log.error("esp32emu: the board behind %s stopped: %r", self.settings.url, exc)
        finally:
            why = "the board was shut down" if self.failure is None else f"the board stopped: {self.failure!r}"
            self.transport.stopped(why)

    @property
    def running(self) -> bool:
        """Whether the board's thread is serving."""
        return self._thread.is_alive()

    def close(self) -> None:
        """Stop the board's thread and release everything (idempotent; any thread but the board's)."""
        with self._lock:
            if self._stopped:
                return
            self._stopped = True
        self.loop.stop()
        if self._thread.ident is not None and self._thread is not threading.current_thread():
            self._thread.join(STOP_TIMEOUT_S)
        for closer in self._closers:
            with contextlib.suppress(Exception):
                closer()
        self.transport.close()
        self.loop.close()

    def _report_stall(self, ms: float) -> None:
        log.warning(
            "esp32emu: host stalled %.0f ms; the board halted (clock paused) and resumes at t=%d ms",
            ms,
            self.emu.board_ms,
        )

    # ------------------------------------------------------------------ the board's thread
    def call(self, fn: Callable[[Emulator], T], timeout: float | None = 60.0) -> T:
        """``fn(emulator)`` on the board's thread, caught up with the clock; returns its result.

        The one safe way to touch the emulator from another thread (its exception is raised here).

        Raises:
            ControlUnreachable: the board is not running (or stopped while ``fn`` waited).
            TimeoutError: no answer within ``timeout`` seconds.
        """
        if threading.current_thread() is self._thread:
            return fn(self.emu)
        if self._stopped or not self.running:
            raise ControlUnreachable(f"the board behind {self.settings.url} is not running")
        future: concurrent.futures.Future[T] = concurrent.futures.Future()

        def run() -> None:
            if not future.set_running_or_notify_cancel():
                return
            try:
                self.emu.sync()
                future.set_result(fn(self.emu))
            except BaseException as exc:  # the caller gets it; the board serves on
                future.set_exception(exc)

        self.loop.call_soon_threadsafe(run)
        waited = 0.0
        while True:
            try:
                return future.result(timeout=0.25)
            except concurrent.futures.TimeoutError:
                waited += 0.25
                if not self.running:
                    future.cancel()
                    raise ControlUnreachable(f"the board behind {self.settings.url} stopped") from None
                if timeout is not None and waited >= timeout:
                    future.cancel()
                    url = self.settings.url
                    raise TimeoutError(f"the board behind {url} did not answer in {timeout:g} s") from None

    # ------------------------------------------------------------------ control
    def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One control request, as ``{"cmd": cmd, **fields}`` on the control socket.

        Returns the reply; raises :class:`~esp32emu.errors.ControlRefused` with the socket's
        own message when it would answer ``"ok": false``.
        """
        reply = self.call(lambda emu: self._handle({"cmd": cmd, **fields}))
        if not reply.get("ok"):
            raise ControlRefused(str(reply.get("error", "request failed")))
        return reply

    def ctl(self, words: str | Sequence[str]) -> dict[str, Any]:
        """``esp32emu ctl``'s words: ``board.ctl("fault imu_noise factor=5")``; returns the reply."""
        from esp32emu.control.actions import ctl_request

        argv = shlex.split(words) if isinstance(words, str) else list(words)
        if not argv:
            raise ControlRefused("ctl: no action given")
        cmd, fields = ctl_request(argv[0], argv[1:])
        return self.request(cmd, **fields)

    def _handle(self, req: dict[str, Any]) -> dict[str, Any]:
        """One request on the board's thread, as the control server handles it."""
        from esp32emu.control.actions import ACTIONS, spec_for
        from esp32emu.control.protocol import handle_request

        try:
            cmd = req["cmd"]
            if not isinstance(cmd, str):
                raise ControlRefused('a request is a JSON object with a "cmd" string')
            spec_for(cmd)  # unknown: the known verbs are listed
            if cmd in IN_PROCESS_REFUSED:
                raise ControlRefused(IN_PROCESS_REFUSED[cmd])
            if cmd == "shutdown":  # the board stops as the daemon does, after this reply
                ACTIONS["shutdown"].validate(req)
                self.loop.stop()
                return {"ok": True, "shutdown": True}
            return handle_request(self.emu, req)
        except ControlError as exc:
            return {"ok": False, "error": str(exc)}
