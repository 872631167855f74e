"""The ``esp32emu`` command line.

``esp32emu [--pty] [options]`` runs the board; subcommands talk to a running board (``ctl``,
``tui``) or inspect profiles (``profiles``, ``profile show``). Bad input prints usage or a
message naming what was wrong and exits 2; a refused control request exits 1.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

from esp32emu.control.client import ControlClient, default_control_path
from esp32emu.errors import ControlError, EmuError, ProfileError
from esp32emu.profile_files import DEFAULT_PROFILE

if TYPE_CHECKING:
    from esp32emu.port_claims import Claims
    from esp32emu.profile import Profile

__all__ = ["main"]

SUBCOMMANDS = ("ctl", "tui", "profiles", "profile", "scenario", "campaign", "plot", "tap", "replay", "conformance")

_EPILOG = """\
subcommands (run 'esp32emu SUBCOMMAND --help'):
  ctl        control a running board: state, faults, RC, supports, reset
  tui        live dashboard attached to a running board
  profiles   list the shipped profiles
  profile    'profile show NAME|FILE': print a resolved profile
  scenario   run a timed scenario file against a fresh board
  campaign   run scenario files thousands of times (seeds, profiles, random faults) on cores or Dask
  plot       draw a recording to a PNG
  tap        transparent proxy in front of a real board's port, recording both ways
  replay     replay a tap recording against the emulator and diff the answers
  conformance  the arming Testing Checklist against any port (emulator or real board)

examples:
  esp32emu --pty                       # board on a pty; first stdout line is the port
  PORT=$(esp32emu --pty | head -1)     # capture the port in a script
  esp32emu --pty --link /tmp/esp32     # also keep a symlink to the port
  esp32emu ctl state                   # snapshot of a running board as JSON
"""


# Pays: with shutil, building and parsing the daemon's command line costs 14.2 M instructions, not 7.7 M (callgrind).
def _terminal_columns() -> int:
    """``shutil.get_terminal_size().columns``, without importing shutil (and its compressors)."""
    try:
        columns = int(os.environ["COLUMNS"])
    except (KeyError, ValueError):
        columns = 0
    if columns <= 0:
        try:
            columns = os.get_terminal_size(sys.__stdout__.fileno()).columns  # type: ignore[union-attr]
        except (AttributeError, ValueError, OSError):
            columns = 0
    return columns or 80


class _DaemonHelpFormatter(argparse.RawDescriptionHelpFormatter):
    """argparse's formatter at the width argparse would pick, found without importing shutil.

    argparse makes a formatter for every ``add_argument`` and sizes it with ``shutil``, whose
    import (bz2, lzma, zlib) costs the daemon milliseconds before it can print its port.
    """

    def __init__(self, prog: str, indent_increment: int = 2, max_help_position: int = 24, width: int | None = None):
        super().__init__(prog, indent_increment, max_help_position, _terminal_columns() - 2 if width is None else width)


def _daemon_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="esp32emu",
        description="Emulate the ESP32-S3 BALANCE board of a self-balancing robot on a pseudo-terminal.",
        epilog=_EPILOG,
        formatter_class=_DaemonHelpFormatter,
    )
    p.add_argument("--pty", action="store_true", help="serve the serial port on a pty (the default transport)")
    p.add_argument("--link", metavar="PATH", help="keep a symlink PATH pointing at the pty (e.g. /tmp/esp32)")
    p.add_argument(
        "--profile",
        default=DEFAULT_PROFILE,
        metavar="NAME|FILE",
        help="board profile (default: %(default)s)",
    )
    p.add_argument(
        "--control",
        metavar="PATH",
        default=None,
        help=f"control socket path (default: {default_control_path()})",
    )
    p.add_argument("--seed", type=int, default=0, metavar="N", help="seed for every random source (default: 0)")
    p.add_argument(
        "--telemetry-hz",
        type=int,
        default=None,
        metavar="N",
        help="telemetry lines per second, overriding the profile's telemetry.hz (0: events only; "
        "a divisor of firmware.control_hz, e.g. 1, 2, 5, 10)",
    )
    p.add_argument("--tcp", metavar="HOST:PORT", help="also serve the port over TCP (pyserial socket://)")
    p.add_argument("--rfc2217", metavar="[HOST:]PORT", help="also serve over RFC 2217 (pyserial rfc2217://)")
    p.add_argument("--record", metavar="FILE", help="record every stream to FILE (.jsonl, or .mcap)")
    p.add_argument(
        "--foxglove",
        nargs="?",
        const="127.0.0.1:8765",
        metavar="[HOST:]PORT",
        help="serve the board live to Foxglove on ws://HOST:PORT (default 127.0.0.1:8765; "
        "the foxglove extra: pip install 'esp32emu[foxglove]')",
    )
    p.add_argument("--tui", action="store_true", help="run the live dashboard in this terminal too")
    p.add_argument(
        "--foreground",
        action="store_true",
        help="never detach (by default, when a piped stdout's reader exits, as in "
        "PORT=$(esp32emu --pty | head -1), the daemon detaches and serves on, its stdin, "
        "stdout and stderr closed; stop it with 'esp32emu ctl shutdown')",
    )
    p.add_argument(
        "--log",
        metavar="FILE",
        help="once detached, append the daemon's messages (warnings, errors) to FILE, a regular "
        "file (a symlink is never followed); without it a detached daemon's messages are discarded",
    )
    p.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop (removing the socket and link) when the process that started the daemon exits, "
        "however it exits, and never detach: for a program that runs the board as its child",
    )
    p.add_argument(
        "--workdir",
        metavar="DIR",
        help="with --exit-with-parent: the directory the parent made for this board; removed at "
        "that stop when the daemon's socket and link were all that was in it",
    )
    p.add_argument("--version", action=_VersionAction)
    return p


# Pays: naming the build up front, building and parsing the daemon's command line costs 11.7 M instructions, not 7.7 M.
class _VersionAction(argparse._VersionAction):
    """``--version``: argparse's, with the text found only when asked for.

    Naming the build reads every compiled module and its source (:func:`esp32emu.build.describe`),
    which a daemon that is not asked for its version has no use for before its port line.
    """

    def __call__(self, parser: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> None:
        self.version = f"esp32emu {_version()}"
        super().__call__(parser, *args, **kwargs)


def _version() -> str:
    """The version and which build runs (``pure Python`` or compiled, and whether stale)."""
    from esp32emu import __version__
    from esp32emu.build import describe

    return f"{__version__} ({describe()})"


def _warn_about_the_build() -> None:
    """Say before serving what a user would otherwise not know about the build that runs: a
    compiled module not compiled from its ``.py`` runs its old code, and an install that meant
    to compile and could not runs pure Python (the installer hid the build's message)."""
    from esp32emu.build import compiled_file, compiled_modules, not_compiled_because, stale_modules

    stale = stale_modules()
    if stale:
        files = ", ".join(str(compiled_file(m)) for m in stale)
        print(
            f"esp32emu: warning: {', '.join(stale)} changed since they were compiled, and the compiled "
            f"code runs; rebuild (pip install ., or ESP32EMU_MYPYC=1 pip install -e .) or delete {files}",
            file=sys.stderr,
            flush=True,
        )
    because = not_compiled_because()
    if because and not compiled_modules():
        print(
            f"esp32emu: note: pure Python build ({because}), 2-5x the CPU of the compiled one; "
            "reinstall esp32emu once it can compile (pip install -v shows the build's messages)",
            file=sys.stderr,
            flush=True,
        )


def _profile_or_none(name: str) -> Profile | None:
    """Load a profile, or print why it is bad (the caller exits 2)."""
    from esp32emu.profile import load_profile

    try:
        return load_profile(name)
    except ProfileError as exc:
        text = str(exc)
        where = "" if name in text else f" {name}"  # the file is named even when only a value is wrong
        print(f"esp32emu: bad profile{where}: {text}", file=sys.stderr)
        return None


def _with_telemetry_hz(parser: argparse.ArgumentParser, profile: Profile, hz: int) -> Profile:
    """The profile with another telemetry rate (a bad rate is a usage error: exit 2)."""
    try:
        return profile.with_telemetry_hz(hz)
    except ValueError as exc:
        parser.error(f"--telemetry-hz {exc}")


def _run_daemon(argv: Sequence[str], claims: Claims | None = None) -> int:
    """The daemon, from the whole command line; with ``claims``, around what the plain start
    (:mod:`esp32emu.launch`) bound, opened and announced already."""
    parser = _daemon_parser()
    args = parser.parse_args(argv)
    profile = _profile_or_none(args.profile)
    if profile is None:
        return 2
    if args.telemetry_hz is not None:
        profile = _with_telemetry_hz(parser, profile, args.telemetry_hz)
    if args.workdir is not None and not args.exit_with_parent:
        parser.error("--workdir is only for --exit-with-parent (the directory its parent made for it)")
    if args.workdir is not None and not os.path.isdir(args.workdir):
        parser.error(f"--workdir {args.workdir}: no such directory")
    if args.log:
        # The log is opened only when the daemon detaches, and a problem found then reaches a
        # terminal nobody may be reading: what would refuse it is said now, before anything starts.
        from esp32emu.owned_paths import append_file_refusal

        log_problem = append_file_refusal(args.log, what="--log")
        if log_problem is not None:
            print(f"esp32emu: {log_problem}", file=sys.stderr)
            return 2
    foxglove = None
    if args.foxglove is not None:
        from esp32emu.foxglove_live import INSTALL_HINT, available, parse_address

        try:
            foxglove = parse_address(args.foxglove)
        except ValueError as exc:
            parser.error(f"--foxglove {exc}")
        if not available():
            print(f"esp32emu: {INSTALL_HINT}", file=sys.stderr)
            return 2
    _warn_about_the_build()
    from esp32emu.daemon import Daemon, DaemonOptions

    use_pty = args.pty or not (args.tcp or args.rfc2217)
    opts = DaemonOptions(
        profile=profile,
        control=args.control or default_control_path(),
        seed=args.seed,
        pty=use_pty,
        link=args.link,
        tcp=args.tcp,
        rfc2217=args.rfc2217,
        record=args.record,
        foxglove=foxglove,
        foreground=args.foreground,
        log=args.log,
        exit_with_parent=args.exit_with_parent,
        workdir=args.workdir,
        claims=claims,
    )
    try:
        daemon = Daemon(opts)
        if args.tui:
            from esp32emu.tui.app import run_with_daemon

            return run_with_daemon(daemon)
        return daemon.run()
    except EmuError as exc:
        print(f"esp32emu: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"esp32emu: {exc}", file=sys.stderr)
        return 2


# ====================================================================== ctl
def _ctl_parser() -> argparse.ArgumentParser:
    from esp32emu.control.actions import ctl_help

    p = argparse.ArgumentParser(
        prog="esp32emu ctl",
        description="Control a running esp32emu board through its control socket.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=ctl_help(),
    )
    p.add_argument("--control", metavar="PATH", default=None, help=f"socket (default: {default_control_path()})")
    p.add_argument("action", help="what to do (see below)")
    # default=[]: without a default argparse counts a "*" positional as required and, when the
    # action is missing, says "required: action, args" although an action needs no arguments.
    p.add_argument("args", nargs="*", default=[], help="arguments of the action")
    return p


def _ctl_request(action: str, args: list[str]) -> tuple[str, dict[str, object]]:
    """Map ``ctl`` words to a control request (validated locally where possible)."""
    from esp32emu.control.actions import ctl_request

    return ctl_request(action, args)


def _run_ctl(argv: Sequence[str]) -> int:
    args = _ctl_parser().parse_args(argv)
    try:
        if args.action == "watch":
            return _watch(args.control, args.args)
        cmd, fields = _ctl_request(args.action, list(args.args))
        with ControlClient(args.control) as client:
            reply = client.request(cmd, **fields)
    except ControlError as exc:
        print(f"esp32emu ctl: {exc}", file=sys.stderr)
        return 1
    reply.pop("ok", None)
    if cmd == "state":
        print(json.dumps(reply["state"], indent=2))
    elif cmd in ("faults", "profile"):
        print(json.dumps(reply, indent=2))
    elif reply:
        print(json.dumps(reply))
    return 0


def _watch(path: str | None, streams: list[str]) -> int:
    """``ctl watch [STREAM ...]``: the streams are checked here first, as the daemon checks them.

    So ``watch bogus`` names the bad stream whether or not a daemon is running.
    """
    from esp32emu.control.actions import build_request

    if streams:
        build_request("subscribe", streams=streams)
    with ControlClient(path, timeout=None) as client:  # type: ignore[arg-type]
        client.subscribe(streams or None)
        try:
            for msg in client.messages():
                print(json.dumps(msg), flush=True)
        except (ControlError, KeyboardInterrupt, BrokenPipeError):
            return 0
    return 0


# ====================================================================== profiles
def _run_profiles(argv: Sequence[str]) -> int:
    argparse.ArgumentParser(prog="esp32emu profiles", description="List the shipped profiles.").parse_args(argv)
    from esp32emu.profile import available_profiles, load_profile

    for name in available_profiles():
        try:
            desc = load_profile(name).description
        except ProfileError as exc:
            desc = f"(invalid: {exc})"
        print(f"{name:24s} {desc}")
    return 0


def _run_profile(argv: Sequence[str]) -> int:
    p = argparse.ArgumentParser(prog="esp32emu profile", description="Inspect a profile.")
    p.add_argument("what", choices=["show"], help="show: print the resolved profile as JSON")
    p.add_argument("name", metavar="NAME|FILE", help="shipped profile name or path to a .toml file")
    args = p.parse_args(argv)
    profile = _profile_or_none(args.name)
    if profile is None:
        return 2
    print(json.dumps(profile.to_dict(), indent=2))
    return 0


def _run_tui(argv: Sequence[str]) -> int:
    from esp32emu.tui.app import main as tui_main

    return tui_main(argv)


def _run_scenario(argv: Sequence[str]) -> int:
    from esp32emu.scenario import main as scenario_main

    return scenario_main(argv)


def _run_plot(argv: Sequence[str]) -> int:
    from esp32emu.plot import main as plot_main

    return plot_main(argv)


_DISPATCH: dict[str, Callable[[Sequence[str]], int]] = {
    "ctl": _run_ctl,
    "tui": _run_tui,
    "profiles": _run_profiles,
    "profile": _run_profile,
    "scenario": _run_scenario,
    "plot": _run_plot,
    **{
        name: (lambda m: lambda argv: _module_main(m, argv))(f"esp32emu.{name}")
        for name in ("campaign", "tap", "replay", "conformance")
    },
}


def _module_main(module: str, argv: Sequence[str]) -> int:
    """Subcommands living in their own module (``esp32emu.tap`` ...): import on use."""
    import importlib

    entry: Callable[[list[str]], int] = importlib.import_module(module).main
    return entry(list(argv))


def main(argv: Sequence[str] | None = None, *, claims: Claims | None = None) -> int:
    """The ``esp32emu`` command line (the command starts at :func:`esp32emu.launch.main`).

    ``claims``: the socket and pty a plain start made for these arguments (a daemon's).
    """
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] in _DISPATCH:
        return _quiet_on_broken_pipe(_DISPATCH[args[0]], args[1:])
    return _run_daemon(args, claims)


def _quiet_on_broken_pipe(run: Callable[[Sequence[str]], int], args: Sequence[str]) -> int:
    """``esp32emu profile show X | head``: a reader that stops early is not an error."""
    try:
        code = run(args)
        sys.stdout.flush()
        return code
    except BrokenPipeError:
        # Point stdout at /dev/null so the interpreter's final flush does not complain again.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
        return 0
