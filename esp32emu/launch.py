"""The ``esp32emu`` command's first step: a plain start names its port before the rest loads.

Most of a daemon's start is importing Python: argparse, the profile code, the emulator, numpy,
the control plane. None of it is needed to open a pty and bind a socket, and a client waiting
for the port line waits for all of it. So a **plain start** (``esp32emu --pty`` with any of the
options in :data:`PLAIN_OPTIONS` and a shipped profile) binds the control socket, opens the pty
(and its ``--link``) with :mod:`esp32emu.port_claims`, prints the pty's path, and only then
hands over to the command line (:func:`esp32emu.cli.main`), which parses the same arguments and
builds the daemon around what was claimed (:class:`~esp32emu.port_claims.Claims`).

What a client sees is what it would see of a real board: the port exists and
``esp32emu ctl`` connects at once; bytes written to either wait in the kernel's queues until
the board is up, a fraction of a second later, once numpy and the rest have loaded (an ESP32's
USB port also appears before its firmware reads it); the board's clock starts then, so no
board time is lost.

Anything that could still refuse the start after the port line takes the ordinary way, where
every refusal comes before the port: an option not in :data:`PLAIN_OPTIONS` (``--help``, an
abbreviation, a profile file, ``--telemetry-hz``, ``--tcp``, ``--record``, ``--log``...), a
value that is not plainly a value, a ``--workdir`` without ``--exit-with-parent`` or that is no
directory. A claim that fails (the socket in use, a link path taken) is given back and the
ordinary way runs, which reports it exactly as it always has.
"""

from __future__ import annotations

import os
import sys

TYPE_CHECKING = False  # typing.TYPE_CHECKING without importing typing (type checkers know the name)
if TYPE_CHECKING:
    from collections.abc import Sequence

    from esp32emu.port_claims import Claims

__all__ = ["PLAIN_OPTIONS", "PlainStart", "main", "plain_start"]

#: The daemon's options a plain start understands, each with whether it takes a value. The whole
#: command line (argparse) gives them the same meaning: ``test_launch`` checks it over random
#: argument lists.
PLAIN_OPTIONS = {
    "--pty": False,
    "--foreground": False,
    "--exit-with-parent": False,
    "--link": True,
    "--control": True,
    "--seed": True,
    "--profile": True,
    "--workdir": True,
}


class PlainStart:
    """The options of a plain start, as the daemon's command line would read them."""

    def __init__(self, given: dict[str, str | bool]) -> None:
        from esp32emu.port_claims import default_control_path
        from esp32emu.profile_files import DEFAULT_PROFILE

        control = given.get("--control")
        link = given.get("--link")
        workdir = given.get("--workdir")
        self.control = control if isinstance(control, str) else default_control_path()
        self.link = link if isinstance(link, str) else None
        self.seed = int(given.get("--seed") or 0)
        self.profile = str(given.get("--profile") or DEFAULT_PROFILE)
        self.foreground = "--foreground" in given
        self.exit_with_parent = "--exit-with-parent" in given
        self.workdir = workdir if isinstance(workdir, str) else None


def plain_start(argv: Sequence[str]) -> PlainStart | None:
    """The plain start ``argv`` asks for, or None when it is for the whole command line."""
    given: dict[str, str | bool] = {}
    words = iter(argv)
    for word in words:
        name, has_value, value = word.partition("=")
        takes_value = PLAIN_OPTIONS.get(name)
        if takes_value is None or (has_value and not takes_value):
            return None
        if not takes_value:
            given[name] = True
            continue
        if not has_value:
            value = next(words, "")
            if value.startswith("-"):  # argparse may read it as an option: let it say
                return None
        if not value:
            return None
        given[name] = value
    return _checked(given)


def _checked(given: dict[str, str | bool]) -> PlainStart | None:
    """``given`` as a plain start, unless a value would make the command line refuse it."""
    from esp32emu.profile_files import DEFAULT_PROFILE, shipped_profile_files

    seed = given.get("--seed")
    if isinstance(seed, str):
        try:
            int(seed)
        except ValueError:
            return None
    if str(given.get("--profile") or DEFAULT_PROFILE) not in shipped_profile_files():
        return None
    workdir = given.get("--workdir")
    if isinstance(workdir, str) and ("--exit-with-parent" not in given or not os.path.isdir(workdir)):
        return None
    return PlainStart(given)


def claim(start: PlainStart) -> Claims | None:
    """Bind the control socket and open the pty (and its link), the stop signals held back;
    None, with nothing left behind, if any of it is refused."""
    import signal

    from esp32emu.errors import EmuError
    from esp32emu.owned_paths import OwnedSymlink
    from esp32emu.port_claims import PLAIN_BAUD, STOP_SIGNALS, Claims, bind_control_socket, open_pty_pair

    mask = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    claims = None
    try:
        control = bind_control_socket(start.control)
        try:
            pty = open_pty_pair(PLAIN_BAUD)
        except BaseException:
            control.close()
            raise
        claims = Claims(control, pty, mask)
        if start.link is not None:
            link = OwnedSymlink(start.link)
            link.point_at(pty.path)
            pty.link = link
    except (OSError, EmuError):
        if claims is not None:
            claims.release()
        else:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        return None
    return claims


def announce(claims: Claims) -> None:
    """Print the pty's path on stdout, the first line, flushed; note a reader that has gone."""
    claims.announced = True
    try:
        sys.stdout.write(f"{claims.pty_path}\n")
        sys.stdout.flush()
    except BrokenPipeError:  # `| head -1` took its line and left (or the parent died)
        claims.reader_gone = True


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``esp32emu`` command (and ``python -m esp32emu``)."""
    args = list(sys.argv[1:] if argv is None else argv)
    start = plain_start(args) if sys.stdout is not None else None
    claims = None if start is None else claim(start)
    try:
        if claims is not None:
            announce(claims)
        from esp32emu.cli import main as command_line

        return command_line(args, claims=claims)
    finally:
        if claims is not None:
            claims.release()
