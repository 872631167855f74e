"""The port is a real tty for every descriptor.

- a client keeps being served while other descriptors open and close the port beside it (a
  launch script's ``stty -F /dev/esp32 115200`` while the node opens the port).
"""

from __future__ import annotations

import os
import subprocess
import time

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.clients import build_termios_client, json_lines, need
from tests.e2e.wire import wait_state

pytestmark = pytest.mark.e2e

#: Lines a client must read after opening: 0.4 s of telemetry.
LINES = 20
#: How long a client may wait for them (a wait, generous for a loaded machine, not a measure).
READ_WAIT_S = 20.0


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
