"""What a daemon holds before it names its port: the control socket and the pty pair.

A client that reads the port line may open the port and run ``esp32emu ctl`` at once, so both
exist before that line is printed. They are made here, with the operating system's calls and
the lightest standard modules (``os``, ``termios``, ``tty``, ``_socket``), because the plain
start (:mod:`esp32emu.launch`) makes them before it imports the emulator, numpy, argparse or
the control plane. Every other start makes them through the same functions when the control
server and the pty transport start, so there is one way to bind the socket and one way to open
the pair; a daemon handed :class:`Claims` adopts what the launch made instead.

Nothing here imports ``typing``: a module of the plain start that did would cost the port line
more than everything else it does.
"""

from __future__ import annotations

import _socket  # Pays: `socket` would add 13.8 M instructions to the 69 M of a plain start (callgrind).
import contextlib
import os
import signal
import stat
import termios
import tty

from esp32emu.owned_paths import OwnedSocket, OwnedSymlink, claim_socket_path

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (type checkers know the name)
if TYPE_CHECKING:
    from collections.abc import Iterable

__all__ = [
    "PLAIN_BAUD",
    "STOP_SIGNALS",
    "BoundSocket",
    "Claims",
    "PtyPair",
    "baud_from_termios",
    "bind_control_socket",
    "default_control_path",
    "open_pty_pair",
    "set_raw",
]

#: The baud the plain start opens its pty at: every shipped profile's ``serial.baud`` (a test
#: keeps it so). A daemon whose profile says otherwise sets its own on adopting the pair.
PLAIN_BAUD = 115200
#: What stops a serving daemon (its loop's handlers); held back until those handlers exist.
STOP_SIGNALS = frozenset({signal.SIGINT, signal.SIGTERM, signal.SIGHUP})

_SPEEDS = {getattr(termios, f"B{n}"): n for n in (
    50, 75, 110, 134, 150, 200, 300, 600, 1200, 1800, 2400, 4800, 9600, 19200, 38400, 57600,
    115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1152000, 1500000, 2000000,
    2500000, 3000000, 3500000, 4000000,
) if hasattr(termios, f"B{n}")}  # fmt: skip
_BY_RATE = {rate: code for code, rate in _SPEEDS.items()}


def default_control_path() -> str:
    """``$ESP32EMU_CONTROL``, else ``$XDG_RUNTIME_DIR/esp32emu.sock``, else ``/tmp/esp32emu-UID.sock``."""
    env = os.environ.get("ESP32EMU_CONTROL")
    if env:
        return env
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime):
        return os.path.join(runtime, "esp32emu.sock")
    return f"/tmp/esp32emu-{os.getuid()}.sock"


def baud_from_termios(fd: int) -> int | None:
    """The output baud rate set on a tty, in bits per second."""
    try:
        attrs = termios.tcgetattr(fd)
    except termios.error:
        return None
    return _SPEEDS.get(attrs[5])


def set_raw(fd: int, baud: int) -> None:
    """Raw mode at ``baud`` (115200 where termios has no such rate), as a serial port opens."""
    tty.setraw(fd)
    attrs = termios.tcgetattr(fd)
    code = _BY_RATE.get(baud, termios.B115200)
    attrs[4] = attrs[5] = code
    termios.tcsetattr(fd, termios.TCSANOW, attrs)


class BoundSocket:
    """A listening, non-blocking Unix socket bound at ``path``, and the file it made there."""

    def __init__(self, fd: int, owned: OwnedSocket) -> None:
        self.fd = fd
        self.owned = owned

    @property
    def path(self) -> str:
        return self.owned.path

    def close(self) -> None:
        """Close it and remove its file (only if it is still the one bound here)."""
        try:
            os.close(self.fd)
        finally:
            self.owned.remove()


def bind_control_socket(path: str) -> BoundSocket:
    """Bind and listen at ``path``, readable and writable by this user only.

    Raises:
        PathInUseError: a live server answers there, or something else is at the path, or its
            directory is missing (:func:`~esp32emu.owned_paths.claim_socket_path`).
        OSError: the bind itself failed.
    """
    claim_socket_path(path)
    sock = _socket.socket(_socket.AF_UNIX, _socket.SOCK_STREAM)
    old = os.umask(0o177)
    try:
        sock.bind(path)
    except OSError:
        sock.close()
        raise
    finally:
        os.umask(old)
    try:
        owned = OwnedSocket(path)
        os.chmod(path, stat.S_IRUSR | stat.S_IWUSR)
        sock.listen(_socket.SOMAXCONN)
        sock.setblocking(False)
    except BaseException:
        sock.close()
        raise
    return BoundSocket(sock.detach(), owned)


class PtyPair:
    """A pty's master (non-blocking) and a slave file in raw mode at ``baud``; ``path`` is the slave's node.

    ``link`` is the ``--link`` already pointing at ``path``, when the launch made one.
    """

    def __init__(self, master: int, slave: int, path: str, baud: int) -> None:
        self.master = master
        self.slave = slave
        self.path = path
        self.baud = baud
        self.link: OwnedSymlink | None = None

    def close(self) -> None:
        """Close both ends and remove the link (only while it still points here)."""
        for fd in (self.slave, self.master):
            with contextlib.suppress(OSError):
                os.close(fd)
        if self.link is not None:
            self.link.remove()
            self.link = None


def open_pty_pair(baud: int) -> PtyPair:
    """A new pty pair, its slave in raw mode at ``baud``, as a serial port's driver opens it."""
    master, slave = os.openpty()
    try:
        set_raw(slave, baud)
        path = os.ttyname(slave)
        os.set_blocking(master, False)
    except BaseException:
        os.close(slave)
        os.close(master)
        raise
    return PtyPair(master, slave, path, baud)


class Claims:
    """What the plain start made and announced before the rest of esp32emu was imported.

    The daemon takes each part (:meth:`take_control`, :meth:`take_pty`) as it starts, and
    restores the signal mask once its own stop handlers are in place; :meth:`release` gives
    back whatever nobody took, so a start that fails after the port line leaves no socket,
    link or descriptor behind.

    Args:
        control: the bound control socket.
        pty: the pty pair (with its ``--link``, if one was asked for).
        signal_mask: the mask to restore: the stop signals are blocked until the daemon's loop
            handles them, so a SIGTERM right after the port line still ends in a clean stop.
    """

    def __init__(self, control: BoundSocket, pty: PtyPair, signal_mask: Iterable[int]) -> None:
        self.control: BoundSocket | None = control
        self.pty: PtyPair | None = pty
        self.pty_path = pty.path
        self._signal_mask: set[int] | None = set(signal_mask)
        #: Whether the launch printed the pty's path on stdout.
        self.announced = False
        #: Whether stdout's reader had gone when the launch printed it (``| head -1`` took it).
        self.reader_gone = False

    def take_control(self) -> BoundSocket:
        control, self.control = self.control, None
        assert control is not None, "the control socket was taken already"
        return control

    def take_pty(self) -> PtyPair:
        pty, self.pty = self.pty, None
        assert pty is not None, "the pty was taken already"
        return pty

    def restore_signals(self) -> None:
        """Unblock the stop signals (once): one that came meanwhile is delivered now."""
        mask, self._signal_mask = self._signal_mask, None
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)

    def release(self) -> None:
        """Close and remove what no daemon took, then restore the signal mask."""
        try:
            for part in (self.pty, self.control):
                if part is not None:
                    part.close()
        finally:
            self.pty = self.control = None
            self.restore_signals()
