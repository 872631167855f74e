"""The serial link is built from its own parts (config, time, rng, deliver), and transports talk to
a narrow board port: both are testable without an emulator."""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any

from esp32emu.clock import VirtualClock
from esp32emu.config import SerialConfig
from esp32emu.serial_link import SerialLink
from esp32emu.transports.base import make_transport


class FakeBoard:
    """A BoardPort that only records what the transport asked of it."""

    def __init__(self) -> None:
        self.clock = VirtualClock()
        self.calls: list[str] = []

    def sync(self) -> int:
        self.calls.append("sync")
        return 0

    def reset(self, kind: str = "software") -> None:
        self.calls.append(f"reset {kind}")

    def run_until(self, predicate: Callable[[Any], bool], timeout: float) -> bool:
        self.calls.append("run_until")
        return bool(predicate(self))


def _link(board: FakeBoard | None = None, **config: Any) -> tuple[SerialLink, list[bytes], list[int]]:
    now = [0]
    delivered: list[bytes] = []
    link = SerialLink(
        SerialConfig(**config), now_us=lambda: now[0], rng=random.Random(1), deliver=delivered.append, board=board
    )
    return link, delivered, now


def test_a_link_alone_delivers_delays_and_drops_by_its_own_state() -> None:
    link, delivered, now = _link()
    link.from_client(b"H\n")
    assert delivered == [b"H\n"]
    link.set_link_fault("latency_ms", "rx", 5.0)
    link.from_client(b"A\n")
    assert delivered == [b"H\n"] and link.queue
    now[0] = 5_000
    link.poll()
    assert delivered == [b"H\n", b"A\n"]
    link.set_link_fault("latency_ms", None, 0.0)
    link.set_link_fault("drop", "rx", 1.0)
    link.from_client(b"D\n")
    assert delivered == [b"H\n", b"A\n"] and link.stats()["fault_dropped"] == 2
    assert link.stats()["board_baud"] == 115200 and link.stats()["err_suppressed"] == 0


def test_a_transport_talks_to_the_board_port_only() -> None:
    board = FakeBoard()
    link, delivered, _ = _link(board, reset_on_open=True)
    transport = make_transport("loop", link, None)
    port = transport.open()  # type: ignore[attr-defined]
    assert board.calls == ["reset poweron"]  # serial.reset_on_open, read from the link's config
    port.write(b"H\n")
    assert delivered == [b"H\n"] and board.calls[-1] == "sync"  # caught up before the input
    port.close()


def test_a_transport_made_without_a_loop_says_it_needs_one() -> None:
    import pytest

    from esp32emu.errors import TransportError

    link, _, _ = _link(FakeBoard())
    pty = make_transport("pty", link, None)
    with pytest.raises(TransportError, match="pty transport needs the daemon's selector loop"):
        pty.loop  # noqa: B018 - the property is the test
