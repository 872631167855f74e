"""The plain start (``esp32emu.launch``): which starts it takes, and that they mean what the
whole command line means; what it claims, and that nothing is left when it gives them back."""

from __future__ import annotations

import os
import signal
import stat
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from esp32emu import Emulator, cli, launch
from esp32emu.clock import MonotonicClock
from esp32emu.port_claims import (
    PLAIN_BAUD,
    STOP_SIGNALS,
    Claims,
    baud_from_termios,
    default_control_path,
    open_pty_pair,
)
from esp32emu.profile import PROFILE_DIR, available_profiles, load_profile
from esp32emu.runtime import Loop
from esp32emu.transports.base import make_transport
from esp32emu.transports.pty import PtyTransport

A_DIRECTORY = str(Path(__file__).resolve().parent)


def test_no_arguments_is_a_plain_start_with_the_daemons_defaults() -> None:
    start = launch.plain_start([])
    assert start is not None
    assert (start.control, start.link, start.seed) == (default_control_path(), None, 0)
    assert start.profile == "esp32s3-balance"
    assert not start.foreground and not start.exit_with_parent and start.workdir is None


def test_the_options_of_a_plain_start_are_read_in_both_spellings() -> None:
    start = launch.plain_start(
        ["--pty", "--link=/tmp/l", "--control", "/tmp/c.sock", "--seed=-3", "--profile", "realistic", "--foreground"]
    )
    assert start is not None
    assert (start.link, start.control, start.seed, start.profile, start.foreground) == (
        "/tmp/l", "/tmp/c.sock", -3, "realistic", True,
    )  # fmt: skip


@pytest.mark.parametrize(
    "argv",
    [
        ["--help"],
        ["--version"],
        ["--pt"],  # an abbreviation: argparse's to expand
        ["--pty=yes"],
        ["--link"],
        ["--link", "--pty"],
        ["--link="],
        ["--seed", "x"],
        ["--seed", "-3"],  # argparse may take it for an option: its call
        ["--profile", "nope"],
        ["--profile", "esp32emu/profiles/realistic.toml"],  # a file: loaded and checked before the port
        ["--telemetry-hz", "10"],
        ["--tcp", "127.0.0.1:0"],
        ["--record", "run.jsonl"],
        ["--log", "daemon.log"],
        ["--tui"],
        ["--foxglove"],
        ["--workdir", A_DIRECTORY],  # without --exit-with-parent: a usage error
        ["--exit-with-parent", "--workdir", "/no/such/directory"],
        ["ctl", "state"],
        ["stray"],
    ],
)
def test_anything_else_is_for_the_whole_command_line(argv: list[str]) -> None:
    assert launch.plain_start(argv) is None


_WORDS = st.sampled_from(
    [*launch.PLAIN_OPTIONS, "--tcp", "--pt", "--seed", "--link", "--profile", "--workdir", "--exit-with-parent"]
)
_VALUES = st.sampled_from(
    ["/tmp/a", "/tmp/b.sock", "7", "-2", " 5", "1_0", "x", "", "esp32s3-balance", "realistic",
     "legacy-rc-only", "nope", A_DIRECTORY, "/no/such/dir", "--pty", "="],
)  # fmt: skip
_ARGV = st.lists(
    st.one_of(_WORDS, _VALUES, st.tuples(_WORDS, _VALUES).map(lambda wv: f"{wv[0]}={wv[1]}")),
    max_size=8,
)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(argv=_ARGV)
def test_a_plain_start_means_what_the_command_line_means(argv: list[str]) -> None:
    """Whatever the launch takes, argparse takes too, with the same values, and the daemon's
    own checks after parsing (``--workdir``) accept it."""
    start = launch.plain_start(argv)
    if start is None:
        return
    args = cli._daemon_parser().parse_args(argv)  # a SystemExit here fails the test
    assert (args.control or default_control_path()) == start.control
    assert (args.link, args.seed, args.profile) == (start.link, start.seed, start.profile)
    assert (args.foreground, args.exit_with_parent, args.workdir) == (
        start.foreground, start.exit_with_parent, start.workdir,
    )  # fmt: skip
    assert not (args.tcp or args.rfc2217 or args.record or args.log or args.tui or args.foxglove)
    assert args.telemetry_hz is None and args.profile in available_profiles()
    if args.workdir is not None:
        assert args.exit_with_parent and os.path.isdir(args.workdir)


def test_every_shipped_profile_runs_at_the_plain_starts_baud() -> None:
    """The plain start opens its pty before any profile is read."""
    for name in available_profiles():
        assert load_profile(name).serial.baud == PLAIN_BAUD, name


def test_the_shipped_profiles_are_the_toml_files_beside_the_package() -> None:
    assert available_profiles() == {p.stem: p for p in sorted(PROFILE_DIR.glob("*.toml"))}
    assert "esp32s3-balance" in available_profiles()


def _open_fds() -> set[int]:
    return {int(fd) for fd in os.listdir("/proc/self/fd")}


def _blocked() -> set[int]:
    return set(signal.pthread_sigmask(signal.SIG_BLOCK, []))


def test_a_claim_holds_the_socket_the_pty_and_the_link_until_released(tmp_path: Path) -> None:
    before_fds, before_mask = _open_fds(), _blocked()
    start = launch.plain_start(["--control", str(tmp_path / "c.sock"), "--link", str(tmp_path / "port")])
    assert start is not None
    claims = launch.claim(start)
    assert claims is not None
    try:
        assert _blocked() >= STOP_SIGNALS  # held back until a daemon's handlers exist
        sock = tmp_path / "c.sock"
        assert stat.S_ISSOCK(sock.lstat().st_mode) and stat.S_IMODE(sock.lstat().st_mode) == 0o600
        assert os.readlink(tmp_path / "port") == claims.pty_path
        assert claims.pty is not None and baud_from_termios(claims.pty.slave) == PLAIN_BAUD
    finally:
        claims.release()
    assert list(tmp_path.iterdir()) == []
    assert _open_fds() == before_fds and _blocked() == before_mask


def test_a_refused_claim_leaves_nothing_and_what_was_there_untouched(tmp_path: Path) -> None:
    before_fds, before_mask = _open_fds(), _blocked()
    users = tmp_path / "users-file"
    users.write_text("mine\n")
    start = launch.plain_start(["--control", str(tmp_path / "c.sock"), "--link", str(users)])
    assert start is not None and launch.claim(start) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["users-file"] and users.read_text() == "mine\n"
    missing = launch.plain_start(["--control", str(tmp_path / "no-such-dir" / "c.sock")])
    assert missing is not None and launch.claim(missing) is None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["users-file"]
    assert _open_fds() == before_fds and _blocked() == before_mask


def test_a_stop_signal_during_the_claim_waits_for_the_restore(tmp_path: Path) -> None:
    """A SIGTERM right after the port line is delivered once the daemon can stop cleanly.

    The mask is the calling thread's: the daemon has no other thread before it restores it (and
    threads started meanwhile inherit the mask), but a test worker may, so the signal is sent
    to this thread, not to the process.
    """
    got: list[int] = []
    old = signal.signal(signal.SIGHUP, lambda sig, _frame: got.append(sig))
    try:
        start = launch.plain_start(["--control", str(tmp_path / "c.sock")])
        assert start is not None
        claims = launch.claim(start)
        assert claims is not None
        signal.pthread_kill(threading.get_ident(), signal.SIGHUP)
        assert got == [] and signal.SIGHUP in signal.sigpending()
        claims.restore_signals()
        assert got == [signal.SIGHUP]
        claims.release()
    finally:
        signal.signal(signal.SIGHUP, old)


@pytest.fixture
def loop() -> Iterator[Loop]:
    emu = Emulator(clock=MonotonicClock(), seed=1)
    loop = Loop(emu)
    try:
        yield loop
    finally:
        loop.close()


def test_a_client_that_opened_the_claimed_pty_before_the_board_was_up_is_attached(loop: Loop) -> None:
    """No inotify event tells a watch made later of an open made earlier: the transport asks,
    and attaches the client at start, so it reads from the board's first tick."""
    pair = open_pty_pair(PLAIN_BAUD)
    client = os.open(pair.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    transport = make_transport("pty", loop.emu.serial, loop, pair=pair)
    assert isinstance(transport, PtyTransport)
    try:
        assert transport.start() == pair.path and transport.master == pair.master
        watch = transport._watch
        assert watch is not None and watch.looks >= 1 and watch.in_use  # asked at start, by itself
        assert transport.connected and transport.opens == 1  # before the board's first tick
    finally:
        os.close(client)
        transport.close()


def test_an_adopted_pair_at_another_baud_is_set_to_the_profiles(loop: Loop) -> None:
    pair = open_pty_pair(9600)
    transport = make_transport("pty", loop.emu.serial, loop, pair=pair)
    try:
        transport.start()
        assert loop.emu.serial.config.baud == PLAIN_BAUD != 9600
        assert baud_from_termios(pair.master) == PLAIN_BAUD  # the master reports the slave's settings
    finally:
        transport.close()


def test_claims_hand_each_part_over_once(tmp_path: Path) -> None:
    start = launch.plain_start(["--control", str(tmp_path / "c.sock")])
    assert start is not None
    claims = launch.claim(start)
    assert isinstance(claims, Claims)
    control = claims.take_control()
    with pytest.raises(AssertionError):
        claims.take_control()
    claims.release()  # the pty goes; the socket was taken: its taker closes it
    assert (tmp_path / "c.sock").exists()
    control.close()
    assert not (tmp_path / "c.sock").exists()
