"""pytest plugin (entry point ``pytest11``): the board as a fixture.

Installing esp32emu is all a client project does; then::

    def test_arms(esp32emu):
        with esp32emu.serial() as ser:
            esp32emu.wait_for("ready", timeout=10)
            ser.write(b"H\\nA\\n")
            esp32emu.wait_for("armed", src="jetson", timeout=3)

``esp32emu`` is a fresh daemon on its own pty per test; ``esp32emu_factory(profile=...,
seed=..., **options)`` starts more (other profiles, extra daemon flags). The marker
``@pytest.mark.esp32emu(profile=..., seed=...)`` configures the plain fixture. Teardown stops
every board and then fails the test if a pty, socket, thread or child process it started is
still there, or a ``serial()`` handle it was given was left open (the failure names
``--esp32emu-no-leak-check``, which turns the check off).

Command-line options: ``--esp32emu-profile``, ``--esp32emu-seed`` (defaults of the fixtures),
``--esp32emu-record-dir DIR`` (record each board to ``DIR/<test>-<n>.jsonl``, for CI
artifacts) and ``--esp32emu-no-leak-check``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from esp32emu.profile_files import DEFAULT_PROFILE
from esp32emu.testing.handle import BoardHandle
from esp32emu.testing.leaks import Snapshot, find_leaks

__all__ = ["esp32emu", "esp32emu_factory", "pytest_addoption", "pytest_configure"]

Factory = Callable[..., BoardHandle]
#: The command-line option that turns the teardown leak check off (named in its failure message).
NO_LEAK_CHECK = "--esp32emu-no-leak-check"


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("esp32emu", "esp32emu board emulator")
    group.addoption("--esp32emu-profile", default=DEFAULT_PROFILE, help="default board profile")
    group.addoption("--esp32emu-seed", type=int, default=0, help="default seed of the board's random sources")
    group.addoption("--esp32emu-record-dir", default=None, metavar="DIR", help="record each board to DIR")
    group.addoption(
        NO_LEAK_CHECK,
        action="store_true",
        help="do not fail tests that leak ptys, sockets, threads, child processes or unclosed serial() handles",
    )


def pytest_configure(config: pytest.Config) -> None:
    config.addinivalue_line(
        "markers", "esp32emu(profile=None, seed=None, **options): configure the esp32emu fixture's board"
    )


def _slug(nodeid: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", nodeid)[-120:]


@pytest.fixture
def esp32emu_factory(request: pytest.FixtureRequest) -> Iterator[Factory]:
    """Start boards on demand: ``esp32emu_factory(profile="legacy-rc-only", seed=3)``.

    Each call starts one daemon subprocess on its own pty, control socket and tmpdir and
    returns its :class:`~esp32emu.testing.BoardHandle`. All are stopped at teardown, then
    the leak check runs.
    """
    config = request.config
    before = Snapshot()
    boards: list[BoardHandle] = []
    record_dir = config.getoption("--esp32emu-record-dir")

    def start(*, profile: str | None = None, seed: int | None = None, **options: Any) -> BoardHandle:
        if record_dir and "record" not in options:
            os.makedirs(record_dir, exist_ok=True)
            options["record"] = os.path.join(record_dir, f"{_slug(request.node.nodeid)}-{len(boards)}.jsonl")
        board = BoardHandle(
            profile=profile or config.getoption("--esp32emu-profile"),
            seed=config.getoption("--esp32emu-seed") if seed is None else seed,
            **options,
        )
        boards.append(board)
        return board.start()

    yield start

    paths: list[str] = []
    unclosed: list[str] = []
    for board in boards:
        board.close()
        paths += board.leftover_paths
        unclosed += board.unclosed_serials
    if config.getoption(NO_LEAK_CHECK):
        return
    leaks = unclosed + find_leaks(before, paths=paths)
    dirty = [b for b in boards if b.returncode not in (0, None)]
    leaks += [f"daemon exited with status {b.returncode} (expected 0 after SIGTERM)" for b in dirty]
    if leaks:
        pytest.fail(
            "esp32emu teardown found leaks:\n  "
            + "\n  ".join(leaks)
            + "\n(close what the test opened, e.g. 'with esp32emu.serial() as ser:'; "
            + f"{NO_LEAK_CHECK} turns this check off)",
            pytrace=False,
        )


@pytest.fixture
def esp32emu(request: pytest.FixtureRequest, esp32emu_factory: Factory) -> BoardHandle:
    """A fresh emulated board on its own pty, running for this test only.

    ``.port`` is the pty path to open; ``.serial()`` opens it with pyserial at the profile
    baud. See :class:`~esp32emu.testing.BoardHandle` for the rest of the API.
    """
    marker = request.node.get_closest_marker("esp32emu")
    options: dict[str, Any] = dict(marker.kwargs) if marker else {}
    return esp32emu_factory(**options)
