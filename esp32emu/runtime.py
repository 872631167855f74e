"""The real-time shell: one selector loop that owns the board.

Everything that touches the emulator runs on this loop's thread: transports, the control
socket and timers are callbacks, so the model needs no locks. The loop sleeps until the next
board output is due (motor frame, telemetry line, RC frame, delayed byte) or an fd is ready;
it catches the emulator up with the clock *before* handing it new input, so a command is
decoded at the board time it arrived and its reply leaves at once.
"""

from __future__ import annotations

import collections
import contextlib
import heapq
import itertools
import select
import selectors
import signal
import socket
from collections.abc import Callable
from typing import Any

from esp32emu.emulator import Emulator

__all__ = ["Loop"]

Callback = Callable[[], None]

#: Longest sleep between catch-ups. Waking more often would shorten the catch-up in front of
#: a command (the steps due before it is decoded at its own board time), but each wake-up
#: runs its steps with cold caches: at 5 ms the daemon's CPU rose by half (measured), so the
#: loop wakes for outputs (50 Hz) and at least this often.
KEEP_UP_S = 0.025

#: The sleep between catch-ups while nobody is connected (no serial client on any port, no
#: control client): the board's outputs reach nobody then, so they need not leave on time, and
#: fewer, longer batches of steps run with warm caches (a step in a batch of 100 costs half one
#: in a batch of 20; sleeping longer than this saves nothing more). Any fd that becomes ready (a
#: client opening the port, a control request) wakes the loop at once; it then runs the backlog
#: (at most this long of board time) before acting on it.
QUIET_SLEEP_S = 0.25


class Loop:
    """Selector loop with timers, signal handling and emulator pacing.

    Args:
        emu: the emulator to keep in step with its (real) clock.
    """

    def __init__(self, emu: Emulator) -> None:
        self.emu = emu
        self.selector = selectors.DefaultSelector()
        self._timers: list[tuple[float, int, Callback]] = []
        self._seq = itertools.count()
        self._handlers: dict[int, dict[int, Callback]] = {}
        self._before_steps: set[int] = set()
        self._after_input: set[int] = set()
        self.running = False
        self.stop_requested = False
        # The wake-up is a socket pair, not a pipe: Windows selects sockets only (an in-process
        # board of esp32emu.urlhandler runs this loop wherever pyserial runs).
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self.selector.register(self._wake_r, selectors.EVENT_READ, None)
        epoll = getattr(selectors, "EpollSelector", None)
        self._epoll_fd: int | None = self.selector.fileno() if epoll and isinstance(self.selector, epoll) else None
        self._epoll_list = [] if self._epoll_fd is None else [self._epoll_fd]
        self.on_tick: list[Callback] = []
        #: Callbacks handed over by other threads (:meth:`call_soon_threadsafe`), run in order.
        self._handed_over: collections.deque[Callback] = collections.deque()
        # Wake at least this often, to keep the catch-up in front of a command short.
        self.max_sleep_s = KEEP_UP_S
        #: Whether nobody is connected (set by the daemon); the loop then sleeps QUIET_SLEEP_S.
        self.quiet: Callable[[], bool] | None = None
        self.quiet_sleep_s = QUIET_SLEEP_S

    # ------------------------------------------------------------------ fds
    def _update(self, fd: int) -> None:
        handlers = self._handlers.get(fd, {})
        mask = 0
        for event in handlers:
            mask |= event
        try:
            if mask:
                try:
                    self.selector.modify(fd, mask, fd)
                except KeyError:
                    self.selector.register(fd, mask, fd)
            else:
                self.selector.unregister(fd)
        except (KeyError, ValueError, OSError):
            pass
        if not handlers:
            self._handlers.pop(fd, None)

    def add_reader(self, fd: int, callback: Callback, *, before_steps: bool = False, after_input: bool = False) -> None:
        """Call ``callback`` when ``fd`` is readable.

        ``before_steps``: call it as soon as the loop wakes, before the board runs the steps
        that fell due while it slept (up to a millisecond of work). Only for callbacks that
        must not wait and do not touch the board (the pty's close notice flushes the port).

        ``after_input``: call it after every other ready fd of the same wake-up. For requests
        about the board (the control socket): a client that wrote to the port and then asks
        ``state`` gets an answer that counts what it wrote, even when one wake-up found both.
        """
        self._handlers.setdefault(fd, {})[selectors.EVENT_READ] = callback
        for flag, fds in ((before_steps, self._before_steps), (after_input, self._after_input)):
            if flag:
                fds.add(fd)
            else:
                fds.discard(fd)
        self._update(fd)

    def remove_reader(self, fd: int) -> None:
        self._handlers.get(fd, {}).pop(selectors.EVENT_READ, None)
        self._before_steps.discard(fd)
        self._after_input.discard(fd)
        self._update(fd)

    def add_writer(self, fd: int, callback: Callback) -> None:
        self._handlers.setdefault(fd, {})[selectors.EVENT_WRITE] = callback
        self._update(fd)

    def remove_writer(self, fd: int) -> None:
        self._handlers.get(fd, {}).pop(selectors.EVENT_WRITE, None)
        self._update(fd)

    # ------------------------------------------------------------------ timers
    def call_later(self, delay: float, callback: Callback) -> None:
        """Run ``callback`` after ``delay`` seconds of the emulator's clock."""
        heapq.heappush(self._timers, (self.emu.clock.now() + delay, next(self._seq), callback))

    def call_soon_threadsafe(self, callback: Callback) -> None:
        """Run ``callback`` on the loop's thread at its next wake-up, which this causes at once.

        The only way in for another thread (an in-process client of the board, see
        :mod:`esp32emu.urlhandler`): everything else here belongs to the loop's thread, so the
        board needs no locks. Callbacks run after the board has caught up with the clock.
        """
        self._handed_over.append(callback)  # deque.append is atomic
        with contextlib.suppress(OSError):  # a full socket buffer already holds a wake-up
            self._wake_w.send(b"x")

    # ------------------------------------------------------------------ control
    def stop(self, *_: Any) -> None:
        """Ask the loop to end (safe from a signal handler, also before :meth:`run`)."""
        self.stop_requested = True
        self.running = False
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def install_signal_handlers(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
            signal.signal(sig, self.stop)

    def run(self) -> None:
        """Serve until :meth:`stop` (returns at once if a stop came before)."""
        self.running = not self.stop_requested
        emu = self.emu
        emu.resume_clock()
        while self.running:
            if self.quiet is not None and self.quiet():
                timeout = min(self.quiet_sleep_s, emu.serial.seconds_to_next_release())
            else:
                timeout = min(emu.seconds_to_next_output(), self.max_sleep_s)
            if self._timers:
                timeout = min(timeout, max(0.0, self._timers[0][0] - emu.clock.now()))
            events = self._wait(timeout)
            early = self._before_steps
            if early:
                for key, mask in events:
                    if key.fd in early and mask & selectors.EVENT_READ:
                        self._handlers[key.fd][selectors.EVENT_READ]()
            # The board fell behind by the sleep on purpose: only lateness beyond it is a stall.
            emu.sync(planned_s=timeout)
            late = self._after_input
            deferred: list[int] = []
            for key, mask in events:
                fd = key.fd
                if key.data is None:
                    with contextlib.suppress(OSError):
                        self._wake_r.recv(64)
                    continue
                handlers = self._handlers.get(fd, {})
                if mask & selectors.EVENT_READ and fd not in early:
                    if fd in late:
                        deferred.append(fd)
                    elif (cb := handlers.get(selectors.EVENT_READ)) is not None:
                        cb()
                if mask & selectors.EVENT_WRITE and (cb := handlers.get(selectors.EVENT_WRITE)) is not None:
                    cb()
            for fd in deferred:
                if (cb := self._handlers.get(fd, {}).get(selectors.EVENT_READ)) is not None:
                    cb()
            handed_over = self._handed_over
            while handed_over:
                handed_over.popleft()()
            now = emu.clock.now()
            while self._timers and self._timers[0][0] <= now:
                _, _, cb = heapq.heappop(self._timers)
                cb()
            for cb in self.on_tick:
                cb()

    def _wait(self, timeout: float) -> list[tuple[selectors.SelectorKey, int]]:
        """Wait for fds or ``timeout`` seconds, to the microsecond.

        epoll counts whole milliseconds and rounds up, which would put every motor frame and
        telemetry line up to 1 ms late; sleeping the sub-millisecond rest instead leaves input
        that arrives meanwhile waiting. An epoll fd is itself pollable, so the wait is a
        ``select`` on it (microsecond timeout) and the ready events are then collected with a
        zero-timeout epoll. The other selectors (kqueue on macOS, select on Windows) take the
        timeout as it is.
        """
        if self._epoll_fd is None:
            return self.selector.select(timeout)
        if timeout > 0.0 and not select.select(self._epoll_list, (), (), timeout)[0]:
            return []
        return self.selector.select(0)

    def close(self) -> None:
        self.selector.close()
        for sock in (self._wake_r, self._wake_w):
            sock.close()
