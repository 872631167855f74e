"""Board output to one client by whole lines: a stalled client loses lines, never half of one.

A serial client that stops reading fills its queue (a pty slave holds about 20 KB), then the
next ``write`` takes part of a line or nothing. Forwarding byte by byte would then hand the
client ``{"t":96740,"st":"DISARMED",{"t":104240,...`` when it reads again, and a JSON-lines
parser must never see that. :class:`LineGate` sits in front of such a writer and decides at
every line start: a line the client is keeping up with is written at once (byte by byte as
it arrives, so forwarding adds no latency); a line that starts while the client is stalled is
dropped whole and counted; a line the kernel took only part of is finished first, when the
client reads again (:meth:`finish`), so what arrives is always a run of whole lines.

Lines end with ``\\n`` (a ``\\r`` before it stays with its line). While no client is attached
the gate only follows the line boundaries, so a client that arrives in the middle of a line
gets nothing of it: its first byte is the first byte of a whole line.
"""

from __future__ import annotations

from collections.abc import Callable

__all__ = ["LineGate"]

#: The rest of a torn line kept for a stalled client; beyond this the output is not a line protocol.
UNFINISHED_LIMIT = 64 * 1024

_START = "start"  # at a line boundary
_WRITE = "write"  # the line in progress is being delivered
_DROP = "drop"  # the line in progress is being dropped (counted: the client was not reading)
_SKIP = "skip"  # the line in progress started before the client arrived (not counted)


class LineGate:
    """Whole-line delivery of one byte stream to one client.

    Args:
        write: puts bytes to the client without blocking; returns how many it took (0 when
            the client's queue is full). Must not raise.
    """

    def __init__(self, write: Callable[[bytes], int]) -> None:
        self._write = write
        self._mode = _START
        self._unfinished = bytearray()
        self.attached = False
        #: Whole lines dropped because the client was not reading, and their bytes.
        self.dropped_lines = 0
        self.dropped_bytes = 0

    # ------------------------------------------------------------------ clients
    def attach(self) -> None:
        """A client arrived: lines from the next line start on are for it."""
        self.attached = True

    def detach(self) -> None:
        """The client left: what was not delivered of the line in progress goes nowhere."""
        self.attached = False
        self._unfinished.clear()
        if self._mode != _START:
            self._mode = _SKIP

    @property
    def pending(self) -> bool:
        """Part of a line waits for the client to read (call :meth:`finish` when writable)."""
        return bool(self._unfinished)

    # ------------------------------------------------------------------ output
    def feed(self, data: bytes) -> None:
        """Board output as it arrives, in chunks cut anywhere."""
        if not data:
            return
        if not self.attached:
            self._mode = _START if data.endswith(b"\n") else _SKIP
            return
        pos = 0
        while pos < len(data):
            cut = data.find(b"\n", pos)
            end = len(data) if cut < 0 else cut + 1
            self._segment(data[pos:end])
            pos = end
            if cut >= 0:
                self._mode = _START

    def _segment(self, seg: bytes) -> None:
        if self._mode == _START:
            if self._unfinished:
                self._start_drop()
            else:
                taken = self._write(seg)
                if taken <= 0:
                    self._start_drop()
                else:
                    self._mode = _WRITE
                    self._unfinished += seg[taken:]
                    return
        elif self._mode == _WRITE:
            if not self._unfinished:
                self._unfinished += seg[max(0, self._write(seg)) :]
            elif len(self._unfinished) + len(seg) <= UNFINISHED_LIMIT:
                self._unfinished += seg
            else:
                self._start_drop()  # a "line" longer than any line protocol's: stop keeping it
        if self._mode == _DROP:
            self.dropped_bytes += len(seg)

    def _start_drop(self) -> None:
        self._mode = _DROP
        self.dropped_lines += 1

    def finish(self) -> bool:
        """The client can take more: send the rest of the torn line. True when nothing waits."""
        if self._unfinished:
            taken = max(0, self._write(bytes(self._unfinished)))
            del self._unfinished[:taken]
        return not self._unfinished
