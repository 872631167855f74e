"""Paths esp32emu creates for its users (the ``--link`` symlink, the ``--control`` socket,
the ``--record`` file).

The rule: esp32emu replaces or removes only what it made. Anything else already at a path a
user named — a regular file, a directory, someone's symlink, a socket with a live server
behind it — is a :class:`PathInUseError` (the daemon exits 2) and is left untouched.

- **A symlink** is made by :class:`OwnedSymlink`, which remembers the target it set: it
  re-points or removes the link only while the link still points there, so a link another
  daemon took over (or a user replaced) survives this one's exit. A symlink already there at
  start is taken over only when it is dangling and points into ``/dev/pts`` — the leftover of
  a daemon that was killed before it could clean up (its pty is gone).
- **A socket** is claimed by :func:`claim_socket_path`: a socket file nobody accepts on (a
  crashed daemon's) is removed; :class:`OwnedSocket` removes the file at exit only if it is
  still the very socket this process bound (same device and inode).
- **A file** is opened by :func:`open_output_file`: a new file, an empty one, or one whose
  first bytes show esp32emu wrote it (an earlier recording, so a rerun of the same command
  replaces its own output). A symlink is never followed and nothing else is truncated.
- **A log** is opened by :func:`open_append_file`: a new file, or any regular file the user
  may write, appended to (appending replaces nothing). A symlink is never followed and
  nothing but a regular file is opened: a FIFO or a device is refused without being opened.
- **A directory** is never made: one esp32emu made would stay behind at exit (it cannot know
  whether the user wanted it), so a path in a missing directory is refused, naming it.
"""

from __future__ import annotations

import _socket  # Pays: `socket` would add 13.8 M instructions to the 69 M of a plain start (callgrind).
import contextlib
import errno
import os
import stat
from collections.abc import Callable

from esp32emu.errors import EmuError

__all__ = [
    "OwnedSocket",
    "OwnedSymlink",
    "PathInUseError",
    "append_file_refusal",
    "claim_socket_path",
    "describe_path",
    "missing_directory",
    "open_append_file",
    "open_output_file",
    "output_file_refusal",
]

#: Where the ptys a leftover esp32emu symlink pointed at live.
_PTY_DIR = "/dev/pts/"


class PathInUseError(EmuError):
    """Something esp32emu did not make is at a path it was asked to create."""


def describe_path(path: str) -> str:
    """What is at ``path`` right now, in words ('a regular file', 'a symlink to X', ...)."""
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return "nothing"
    except OSError as exc:
        return f"unreadable ({exc.strerror})"
    mode = st.st_mode
    if stat.S_ISLNK(mode):
        try:
            return f"a symlink to {os.readlink(path)}"
        except OSError:
            return "a symlink"
    return next((name for is_kind, name in _KINDS if is_kind(mode)), "a special file")


#: What :func:`describe_path` calls each kind of file that is not a symlink.
_KINDS: tuple[tuple[Callable[[int], bool], str], ...] = (
    (stat.S_ISREG, "a regular file"),
    (stat.S_ISDIR, "a directory"),
    (stat.S_ISSOCK, "a socket"),
    (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"),
    (stat.S_ISBLK, "a block device"),
)


def missing_directory(path: str, *, what: str, thing: str) -> str | None:
    """Why ``thing`` (``the file``, ``the socket``...) cannot be made at ``path`` because its
    directory is not there, or None when it is. esp32emu makes no directories (see above)."""
    parent = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(parent):
        return None
    there = f" ({describe_path(parent)} is there)" if os.path.lexists(parent) else ""
    return (
        f"{what} {path}: cannot create {thing}: no directory {parent}{there}; "
        "esp32emu creates no directories: make it first, or choose another path"
    )


def _pty_link_state(path: str) -> str | None:
    """What a symlink into /dev/pts at ``path`` leads to: ``"stale"`` when its pty is gone (what
    a killed daemon leaves behind), ``"live"`` when it exists (a running daemon's link, or
    another program's pty); None when ``path`` is no such symlink."""
    try:
        target = os.readlink(path)
    except OSError:
        return None
    if not target.startswith(_PTY_DIR):
        return None
    return "live" if os.path.exists(path) else "stale"


class OwnedSymlink:
    """A symlink at ``path`` this process made and keeps pointing at its current pty.

    Args:
        path: where the link goes (``--link``).
        what: the option name for messages.
    """

    def __init__(self, path: str, *, what: str = "--link") -> None:
        self.path = path
        self.what = what
        self.target: str | None = None  # what our link points at, while we have one

    def _refuse(self) -> PathInUseError:
        """The refusal, worded for what is at the path.

        A link to a pty that exists is most likely a running esp32emu's own ``--link`` (or
        another program's pty): "esp32emu did not make it" would be wrong then, and removing
        it would take the port from under that board, so the advice is another path.
        """
        if _pty_link_state(self.path) == "live":
            return PathInUseError(
                f"{self.what} {self.path}: {describe_path(self.path)} is already there and that pty is live, "
                f"probably another running esp32emu's (or another program's); "
                f"give this one another {self.what} path"
            )
        return PathInUseError(
            f"{self.what} {self.path}: {describe_path(self.path)} is already there and esp32emu did not make it; "
            "remove it or choose another path"
        )

    def point_at(self, target: str) -> None:
        """Create the link, or re-point ours atomically (a client never sees it missing).

        Raises:
            PathInUseError: something esp32emu does not own is at the path (left untouched).
        """
        if self.target is not None and self._still_ours():
            tmp = f"{self.path}.tmp{os.getpid()}"
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            os.symlink(target, tmp)
            try:
                os.replace(tmp, self.path)
            except OSError:
                with contextlib.suppress(OSError):
                    os.unlink(tmp)
                raise
            self.target = target
            return
        self.target = None
        if os.path.lexists(self.path):
            if _pty_link_state(self.path) != "stale":
                raise self._refuse()
            os.unlink(self.path)
        missing = missing_directory(self.path, what=self.what, thing="the symlink")
        if missing is not None:
            raise PathInUseError(missing)
        try:
            os.symlink(target, self.path)  # fails, never overwrites, if something appeared meanwhile
        except FileExistsError:
            raise self._refuse() from None
        except OSError as exc:
            raise PathInUseError(f"{self.what} {self.path}: cannot create the symlink: {exc.strerror}") from None
        self.target = target

    def _still_ours(self) -> bool:
        try:
            return os.readlink(self.path) == self.target
        except OSError:
            return False

    def remove(self) -> bool:
        """Remove the link if it still points where we set it; returns whether it was removed."""
        if self.target is None:
            return False
        ours = self._still_ours()
        self.target = None
        if not ours:
            return False
        with contextlib.suppress(FileNotFoundError):
            os.unlink(self.path)
        return True


def _server_answers(path: str) -> bool:
    probe = _socket.socket(_socket.AF_UNIX, _socket.SOCK_STREAM)
    try:
        probe.settimeout(0.5)
        probe.connect(path)
    except OSError as exc:
        # EAGAIN (a full backlog), EACCES...: someone is, or may be, behind it
        return exc.errno not in (errno.ECONNREFUSED, errno.ENOENT)
    finally:
        probe.close()
    return True


def claim_socket_path(path: str, *, what: str = "--control") -> None:
    """Make ``path`` free for a new Unix socket: only a dead server's socket file is removed.

    Raises:
        PathInUseError: a live server answers there, the path is not a socket (untouched), or
            its directory is missing (none is made).
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        missing = missing_directory(path, what=what, thing="the socket")
        if missing is not None:
            raise PathInUseError(missing) from None
        return
    if not stat.S_ISSOCK(st.st_mode):
        raise PathInUseError(
            f"{what} {path}: {describe_path(path)} is already there and is not a socket; "
            "remove it or choose another path"
        )
    if _server_answers(path):
        raise PathInUseError(f"{what} {path} is in use by a running esp32emu (pass {what} PATH)")
    os.unlink(path)


class OwnedSocket:
    """The identity of the socket file this process bound, so exit removes only that file."""

    def __init__(self, path: str) -> None:
        self.path = path
        st = os.lstat(path)
        self._ident = (st.st_dev, st.st_ino)

    def remove(self) -> bool:
        """Unlink the socket file if it is still ours; returns whether it was removed."""
        try:
            st = os.lstat(self.path)
        except OSError:
            return False
        if (st.st_dev, st.st_ino) != self._ident or not stat.S_ISSOCK(st.st_mode):
            return False
        os.unlink(self.path)
        return True


#: How much of an existing file :func:`open_output_file` shows its ``ours`` test.
HEAD_BYTES = 4096


def output_file_refusal(
    path: str, *, what: str, ours: Callable[[bytes], bool], missing_dirs_ok: bool = False
) -> str | None:
    """Why :func:`open_output_file` would refuse ``path`` (None: it would open it).

    ``missing_dirs_ok``: the caller creates missing parent directories itself.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        return None if missing_dirs_ok else missing_directory(path, what=what, thing="the file")
    except OSError as exc:
        return f"{what} {path}: cannot create the file: {exc.strerror}"
    if stat.S_ISREG(st.st_mode) and (st.st_size == 0 or ours(_head(path))):
        return None
    made = "write" if stat.S_ISREG(st.st_mode) else "make"  # a file's first bytes were read: not ours
    return (
        f"{what} {path}: {describe_path(path)} is already there and esp32emu did not {made} it; "
        "remove it or choose another path"
    )


def open_output_file(path: str, *, what: str, ours: Callable[[bytes], bool]) -> int:
    """A descriptor open for writing at ``path``, created or truncated only if esp32emu may.

    ``ours(head)`` says whether a file starting with ``head`` (its first bytes) is one esp32emu
    wrote. A new file is created exclusively; an empty regular file or one of ours is
    truncated. Everything else — a user's file, a directory, any symlink (never followed: it
    could lead to any file), a device — is refused and left untouched.

    Raises:
        PathInUseError: the path holds something else, or its directory is missing or unwritable.
    """
    problem = output_file_refusal(path, what=what, ours=ours)
    if problem is not None:
        raise PathInUseError(problem)
    flags = os.O_WRONLY | os.O_CLOEXEC | os.O_NOFOLLOW
    flags |= os.O_TRUNC if os.path.lexists(path) else os.O_CREAT | os.O_EXCL
    try:
        return os.open(path, flags, 0o644)
    except FileExistsError:  # something appeared between the check and the open
        raise PathInUseError(
            f"{what} {path}: {describe_path(path)} appeared there meanwhile; remove it or choose another path"
        ) from None
    except OSError as exc:
        problem = exc.strerror
        if exc.errno == errno.ELOOP:
            problem = "a symlink appeared there meanwhile"
        raise PathInUseError(f"{what} {path}: cannot create the file: {problem}") from None


def append_file_refusal(path: str, *, what: str) -> str | None:
    """Why :func:`open_append_file` would refuse ``path`` (None: it would open it).

    Found before anything is opened, so that a refusal touches nothing. The access checks are
    the real user's (``os.access``), so they hold for an unprivileged daemon; root passes them.
    """
    try:
        st = os.lstat(path)
    except FileNotFoundError:
        missing = missing_directory(path, what=what, thing="the file")
        if missing is not None:
            return missing
        parent = os.path.dirname(os.path.abspath(path))
        return None if os.access(parent, os.W_OK | os.X_OK) else f"{what} {path}: cannot create a file in {parent}"
    except OSError as exc:
        return f"{what} {path}: {exc.strerror}"
    if stat.S_ISLNK(st.st_mode):
        return (
            f"{what} {path}: {describe_path(path)} is there, not a regular file; esp32emu never follows "
            "a symlink to a file it writes: give the file's own path"
        )
    if not stat.S_ISREG(st.st_mode):
        return f"{what} {path}: {describe_path(path)} is there, not a regular file; esp32emu appends only to one"
    return None if os.access(path, os.W_OK) else f"{what} {path}: not writable"


def open_append_file(path: str, *, what: str) -> int:
    """A descriptor appending to the regular file at ``path`` (created, mode 0600, if missing).

    Opened without following a symlink and without blocking (a FIFO with no reader fails at
    once instead of waiting for one), then checked to be a regular file before it is used:
    whatever appeared at the path since :func:`append_file_refusal` looked is refused too.

    Raises:
        PathInUseError: what :func:`append_file_refusal` says, or what appeared meanwhile.
    """
    problem = append_file_refusal(path, what=what)
    if problem is not None:
        raise PathInUseError(problem)
    flags = os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_NOCTTY
    try:
        fd = os.open(path, flags, 0o600)
    except OSError as exc:
        appeared = {errno.ELOOP: "a symlink", errno.ENXIO: "a FIFO"}.get(exc.errno or 0)
        problem = f"{appeared} appeared there meanwhile" if appeared else exc.strerror
        raise PathInUseError(f"{what} {path}: cannot open it: {problem}") from None
    if not stat.S_ISREG(os.fstat(fd).st_mode):
        os.close(fd)
        raise PathInUseError(f"{what} {path}: something other than a regular file appeared there meanwhile")
    os.set_blocking(fd, True)
    return fd


def _head(path: str) -> bytes:
    """The first bytes of the file at ``path`` (nothing if it cannot be read)."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError:
        return b""
    try:
        return os.read(fd, HEAD_BYTES)
    except OSError:
        return b""
    finally:
        os.close(fd)
