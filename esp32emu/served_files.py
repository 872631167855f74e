"""The files a serving daemon writes, ``--record`` and ``--log``: a write error stops the file,
never the board.

A full disk (``ENOSPC``), a file size limit (``EFBIG``), an I/O error (``EIO``) or the file
removed under the daemon: the board keeps serving its port and its control socket; the file
stops with one line on stderr, ``ctl state``'s ``files`` says ``stopped`` and why, and a
``file_stopped`` message goes out on the control stream. Nothing more is written to a stopped
file (a later write could land after a lost piece), so it keeps exactly what was written
before the error and reads back up to there.

*Removed* means that no directory entry leads to the file any more (its link count is 0):
``rm``, or another file renamed over it. Writing on would fill the disk with data nobody can
reach, so the file is closed and its space freed. A file that was only renamed or moved is
still reachable and is written on where it now is.
"""

from __future__ import annotations

import errno
import io
import os
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from esp32emu.emulator import Emulator

__all__ = ["FILE_STATES", "REMOVED", "STOPPED_ACTION", "MessageStream", "ServedFiles", "removed", "write_error_text"]

#: Why a file stopped when it was removed while being written.
REMOVED = "the file was removed (no directory entry leads to it any more)"
#: The ``state`` of a file in ``ctl state``'s ``files`` (documented in docs/control.md).
FILE_STATES = ("writing", "pending", "stopped")
#: The control-stream ``action`` that says a file stopped.
STOPPED_ACTION = "file_stopped"

#: What a stopped file's line on stderr adds, by file.
_AFTERWARDS = {
    "record": "the board serves on, and the file reads back up to the error",
    "log": "the board serves on; its messages are discarded from now on",
}


def write_error_text(exc: OSError) -> str:
    """The system's words for a write error and its name: ``No space left on device (ENOSPC)``."""
    name = errno.errorcode.get(exc.errno or 0)
    words = exc.strerror or str(exc)
    return f"{words} ({name})" if name else words


def removed(fd: int) -> bool:
    """Whether the file open at ``fd`` has no name left in any directory."""
    return os.fstat(fd).st_nlink == 0


class ServedFiles:
    """The daemon's files as ``ctl state`` shows them (``emu.files``), and the one way they stop.

    Each entry is ``{"path", "state", "error"}`` (and ``stopped_at_ms`` once stopped): ``state``
    is ``writing``, ``pending`` (the log until the daemon detaches) or ``stopped``.
    """

    def __init__(self, emu: Emulator) -> None:
        self.emu = emu

    def add(self, name: str, path: str, state: str = "writing") -> None:
        self.emu.files[name] = {"path": path, "state": state, "error": None}

    def writing(self, name: str) -> None:
        self.emu.files[name]["state"] = "writing"

    def stopped(self, name: str, error: str) -> None:
        """``name`` stopped on ``error``: say so on the control stream, then on stderr (once)."""
        entry = self.emu.files[name]
        if entry["state"] == "stopped":
            return
        entry.update(state="stopped", error=error, stopped_at_ms=self.emu.now_ms)
        # The message first: the line below may go to a log on the same full disk, whose own
        # stop must come after this one's.
        self.emu.control_emission({"action": STOPPED_ACTION, "file": name, "path": entry["path"], "error": error})
        print(f"esp32emu: --{name} {entry['path']} stopped: {error}; {_AFTERWARDS[name]}", file=sys.stderr, flush=True)


class MessageStream(io.TextIOBase):
    """The daemon's ``sys.stderr``: whole lines written to ``fd``; a write error ends the
    stream, never the daemon.

    Python's own stderr raises a write error into whatever printed (a stall report, a baud
    notice), which ended the loop and the board with it. This one calls :attr:`on_error` once
    with the error and from then on discards what it is given. With :attr:`watch_removal` (the
    ``--log`` file) it also stops once the file has been removed.
    """

    def __init__(self, fd: int) -> None:
        super().__init__()
        self._fd = fd
        self._pending = ""
        self.dead = False
        self.watch_removal = False
        #: Called once with the error that ended the stream (None: it ends in silence).
        self.on_error: Callable[[str], None] | None = None

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return "utf-8"

    def fileno(self) -> int:
        return self._fd

    def writable(self) -> bool:
        return True

    def isatty(self) -> bool:
        return not self.dead and os.isatty(self._fd)

    def write(self, text: str) -> int:
        if not self.dead:
            self._pending += text
            head, newline, self._pending = self._pending.rpartition("\n")
            if newline:
                self._emit(head + newline)
        return len(text)

    def flush(self) -> None:
        if self._pending and not self.dead:
            text, self._pending = self._pending, ""
            self._emit(text)

    def check(self) -> None:
        """End the stream now if its file has been removed (called about once a second)."""
        if self.dead or not self.watch_removal:
            return
        try:
            if removed(self._fd):
                self._fail(REMOVED)
        except OSError as exc:
            self._fail(write_error_text(exc))

    def _emit(self, text: str) -> None:
        data = memoryview(text.encode("utf-8", "backslashreplace"))
        try:
            if self.watch_removal and removed(self._fd):
                self._fail(REMOVED)
                return
            while data:
                data = data[os.write(self._fd, data) :]
        except OSError as exc:
            self._fail(write_error_text(exc))

    def _fail(self, error: str) -> None:
        self.dead = True
        self._pending = ""
        if self.on_error is not None:
            self.on_error(error)
