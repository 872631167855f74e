"""The port is a real tty for every descriptor and every user.

- a client keeps being served while other descriptors open and close the port beside it (a
  launch script's ``stty -F /dev/esp32 115200`` while the node opens the port);
- an exclusive claim (``TIOCEXCL``, what libserial's ``SerialPort::Open`` makes and never
  releases) ends when its client closes, as on a real port: the next non-root opener gets in.
  Root is never refused (``CAP_SYS_ADMIN`` passes the check), so these clients run as
  ``nobody``, and the daemon runs without ``CAP_SYS_ADMIN``, as a daemon started by a user does;
- modem-line ioctls fail on the pty with ``ENOTTY``, as docs/hardware.md says.
"""

from __future__ import annotations

import errno
import fcntl
import grp
import os
import shutil
import struct
import subprocess
import sys
import tempfile
import termios
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.clients import build_termios_client, json_lines, need
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import open_port, wait_state

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
#: Lines a client must read after opening: 0.4 s of telemetry.
LINES = 20
#: How long a client may wait for them (a wait, generous for a loaded machine, not a measure).
READ_WAIT_S = 20.0
NOBODY = ("--reuid=nobody", "--regid=nogroup", "--clear-groups")


def raw_open(path: str, flags: int = os.O_RDWR) -> int:
    """Open the port as a C program does: no flush, non-blocking."""
    return os.open(path, flags | os.O_NOCTTY | os.O_NONBLOCK)


def read_lines(fd: int, want: int, timeout: float = READ_WAIT_S) -> list[bytes]:
    """Whole lines read from ``fd`` until ``want`` arrived or ``timeout`` seconds passed."""
    import select

    data = b""
    deadline = time.monotonic() + timeout
    while data.count(b"\n") < want and (left := deadline - time.monotonic()) > 0:
        if select.select([fd], [], [], left)[0]:
            try:
                data += os.read(fd, 65536)
            except BlockingIOError:
                continue
    return data.split(b"\n")[:-1]


def until_nobody_is_connected(board: BoardHandle) -> None:
    wait_state(board, lambda s: not s["serial"]["connected"], timeout=20)


# ====================================================================== several descriptors
#: Open/close pairs per test: each is one chance to lose the client; one lost fails the test.
CYCLES = 8


@pytest.mark.parametrize("order", ["after", "around"])
def test_an_open_and_close_beside_a_client_leaves_it_served(ready_board: BoardHandle, order: str) -> None:
    """``after``: A opens, then B opens and closes; ``around``: B opens, A opens, B closes (stty
    running while the node starts). A reads its lines either way, and the port says connected."""
    b = ready_board
    for cycle in range(CYCLES):
        if order == "after":
            a = raw_open(b.port)
            os.close(raw_open(b.port, os.O_RDONLY))  # stty -F opens read-only
        else:
            other = raw_open(b.port, os.O_RDONLY)
            a = raw_open(b.port)
            os.close(other)
        try:
            got = read_lines(a, LINES)
            serial = b.state()["serial"]
        finally:
            os.close(a)
        objs, bad = json_lines(b"\n".join(got) + b"\n")
        assert len(objs) >= LINES and not bad, (cycle, len(objs), bad[:3])
        assert serial["connected"] is True and serial["clients"] == 1, (cycle, serial)
        until_nobody_is_connected(b)


def test_stty_beside_a_starting_c_client_leaves_it_served(ready_board: BoardHandle, cclient: str) -> None:
    """The realistic form: ``stty -F PORT 115200`` and a C termios node started together."""
    b = ready_board
    stty = need("stty")
    for cycle in range(CYCLES):
        node = subprocess.Popen([cclient, b.port, "115200", "r:1500"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        subprocess.run([stty, "-F", b.port, "115200"], check=True, timeout=30)
        out, err = node.communicate(timeout=60)
        assert node.returncode == 0, err
        objs, bad = json_lines(out)
        assert len(objs) >= LINES and not bad, (cycle, len(objs), bad[:3])
        until_nobody_is_connected(b)


@pytest.fixture(scope="module")
def cclient(tmp_path_factory: pytest.TempPathFactory) -> str:
    return build_termios_client(tmp_path_factory.mktemp("cc"))


# ====================================================================== the exclusive flag
@pytest.fixture(scope="module")
def nobody_client() -> Iterator[str]:
    """The C termios client where ``nobody`` may run it (pytest's temp dirs are root's alone)."""
    need("setpriv")
    where = tempfile.mkdtemp(prefix="esp32emu-nobody-")
    try:
        os.chmod(where, 0o755)
        binary = build_termios_client(Path(where))
        os.chmod(binary, 0o755)
        yield binary
    finally:
        shutil.rmtree(where, ignore_errors=True)


def as_nobody(*cmd: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["setpriv", *NOBODY, *cmd], capture_output=True, text=True, timeout=timeout)


def without_sys_admin(tmp_path: Path) -> str:
    """An interpreter wrapper that starts the daemon without CAP_SYS_ADMIN, so the kernel refuses
    it what it refuses a user's daemon: opening a tty another process has claimed exclusively."""
    wrapper = tmp_path / "python-without-sys-admin"
    wrapper.write_text(f'#!/bin/sh\nexec setpriv --bounding-set=-sys_admin -- {sys.executable} "$@"\n')
    wrapper.chmod(0o755)
    return str(wrapper)


def give_to_nogroup(port: str) -> None:
    """What udev does for /dev/ttyUSB0 (root:dialout 0660): the port's group may read and write."""
    os.chown(port, -1, grp.getgrnam("nogroup").gr_gid)
    os.chmod(port, 0o660)


@pytest.fixture
def user_board(start_board: BoardFactory, tmp_path: Path) -> BoardHandle:
    need("setpriv")
    d = start_board(python=without_sys_admin(tmp_path))
    wait_state(d, lambda s: s["cal"] == 1, timeout=60)
    give_to_nogroup(d.port)
    return d


#: libserial's sessions per test: after every one the next opener must get in.
EXCL_SESSIONS = 5


def test_an_exclusive_claim_ends_with_its_client_for_a_non_root_user(
    user_board: BoardHandle, nobody_client: str
) -> None:
    """The daemon drops the claim in the look that finds the port unused, the one that also
    reports ``connected: false``; an opener after that gets in (the claim used to stay until
    the daemon exited)."""
    b = user_board
    stty = need("stty")
    for session in range(EXCL_SESSIONS):
        claimed = as_nobody(nobody_client, b.port, "115200", "excl", "r:300")
        assert claimed.returncode == 0, (session, claimed.stderr)
        assert json_lines(claimed.stdout.encode())[0], "the claiming client was served"
        until_nobody_is_connected(b)
        nxt = as_nobody(stty, "-F", b.port)
        assert nxt.returncode == 0, f"session {session}: the next opener was refused: {nxt.stderr.strip()}"


def test_an_exclusive_claim_holds_while_its_client_has_the_port(user_board: BoardHandle, nobody_client: str) -> None:
    """The claim still works as on a real port: a second non-root opener is refused meanwhile."""
    b = user_board
    stty = need("stty")
    before = b.state()["serial"]["rx_bytes"]
    holder = subprocess.Popen(
        ["setpriv", *NOBODY, nobody_client, b.port, "115200", "excl", "w:H", "r:3000"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
    )  # fmt: skip
    try:
        wait_state(b, lambda s: s["serial"]["rx_bytes"] > before, timeout=30)  # it claimed, then wrote
        refused = as_nobody(stty, "-F", b.port)
        assert refused.returncode != 0 and "busy" in refused.stderr.lower(), refused
        out, err = holder.communicate(timeout=60)
    finally:
        if holder.poll() is None:
            holder.kill()
            holder.wait()
    assert holder.returncode == 0, err
    assert json_lines(out)[0], "the claiming client was served"
    until_nobody_is_connected(b)
    again = as_nobody(stty, "-F", b.port)
    assert again.returncode == 0, again.stderr


# ====================================================================== modem lines
def test_modem_line_ioctls_fail_with_enotty_on_the_port_as_documented(ready_board: BoardHandle) -> None:
    fd = raw_open(ready_board.port)
    try:
        for request in (termios.TIOCMSET, termios.TIOCMBIS, termios.TIOCMBIC, termios.TIOCMGET):
            with pytest.raises(OSError) as info:
                fcntl.ioctl(fd, request, struct.pack("I", termios.TIOCM_DTR | termios.TIOCM_RTS))
            assert info.value.errno == errno.ENOTTY
    finally:
        os.close(fd)
    with open_port(ready_board) as port, pytest.raises(OSError) as info:
        port.dtr = False
    assert info.value.errno == errno.ENOTTY
    doc = (ROOT / "docs" / "hardware.md").read_text()
    section = doc.split("## DTR and RTS on the emulator's port", 1)
    assert len(section) == 2, "docs/hardware.md has a section on the emulator's DTR and RTS"
    text = section[1].split("\n## ", 1)[0]
    for said in ("`ENOTTY`", "`--rfc2217 [HOST:]PORT` carries DTR and RTS", "power-on reset", "`serial.reset_on_open"):
        assert said in text, said
