"""Boards for the end-to-end tests: the shipped :class:`~esp32emu.testing.BoardHandle`, started
through the plugin's ``esp32emu_factory``, so every board is closed even when its test fails and
teardown runs the plugin's leak check (ptys, sockets, threads, child processes, leftover paths)."""

from __future__ import annotations

import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from esp32emu.testing import BoardHandle
from tests.e2e.wire import wait_state

#: ``start_board(seed=1, profile=..., args=(...), watch=...)``: the plugin's factory.
BoardFactory = Callable[..., BoardHandle]

#: Run a command as ``nobody``: root passes every access check (EBUSY, EACCES) a user meets.
AS_NOBODY = ["setpriv", "--reuid=nobody", "--regid=nogroup", "--clear-groups"]


@pytest.fixture
def shared_dir() -> Iterator[Path]:
    """A directory anyone may write in (pytest's tmp_path is root's own, 0700 up the tree)."""
    path = Path(tempfile.mkdtemp(prefix="esp32emu-shared-", dir="/tmp"))
    path.chmod(0o777)
    try:
        yield path
    finally:
        shutil.rmtree(path)


@pytest.fixture
def start_board(esp32emu_factory: BoardFactory) -> BoardFactory:
    """Start boards on demand (seed 1 unless given); all are stopped and leak-checked at teardown."""

    def start(*, seed: int = 1, **kw: object) -> BoardHandle:
        return esp32emu_factory(seed=seed, **kw)

    return start


@pytest.fixture
def board(start_board: BoardFactory) -> BoardHandle:
    """A fresh daemon on the default profile (seed 1)."""
    return start_board()


@pytest.fixture
def ready_board(board: BoardHandle) -> BoardHandle:
    """A daemon whose IMU calibration is done."""
    wait_state(board, lambda s: s["cal"] == 1)
    return board
