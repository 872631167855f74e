"""Who has a tty device open: every ``open``/``close`` of the node, from inotify.

A pty master cannot tell reliably when its slave is opened or closed: ``POLLHUP`` on the master
is a level, so a client that closes and reopens between two polls is never noticed, and a
poll loop costs wake-ups while nobody is connected. inotify reports every ``open(2)`` and
every last ``close(2)`` of the device node as a queued event, in order, the moment it happens,
whatever program made it (a C termios program, socat, picocom, pyserial). The pty transport
counts them to know when the first client arrives and the last one leaves.

Linux only (like the pty transport); the syscalls are reached through ``ctypes`` because the
standard library has no inotify binding.
"""

from __future__ import annotations

import ctypes
import os
import struct

__all__ = ["OpenWatch", "WatchError"]

_IN_CLOSE_WRITE = 0x00000008
_IN_CLOSE_NOWRITE = 0x00000010
_IN_OPEN = 0x00000020
_IN_Q_OVERFLOW = 0x00004000
_IN_IGNORED = 0x00008000
_EVENT = struct.Struct("iIII")  # wd, mask, cookie, len (then len bytes of name)

_libc: ctypes.CDLL | None = None


class WatchError(OSError):
    """inotify is not available or the node cannot be watched."""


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


class OpenWatch:
    """Counts the processes' open files on one device node.

    Args:
        path: the node to watch (``/dev/pts/N``); opens made through a symlink count too.
    """

    def __init__(self, path: str) -> None:
        lib = _lib()
        fd = lib.inotify_init1(os.O_NONBLOCK | os.O_CLOEXEC)
        if fd < 0:
            err = ctypes.get_errno()
            hint = " (too many inotify instances: raise fs.inotify.max_user_instances)" if err == 24 else ""
            raise WatchError(err, f"pty: cannot watch the port for clients: inotify_init1: {os.strerror(err)}{hint}")
        wd = lib.inotify_add_watch(fd, os.fsencode(path), _IN_OPEN | _IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE)
        if wd < 0:
            err = ctypes.get_errno()
            os.close(fd)
            raise WatchError(err, f"inotify_add_watch {path}: {os.strerror(err)}")
        self.fd = fd
        #: Open files on the node right now, as far as the events tell.
        self.count = 0
        #: Set when the kernel's event queue overflowed (the count may be off).
        self.overflowed = False

    def read_changes(self) -> list[int]:
        """Consume queued events; returns the open count after each one, in order.

        ``[1, 0, 1]`` means: a client opened, closed, and another opened, all since the last
        call — the caller sees the close between the two opens even though it was brief.
        """
        counts: list[int] = []
        while True:
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                return counts
            except OSError:
                return counts
            if not data:
                return counts
            offset = 0
            while offset + _EVENT.size <= len(data):
                _, mask, _, name_len = _EVENT.unpack_from(data, offset)
                offset += _EVENT.size + name_len
                if mask & _IN_OPEN:
                    self.count += 1
                    counts.append(self.count)
                if mask & (_IN_CLOSE_WRITE | _IN_CLOSE_NOWRITE):
                    self.count = max(0, self.count - 1)
                    counts.append(self.count)
                if mask & _IN_Q_OVERFLOW:
                    self.overflowed = True
                if mask & _IN_IGNORED:
                    pass  # the node went away (the pair is being closed)

    def close(self) -> None:
        if self.fd >= 0:
            try:
                os.close(self.fd)
            finally:
                self.fd = -1
