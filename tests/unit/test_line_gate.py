"""LineGate: a client that stops reading loses whole lines, counted; what it gets is whole lines."""

from __future__ import annotations

import random

from esp32emu.line_gate import LineGate


class Queue:
    """A client's input queue of fixed room; :meth:`drain` is the client reading."""

    def __init__(self, room: int) -> None:
        self.room = room
        self.data = bytearray()
        self.read = bytearray()

    def write(self, data: bytes) -> int:
        n = max(0, min(len(data), self.room - len(self.data)))
        self.data += data[:n]
        return n

    def drain(self) -> None:
        self.read += self.data
        self.data.clear()


def test_random_cuts_and_stalls_deliver_whole_lines_and_count_every_dropped_one() -> None:
    rng = random.Random(15)
    for _ in range(200):
        q = Queue(rng.randrange(1, 400))
        gate = LineGate(q.write)
        gate.attach()
        lines = [f"line {i} {'x' * rng.randrange(0, 80)}\n".encode() for i in range(rng.randrange(1, 60))]
        blob = b"".join(lines)
        pos = 0
        while pos < len(blob):
            n = rng.randrange(1, 50)
            gate.feed(blob[pos : pos + n])
            pos += n
            if rng.random() < 0.2:
                q.drain()
                gate.finish()
        for _ in range(100):  # the client reads again until the torn line is finished
            q.drain()
            if gate.finish():
                break
        q.drain()
        got = bytes(q.read).split(b"\n")
        assert got[-1] == b""
        whole = [g + b"\n" for g in got[:-1]]
        it = iter(lines)
        assert all(any(w == x for x in it) for w in whole), "a subsequence of the board's lines"
        assert gate.dropped_lines == len(lines) - len(whole)
        assert gate.dropped_bytes == len(blob) - len(q.read)


def test_a_client_arriving_mid_line_gets_nothing_of_that_line() -> None:
    q = Queue(10_000)
    gate = LineGate(q.write)
    gate.feed(b'{"t":1}\n{"t":')  # nobody attached
    gate.attach()
    gate.feed(b'2}\n{"t":3}\n')
    assert bytes(q.data) == b'{"t":3}\n' and gate.dropped_lines == 0


def test_a_client_leaving_mid_line_leaves_nothing_for_the_next() -> None:
    q = Queue(5)
    gate = LineGate(q.write)
    gate.attach()
    gate.feed(b"abcdefgh\n")  # torn: 5 taken, the rest waits
    assert gate.pending
    gate.detach()
    assert not gate.pending
    q.data.clear()  # the queue is flushed at the close
    q.room = 100
    gate.attach()
    gate.feed(b"next\n")
    assert bytes(q.data) == b"next\n"
