"""The board's serial port as a pseudo-terminal, opened by clients like ``/dev/ttyUSB0``.

Linux pty facts this module is built around (each measured):
- with no process holding the slave open, the master polls as POLLHUP continuously
  (hundreds of thousands of wake-ups a second). So the transport holds a slave file itself
  (the master then never hangs up while nobody is connected) and asks
  (:class:`~.tty_watch.OpenWatch`) whether anyone else has it open: the master hangs up
  exactly while no file is open on the slave, the kernel's own count, asked with our file
  closed for a moment. inotify events of the node (whatever program the client is) only say
  when to ask: they merge, so counting them loses a client when two opens come together;
- the kernel does not flush a pty slave's input queue on its last close (a real serial
  port's driver does): bytes the last client left unread would reach the next opener, and a
  client that does not flush on open (a plain termios program, socat, picocom) would read
  them as a burst of stale lines. So the queue is flushed (``tcflush`` on the held slave fd)
  the moment the last client closes, again when the next one arrives, and nothing is
  written while nobody has the port open. A client that reopens before the daemon has asked
  (within about a millisecond of the close) is the same session to it, and can read what the
  one before left unread;
- an exclusive claim (``TIOCEXCL``) outlives its client on a pty (the slave lives as long as
  the master): the watch drops it when it finds the port unused, as a real port's last close
  does, so the next non-root opener is not refused with EBUSY (one within that moment after
  the close, such as the claimant reopening at once, still is);
- a client that stops reading fills the slave's queue (about 20 KB: the 4 KB line
  discipline buffer and the tty flip buffers), then the master's ``write`` takes part of a
  line or nothing. Board output is then dropped **by whole lines** and counted
  (``tx_stall_lines``, also in ``tx_overflow_lines``); a line the kernel took only part of
  is finished first (when the master is writable again), so a JSON-lines reader never sees
  half a line;
- termios settings (raw mode, baud) persist across client close/reopen, and ``tcgetattr``
  on the master reports the baud the client set on the slave;
- closing the master makes every open slave fd fail with EIO (pyserial raises
  ``SerialException``), exactly what a client sees when ``/dev/ttyACM0`` vanishes; the kernel
  may hand the next pair the same ``/dev/pts/N``, so clients should follow the ``--link``;
- a master that is not read fills the line discipline (~4 KB) and the client's ``write``
  blocks: that is how a paced line pushes back on a flooding client without losing a byte;
- a pty has no modem lines: ``TIOCMSET``, ``TIOCMBIS``, ``TIOCMGET`` (pyserial's ``dtr``,
  ``rts``) fail with ENOTTY. DTR and RTS reach the board over ``--rfc2217``.

Without inotify (macOS; a Linux host out of inotify instances; ``ESP32EMU_NO_INOTIFY=1``) the
watch polls (:mod:`.tty_watch`): the transport looks every :data:`~.tty_watch.POLL_S` on a
timer, and before a write or on input once that long has passed since the last look, and
says so on stderr once. Opens and closes are noticed that much later; what the board wrote
meanwhile to a client that had left is flushed when the look finds it gone.

USB CDC re-enumeration (``serial.kind = "usb_cdc"``): a board reset closes the pair, removes
the link (udev removes ``/dev/serial/by-id/...`` too) and opens a fresh pair after
``serial.enumeration_ms``, pointing the link at it with an atomic rename.
"""

from __future__ import annotations

import array
import contextlib
import errno
import fcntl
import os
import sys
import termios
from typing import Any

from esp32emu.owned_paths import OwnedSymlink, PathInUseError
from esp32emu.port_claims import PtyPair, baud_from_termios, open_pty_pair, set_raw
from esp32emu.transports.base import Transport
from esp32emu.transports.tty_watch import POLL_S, OpenWatch

__all__ = ["AUTO_RESET_S", "PtyTransport", "baud_from_termios", "flush_unread", "set_raw"]

#: ``serial.reset_on_open``: from the client's open to the board's reset and ROM banner. The
#: auto-reset circuit fires when the client sets DTR/RTS, just before a pyserial client
#: flushes its input, and the chip needs a moment to boot; so a client that flushes on open
#: still reads the banner, as on the real board.
AUTO_RESET_S = 0.05
#: Ask again this soon after a look found nobody: a client that opened during that look cannot
#: be told from the watch's own reopen (its open merges with ours), and a launch script opens
#: the port right behind a ``stty -F`` that just closed it.
CONFIRM_S = 0.005
#: And at the latest this often, events or not.
RECHECK_S = 1.0


def flush_unread(fd: int | None) -> int:
    """Discard what a held slave's input queue holds unread, as a serial driver does on the
    last close (so the next opener reads no stale lines); the number of bytes discarded."""
    if fd is None:
        return 0
    buf = array.array("i", [0])
    try:
        fcntl.ioctl(fd, termios.FIONREAD, buf)
    except OSError:
        buf[0] = 0
    with contextlib.suppress(termios.error, OSError):
        termios.tcflush(fd, termios.TCIFLUSH)
    return buf[0]


class PtyTransport(Transport):
    """Serve the port on a pty pair; optionally maintain a symlink to the slave.

    Options:
        link: path of a symlink kept pointing at the current slave.
        on_path: called with the new slave path whenever the port (re)appears.
        pair: the first pair, opened already (by the plain start, with the link pointing at it).
    """

    name = "pty"

    def __init__(self, serial: Any, loop: Any, **options: Any) -> None:
        super().__init__(serial, loop, **options)
        self.link_path: str | None = options.get("link")
        #: The --link symlink: only ever re-pointed or removed while it still points at our pty.
        self._link = OwnedSymlink(self.link_path) if self.link_path else None
        self._started = False
        self._first_pair: PtyPair | None = options.get("pair")
        if self._first_pair is not None and self._first_pair.link is not None:
            self._link = self._first_pair.link
        self.on_path = options.get("on_path")
        self.master: int | None = None
        self.path = ""
        self._watch: OpenWatch | None = None  # holds our own slave fd: the master never hangs up
        self._away = False
        self._closed = False
        self._generation = 0  # bumps on every close, so stale timers do nothing
        self._paused = False
        self._attached = False
        self._unfinished = b""  # the rest of a line the kernel took only part of
        self._apply_scheduled = False
        self._resetting = False  # reset_on_open: the board is in its auto-reset pulse
        self._closing = False  # the last client closed; the link is told right after this output
        self._reading_hung_up = False  # the master is not read: no file on the slave (see _hung_up)
        self._said_polling = False  # the stderr line about a watch without inotify, once
        self.opens = 0
        self.enumerations = 1
        self.write_drops = 0  # bytes of whole lines dropped because the client was not reading
        self.stale_flushes = 0  # bytes removed from the slave queue when the last client left

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> str:
        self._open_pair()
        self.serial.hangup_handlers.append(self.hangup)
        self.serial.reset_handlers.append(self._board_reset)
        return self.path

    def _open_pair(self) -> None:
        baud = self.serial.config.baud
        adopted, self._first_pair = self._first_pair, None
        pair = adopted or open_pty_pair(baud)
        master, slave, self.path = pair.master, pair.slave, pair.path
        try:
            if pair.baud != baud:
                set_raw(slave, baud)  # opened before the profile was read
            self._watch = OpenWatch(master, slave, self.path)  # ours from now on
        except BaseException:
            pair.close()  # and the plain start's link with it
            raise
        self.master = master
        if self._watch.fd is not None:
            self.loop.add_reader(self._watch.fd, self._opens_noticed, before_steps=True)
        elif not self._said_polling:
            self._said_polling = True
            print(f"esp32emu: {self._watch.polling_notice()}", file=sys.stderr, flush=True)
        self.loop.add_reader(master, self._readable)
        gen = self._generation
        self.loop.call_later(self._look_period(), lambda: self._look_every(gen))
        if self._link is not None and not (adopted is not None and adopted.link is self._link):
            try:
                self._link.point_at(self.path)
            except PathInUseError as exc:
                if not self._started:
                    self._close_pair()
                    raise
                # someone put their own file there while the port was away: serve without the link
                print(f"esp32emu: {exc}; the port is {self.path}", file=sys.stderr, flush=True)
        self._started = True
        if self.on_path is not None:
            self.on_path(self.path)
        if adopted is not None:
            # A client that opened it before the watch existed sent no event: ask, and attach it
            # now, before the board's first tick (nothing is being written yet to defer to).
            self._ask(confirm=True)
            self._apply_changes()

    def _close_pair(self) -> None:
        self._detach()
        self._generation += 1
        self._paused = False
        self._reading_hung_up = False
        if self._watch is not None:
            if self._watch.fd is not None:
                self.loop.remove_reader(self._watch.fd)
            self._watch.close()
            self._watch = None
        if self.master is not None:
            self.loop.remove_reader(self.master)
            self.loop.remove_writer(self.master)
            os.close(self.master)
            self.master = None

    def close(self) -> None:
        self._closed = True
        self._away = True
        with contextlib.suppress(ValueError):
            self.serial.hangup_handlers.remove(self.hangup)
        with contextlib.suppress(ValueError):
            self.serial.reset_handlers.remove(self._board_reset)
        self._close_pair()
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.remove()

    # ------------------------------------------------------------------ clients
    def _opens_noticed(self) -> None:
        """inotify woke the loop: ask at once whether the last client left, act on it after the steps.

        Called before the board catches up on the steps due (up to a millisecond): a client
        that reopens right behind a close must find the queue already empty, and what waits
        there now is the old session's. Attaching, detaching and reading the client's last
        input happen at board time, after the catch-up.
        """
        self._closed_just_now()

    def _closed_just_now(self) -> bool:
        """Checked before each write: has the last client closed since the loop last looked?

        Applying the change means reading the master and calling the link, which must not
        happen from inside the board's output; so only the flush happens now (nothing of the
        old session may wait in the queue for the next opener) and the rest right after.
        """
        if self._closing:
            return True
        if self._watch is None or not self._watch.changed():
            return False
        self._ask(confirm=True)
        return self._closing

    def _ask(self, *, confirm: bool = False) -> None:
        """Ask the kernel whether a client has the port open (:class:`OpenWatch`); flush now if
        the last one left, attach or detach right after. ``confirm``: if nobody has, ask again
        in :data:`CONFIRM_S` (an open during the look may be hidden behind our own reopen)."""
        assert self._watch is not None
        in_use = self._watch.check()
        if self._reading_hung_up and self._watch.held is not None and self.master is not None and not self._paused:
            self._reading_hung_up = False
            self.loop.add_reader(self.master, self._readable)
        if not in_use and self._attached:
            self._closing = True
            self._flush_stale()
        if in_use != (self._attached or self._resetting) and not self._apply_scheduled:
            self._apply_scheduled = True
            self.loop.call_later(0.0, self._apply_changes)
        if confirm and not in_use:
            gen = self._generation
            self.loop.call_later(CONFIRM_S, lambda: self._ask_again(gen))

    def _ask_again(self, generation: int) -> None:
        """A timer's look: a client hidden from the last one is attached now."""
        if generation == self._generation and self._watch is not None and not self._closing:
            self._ask()

    def _look_period(self) -> float:
        """:data:`RECHECK_S` beside inotify; :data:`~.tty_watch.POLL_S` when the watch polls."""
        return POLL_S if self._watch is not None and self._watch.polling else RECHECK_S

    def _look_every(self, generation: int) -> None:
        """Ask once every :meth:`_look_period`, events or not, for as long as this pair is open."""
        if generation != self._generation:
            return
        self._ask_again(generation)
        self.loop.call_later(self._look_period(), lambda: self._look_every(generation))

    def _apply_changes(self) -> None:
        """The answer of the last look, acted on: the first client arrives, the last one leaves."""
        self._apply_scheduled = False
        self._closing = False
        if self._watch is None:
            return
        if not self._watch.in_use and self._attached:
            self._client_left()
        elif self._watch.in_use and not self._attached:
            self._client_arrived()

    def _client_arrived(self) -> None:
        assert self.master is not None
        if self._resetting:
            return
        self.opens += 1
        self._flush_stale()
        if self.serial.config.reset_on_open:
            # DTR/RTS auto-reset: the CH343 pulls EN when the port opens, and the chip's ROM
            # prints its banner only after it boots. pyserial (and others) flush their input
            # right after open; a banner written at the open itself would be flushed with it.
            self._resetting = True
            gen = self._generation
            self.loop.call_later(AUTO_RESET_S, lambda: self._reset_done(gen))
            return
        self._attach_client()

    def _attach_client(self) -> None:
        assert self.master is not None
        self._attached = True
        self.serial.attach(self.write, probe=self._termios_baud)
        self.set_client_baud(baud_from_termios(self.master))

    def _reset_done(self, generation: int) -> None:
        """The auto-reset pulse is over: the client gets the freshly booted board's output."""
        self._resetting = False
        if generation != self._generation or self.master is None or self._watch is None:
            return
        if not self._watch.in_use:
            return  # the client left while the board was in reset
        self._flush_stale()
        # Catch the old board up to now before the client is attached: what it printed while
        # the chip was in reset is no output of the new session (a loaded host can leave a
        # telemetry line due there, which the client then read before the ROM banner).
        self.board.sync()
        self._attach_client()
        self.board.reset("poweron")

    def _flush_stale(self) -> None:
        """Discard board output no client will read (what a serial driver does on last close)."""
        self.stale_flushes += flush_unread(None if self._watch is None else self._watch.held)

    def _termios_baud(self) -> int | None:
        return None if self.master is None else baud_from_termios(self.master)

    def _detach(self) -> None:
        self._attached = False
        self._closing = False
        self._unfinished = b""
        if self.master is not None:
            self.loop.remove_writer(self.master)
        self.serial.detach(self.write)

    def _client_left(self) -> None:
        self._read_input()  # what it wrote before closing still reaches the board
        self._detach()
        self._flush_stale()

    def _resume(self, generation: int) -> None:
        if generation != self._generation or self.master is None or not self._paused:
            return
        self._paused = False
        self.loop.add_reader(self.master, self._readable)
        self._readable()

    def _pause(self) -> None:
        """The paced CH343 is NAKing the host: stop reading, so the client's write blocks."""
        assert self.master is not None
        self._paused = True
        self.loop.remove_reader(self.master)
        gen = self._generation
        self.loop.call_later(self.serial.seconds_until_rx_room(), lambda: self._resume(gen))

    def _hung_up(self) -> None:
        """EIO: no file is open on the slave, not even ours (the watch could not reopen it: a
        client claimed the port during a look). The master polls readable now without end, so it
        is not read until a look has our file back."""
        assert self.master is not None
        self.loop.remove_reader(self.master)
        self._reading_hung_up = True

    def _readable(self) -> None:
        if self.master is None or self._paused:
            return
        if self._watch is not None and (self._closing or not self._attached or self._watch.changed()):
            # Input before the loop saw a close or an open: switch clients first, or the replies
            # would go to the one that left (and be flushed) instead of the one that came.
            if not self._closing:
                self._ask()
            self._apply_changes()
        self._read_input()

    def _read_input(self) -> None:
        """What the client wrote, as much as the line takes now, to the board."""
        if self.master is None or self._paused:
            return
        chunks: list[bytes] = []
        taken = 0
        while True:
            budget = self.read_budget() - taken
            if budget <= 0:
                self._pause()
                break
            try:
                data = os.read(self.master, budget)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno != errno.EIO:
                    raise
                self._hung_up()
                break
            if not data:
                break
            chunks.append(data)
            taken += len(data)
        if chunks:
            self.received(b"".join(chunks))  # the link asks termios for the baud first

    def write(self, data: bytes) -> None:
        """One line of board output: written whole, or dropped whole if the client is not reading."""
        if self.master is None or not self._attached or not data:
            return
        if self._closed_just_now():
            return
        if self._unfinished:
            self.write_drops += len(data)
            self.serial.count_stall_drop(len(data))
            return
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError:
            n = 0
        if n == 0:
            self.write_drops += len(data)
            self.serial.count_stall_drop(len(data))
        elif n < len(data):
            self._unfinished = data[n:]
            self.loop.add_writer(self.master, self._finish_line)

    def _finish_line(self) -> None:
        """The kernel has room again: send the rest of the torn line, so it arrives whole."""
        if self.master is None or not self._unfinished:
            if self.master is not None:
                self.loop.remove_writer(self.master)
            return
        try:
            n = os.write(self.master, self._unfinished)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            n = len(self._unfinished)
        self._unfinished = self._unfinished[n:]
        if not self._unfinished:
            self.loop.remove_writer(self.master)

    # ------------------------------------------------------------------ port events
    def hangup(self, ms: float) -> None:
        """The cable is pulled: the device node goes away, comes back after ``ms``."""
        self._close_pair()
        if self._link is not None:
            with contextlib.suppress(OSError):
                self._link.remove()
        self._away = True
        gen = self._generation
        self.loop.call_later(ms / 1000.0, lambda: self._come_back(gen))

    def _come_back(self, generation: int) -> None:
        if self._closed or generation != self._generation:
            return  # closed meanwhile, or a later hangup owns the comeback
        self._away = False
        self.enumerations += 1
        self._open_pair()

    def _board_reset(self) -> None:
        """Native USB: the device drops off the bus and enumerates again after the delay.

        A reset while the port is already away restarts the delay (the host sees one new
        device, ``enumeration_ms`` after the last reset).
        """
        if self.serial.config.kind == "usb_cdc" and not self._closed:
            self.hangup(self.serial.config.enumeration_ms)
