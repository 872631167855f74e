"""Whether a client has a pty's slave open, asked of the kernel itself.

Linux pty facts this module is built around (each measured):
- a pty master polls ``POLLHUP`` exactly while no file is open on its slave. That is the
  kernel's own count of the slave's users, so it cannot miss or merge an open the way events
  can; it is the answer :meth:`OpenWatch.check` gives;
- the owner of the pair must hold a slave file itself, though: a master without one polls
  ``POLLHUP`` continuously (a busy loop while nobody is connected), and the held file is what
  flushes the input a client left unread and what drops an exclusive claim (below). So to ask,
  the watch closes its own file for a moment and opens it again (``TIOCGPTPEER``, no path);
- inotify reports every ``open(2)`` and ``close(2)`` of the node, whatever program made it,
  but merges identical consecutive unread events: an open right behind another open reads as
  one (``A`` opens, ``stty -F`` opens and closes: the count says nobody). So events only say
  *when* to ask, never the answer;
- the watch's own close and reopen are events too. A mode change (``IN_ATTRIB``, the mode set
  to what it is) right after its close separates them from a client's: anything after that
  mark but the watch's own open is a client's, and the watch asks again;
- ``TIOCEXCL`` (libserial's ``SerialPort::Open`` sets it and never clears it) refuses every
  later opener without ``CAP_SYS_ADMIN``, the watch's own reopen included. On a real port the
  claim goes with the last close, because the tty goes; a pty's slave lives as long as its
  master, and the claim with it. So the watch lifts the claim while it asks, puts it back if a
  client is still there, and leaves it off when nobody is: the next user gets in, as on a real
  port.

inotify is reached through ``ctypes`` because the standard library has no binding for it.
Where it is missing (macOS has none; a Linux host out of ``fs.inotify.max_user_instances``), or
switched off with ``ESP32EMU_NO_INOTIFY=1``, the watch **polls**: :meth:`OpenWatch.changed`
says "look" once :data:`POLL_S` has passed since the last look, and the owner also looks on a
timer that often. The answer is the same kernel count; only *when* it is asked changes, so an
open or a close is noticed up to :data:`POLL_S` late, and a client that closes and reopens
within that time is the same session to the watch.
"""

from __future__ import annotations

import array
import contextlib
import ctypes
import errno
import fcntl
import os
import select
import stat
import struct
import termios
import time

__all__ = ["NO_INOTIFY_ENV", "POLL_S", "OpenWatch"]

#: Seconds between looks while the watch polls (no inotify): how late an open or close is noticed.
POLL_S = 0.05
#: Set to anything but ``""`` or ``0``: poll even where inotify works (Linux testing what a
#: system without it does).
NO_INOTIFY_ENV = "ESP32EMU_NO_INOTIFY"

_IN_ATTRIB = 0x00000004
_IN_CLOSE_WRITE = 0x00000008
_IN_CLOSE_NOWRITE = 0x00000010
_IN_OPEN = 0x00000020
_EVENT = struct.Struct("iIII")  # wd, mask, cookie, len (then len bytes of name)
#: ``ioctl(master, TIOCGPTPEER, flags)``: a new file on the slave, without its path (Linux 4.13).
_TIOCGPTPEER = 0x5441
#: ``ioctl(tty, TIOCGEXCL, &int)``: whether the tty is claimed exclusively (Linux 3.8).
_TIOCGEXCL = 0x80045440
#: Looks in a row before :meth:`OpenWatch.check` answers though clients keep opening and closing.
_MAX_LOOKS = 8
_REOPEN_FLAGS = os.O_RDWR | os.O_NOCTTY | os.O_CLOEXEC

_libc: ctypes.CDLL | None = None


def _lib() -> ctypes.CDLL:
    global _libc
    if _libc is None:
        # The interpreter is linked against libc, so dlopen(NULL) reaches inotify. Only without it
        # ask ctypes.util.find_library, which imports subprocess and tempfile and runs
        # `ldconfig -p` in a child process: milliseconds before the daemon can print its port.
        lib = ctypes.CDLL(None, use_errno=True)
        if not hasattr(lib, "inotify_init1"):
            from ctypes.util import find_library

            lib = ctypes.CDLL(find_library("c") or None, use_errno=True)
        _libc = lib
    return _libc


def _claimed(fd: int) -> bool:
    """Whether the tty behind ``fd`` is claimed exclusively (``TIOCEXCL``)."""
    buf = array.array("i", [0])
    try:
        fcntl.ioctl(fd, _TIOCGEXCL, buf)
    except OSError:
        return False
    return bool(buf[0])


def _hung_up(master: int) -> bool:
    """Whether no file is open on the master's slave (the master polls ``POLLHUP``)."""
    poller = select.poll()
    poller.register(master, select.POLLIN)
    return any(mask & select.POLLHUP for _, mask in poller.poll(0))


def _mark(path: str, mode: int) -> bool:
    """An ``IN_ATTRIB`` event on the node, changing nothing (its mode set to what it is)."""
    try:
        os.chmod(path, mode)
    except OSError:
        return False  # chowned to someone else: not ours to touch
    return True


def _watch_opens(path: str) -> tuple[int | None, str]:
    """An inotify file watching ``path``'s opens and closes, or None and why the watch must poll."""
    if os.environ.get(NO_INOTIFY_ENV, "") not in ("", "0"):
        return None, f"{NO_INOTIFY_ENV} is set"
    lib = _lib()
    if not hasattr(lib, "inotify_init1"):
        return None, "this system has no inotify"
    fd = lib.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
    if fd < 0:
        err = ctypes.get_errno()
        hint = " (too many inotify instances: raise fs.inotify.max_user_instances)" if err == errno.EMFILE else ""
        return None, f"inotify_init1: {os.strerror(err)}{hint}"
    mask = _IN_OPEN | _IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE | _IN_ATTRIB
    wd = lib.inotify_add_watch(fd, os.fsencode(path), mask)
    if wd < 0:
        err = ctypes.get_errno()
        os.close(fd)
        hint = " (too many inotify watches: raise fs.inotify.max_user_watches)" if err == errno.ENOSPC else ""
        return None, f"inotify_add_watch {path}: {os.strerror(err)}{hint}"
    return fd, ""


class OpenWatch:
    """Whether any process but this one has a pty's slave open.

    Args:
        master: the pair's master (borrowed: the caller closes it, after :meth:`close`).
        slave: a file on the slave, owned from now on (closed by :meth:`close`); see :attr:`held`.
        path: the slave's node (``/dev/pts/N``); opens made through a symlink count too.
    """

    def __init__(self, master: int, slave: int, path: str) -> None:
        fd, why_polling = _watch_opens(path)
        #: The inotify file: readable when someone opened or closed the node (time to :meth:`check`);
        #: None while the watch polls.
        self.fd = fd
        #: Why the watch polls instead of waiting for inotify ("" when it does not).
        self.polling_because = why_polling
        self._next_look = 0.0  # polling: monotonic time from which changed() says look
        self.master = master
        self.path = path
        #: Our own file on the slave (None only if reopening it failed): flush the port's input
        #: queue through it. The master never hangs up while it is open.
        self.held: int | None = slave
        #: The answer of the last :meth:`check`.
        self.in_use = False
        #: How many times the watch has looked (each :meth:`check` looks at least once).
        self.looks = 0

    @property
    def polling(self) -> bool:
        """Whether the watch polls (no inotify): its owner must look every :data:`POLL_S` itself."""
        return self.fd is None

    def polling_notice(self) -> str:
        """The line its owner prints once when the watch polls (what a user sees changes)."""
        return f"pty: {self.polling_because}; clients are noticed by looking every {POLL_S * 1000:.0f} ms instead"

    def changed(self) -> bool:
        """Consume queued events: whether anyone opened or closed the node since the last look.

        Polling: whether :data:`POLL_S` has passed since the last look (it may have).
        """
        if self.fd is None:
            return time.monotonic() >= self._next_look
        return bool(self._events())

    def check(self) -> bool:
        """Whether any process but this one has the slave open now; also kept in :attr:`in_use`.

        Looks again while clients' events arrive during a look (the answer might be old), at most
        a few times in a row; an answer after that is as old as the last look, and the next
        event asks again.
        """
        self._events()  # what happened before this look, the look sees
        self._next_look = time.monotonic() + POLL_S
        for _ in range(_MAX_LOOKS):
            self.in_use, settled = self._look()
            if settled:
                break
        return self.in_use

    def _look(self) -> tuple[bool, bool]:
        """Close our file, ask the master, open it again (see the module docstring).

        Returns the answer and whether the events since are the look's own only: what precedes
        the mark happened before the master was asked; after it only our reopen may follow. A
        client's close there cannot merge with ours (the mark is between); a client's open right
        before our reopen merges with it, but then the answer was already right. Without a mark
        (the node's mode is not ours to set) only our close and our open may have happened.
        """
        self.looks += 1
        held = self.held
        claimed = marked = False
        if held is not None:
            claimed = _claimed(held)
            if claimed:
                fcntl.ioctl(held, termios.TIOCNXCL)  # else our own reopen is refused without CAP_SYS_ADMIN
            mode = stat.S_IMODE(os.fstat(held).st_mode)
            self.held = None
            os.close(held)
            marked = self.fd is not None and _mark(self.path, mode)  # polling: no events to tell apart
        in_use = not _hung_up(self.master)
        self.held = self._reopen()
        if claimed and in_use and self.held is not None:
            fcntl.ioctl(self.held, termios.TIOCEXCL)  # the claimant is still there
        if self.fd is None:
            return in_use, True  # the kernel's count now; the next poll asks again
        ours = [_IN_OPEN] if self.held is not None else []
        masks = self._events()
        if marked:
            marks = [i for i, mask in enumerate(masks) if mask & _IN_ATTRIB]
            return in_use, bool(marks) and masks[marks[-1] + 1 :] == ours
        closed = [_IN_CLOSE_WRITE] if held is not None else []
        return in_use, masks == closed + ours

    def _reopen(self) -> int | None:
        try:
            return int(fcntl.ioctl(self.master, _TIOCGPTPEER, _REOPEN_FLAGS))
        except OSError as exc:
            if exc.errno not in (errno.EINVAL, errno.ENOTTY):
                return None  # claimed again by a client that opened during the look
        try:
            return os.open(self.path, _REOPEN_FLAGS)  # a kernel before 4.13
        except OSError:
            return None

    def _events(self) -> list[int]:
        """Masks of the queued events, oldest first (empty if none)."""
        masks: list[int] = []
        while self.fd is not None:
            try:
                data = os.read(self.fd, 4096)
            except OSError:  # BlockingIOError: nothing queued
                return masks
            if not data:
                return masks
            offset = 0
            while offset + _EVENT.size <= len(data):
                _, mask, _, name_len = _EVENT.unpack_from(data, offset)
                offset += _EVENT.size + name_len
                masks.append(mask)
        return masks

    def close(self) -> None:
        for name in ("fd", "held"):
            fd = getattr(self, name)
            if fd is not None and fd >= 0:
                with contextlib.suppress(OSError):
                    os.close(fd)
        self.fd = None
        self.held = None
