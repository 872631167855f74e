"""The serial line between the Jetson and the firmware: what survives the trip, and when.

Transports move bytes; this layer decides what arrives, in which state and at what time. Per
direction it applies the ``serial_drop`` / ``serial_corrupt`` / ``serial_latency`` faults and,
on a CH343 profile with ``serial.enforce_baud``, the garbling a wrong client baud causes (the
8N1 frames are replayed at the other rate by :func:`esp32emu.uart.resample`).

**Pacing** (``serial.pace`` on a ``ch343`` profile): a UART moves baud/10 bytes a second, so
each direction is a wire that is busy until its last byte is through. A line is released when
its last byte would have crossed (RX: into the firmware; TX: to the client), so the firmware
sees commands at the board time they finish arriving, in order. Time is emulator time, so a
``VirtualClock`` test gets the same pace as the real-time daemon.

- RX (Jetson -> board): the CH343 accepts at most :data:`RX_WINDOW` bytes ahead of its UART
  (USB endpoint + FIFO); beyond that it NAKs, the host's write blocks and nothing is lost.
  Transports model this by reading no more than :meth:`SerialLink.rx_room` bytes and pausing
  their reader for :meth:`SerialLink.seconds_until_rx_room` when it is zero.
- TX (board -> Jetson): the firmware prints into a ``serial.tx_buffer``-byte ring buffer that
  the UART drains. A line that does not fit is **dropped whole** (the control loop never
  blocks on the serial port, and a client never sees a torn line); ``tx_overflow_lines`` /
  ``tx_overflow_bytes`` in ``emu.state()["serial"]`` count what was lost.

While no client is connected, board output is dropped (and counted), never queued for a later
opener; a disconnect also discards TX bytes still in flight.

**Clients.** Every transport given on the command line serves at once: the pty, a TCP and an
RFC 2217 client can all be connected, each gets every line the board prints (at its own baud:
garbled if that is wrong) and each one's bytes reach the firmware. One client's coming and
going never affects another's. A transport whose client does not read drops whole lines and
reports them with :meth:`SerialLink.count_stall_drop` (``tx_stall_lines``, also counted in
``tx_overflow_lines``).

**Baud notices.** A client whose baud differs from the board's reads and writes garbage, as on
a real UART, and nothing on the wire says why; so each change to a wrong baud is announced
once to :attr:`SerialLink.notice_handlers` (the daemon prints it on stderr) and kept in the
stats (``client_baud``, ``last_client_baud``, ``baud_mismatch``).
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

from esp32emu.uart import resample

if TYPE_CHECKING:
    import random

    from esp32emu.clock import Clock
    from esp32emu.config import SerialConfig
    from esp32emu.firmware.banner import ResetKind

__all__ = ["RX_WINDOW", "BoardPort", "LineFaults", "SerialLink"]

Sink = Callable[[bytes], None]


class BoardPort(Protocol):
    """What a transport may ask of the board behind its line, and nothing more.

    The :class:`~esp32emu.emulator.Emulator` is one; a test of a transport can pass a fake.
    """

    clock: Clock

    def sync(self) -> int:
        """Catch the board up with its clock (before new input, a baud change, a reset)."""
        ...

    def reset(self, kind: ResetKind = "software") -> None:
        """Reset the board (a port opened with auto-reset, DTR/RTS releasing EN)."""
        ...

    def run_until(self, predicate: Callable[[Any], bool], timeout: float) -> bool:
        """Step a board on a stepped clock until ``predicate`` holds (a blocking in-memory read)."""
        ...


@dataclass(slots=True)
class _Client:
    """One connected client: where its bytes go and the baud its medium reports."""

    sink: Sink
    baud: int | None = None
    probe: Callable[[], int | None] | None = None
    warned: bool = False  # its current baud has been announced as wrong


@dataclass(frozen=True, slots=True)
class LineFaults:
    """What the ``serial_*`` faults do to one direction of the line now (zero: nothing).

    The fault catalogue pushes this state on every set and clear (see :mod:`esp32emu.faults`),
    so the per-byte path reads three numbers instead of looking faults up by name.
    """

    drop: float = 0.0  # probability a byte is lost
    corrupt: float = 0.0  # probability a byte gets one bit flipped
    latency_ms: float = 0.0  # added delay


#: Bytes a paced CH343 accepts from the host ahead of its UART before it applies back-pressure.
RX_WINDOW = 2048
#: While more than one paced release is pending, the loop wakes at most this often.
_COALESCE_S = 0.004


class SerialLink:
    """Both directions of the board's USB serial port.

    Built from its own parts, so it can be tested without an emulator:

    Args:
        config: the profile's ``serial`` section.
        now_us: the line's time in µs (the emulator's board-independent time).
        rng: the random source of the ``serial_*`` faults.
        deliver: where bytes that made it across go (the firmware's decoder).
        on_open: called when a client connects and ``serial.clear_partial_on_open`` is set.
        err_suppressed: the firmware's count of rate-limited ``err`` events, for :meth:`stats`.
        board: what transports may ask of the board (:class:`BoardPort`).
    """

    def __init__(
        self,
        config: SerialConfig,
        *,
        now_us: Callable[[], int],
        rng: random.Random,
        deliver: Sink,
        on_open: Callable[[], None] | None = None,
        err_suppressed: Callable[[], int] | None = None,
        board: BoardPort | None = None,
    ) -> None:
        self.config = config
        self._now_us = now_us
        self._rng = rng
        self._deliver = deliver
        self._on_open = on_open
        self._err_suppressed = err_suppressed
        #: The board behind the line, as transports may use it (catch up, reset); None: no board.
        self.board = board
        #: Connected clients in the order they arrived (the newest is the "current" one).
        self._clients: dict[Sink, _Client] = {}
        #: Called with a one-line human message when a client's baud turns wrong or right.
        self.notice_handlers: list[Callable[[str], None]] = []
        self.last_client_baud: int | None = None
        #: Transports that close and reopen the port on a cable pull, called with the ms away.
        self.hangup_handlers: list[Callable[[float], None]] = []
        #: Transports that care about a board reset (a USB CDC port re-enumerates).
        self.reset_handlers: list[Callable[[], None]] = []
        #: Called with ("in"|"out", bytes) for every byte crossing the port (control-stream taps).
        #: "in" is what the client wrote; "out" is what the (newest) client receives.
        self.taps: list[Callable[[str, bytes], None]] = []
        #: Called with the bytes exactly as the firmware receives them (after faults and pacing).
        self.board_taps: list[Callable[[bytes], None]] = []
        #: The serial_* faults' effect on each direction (set by :meth:`set_link_fault`).
        self.line_faults = {"rx": LineFaults(), "tx": LineFaults()}
        #: Delayed bytes, a heap of (due us, sequence, direction, bytes), released by :meth:`poll`.
        self.queue: list[tuple[float, int, str, bytes]] = []
        self._seq = 0
        self._wire_free = {"rx": 0.0, "tx": 0.0}  # emulator us at which each wire is idle
        self._last_due = {"rx": 0.0, "tx": 0.0}  # keeps each direction FIFO under changing latency
        self.counters = {
            "rx_bytes": 0,
            "rx_delivered": 0,
            "tx_bytes": 0,
            "tx_lines": 0,
            "tx_dropped_no_client": 0,
            "tx_overflow_lines": 0,
            "tx_overflow_bytes": 0,
            "tx_stall_lines": 0,
            "tx_stall_bytes": 0,
            "fault_dropped": 0,
            "clients_opened": 0,
            "baud_notices": 0,
        }

    # ------------------------------------------------------------------ wiring
    def attach(self, sink: Sink | None, probe: Callable[[], int | None] | None = None) -> None:
        """A client connected: board output goes to ``sink`` too (None disconnects everyone).

        Args:
            probe: asks the transport's medium for the client's current baud (a pty's termios),
                before every crossing, so a new baud takes effect on the next byte.
        """
        if sink is None:
            for old in list(self._clients):
                self.detach(old)
            return
        if sink in self._clients:
            self._clients[sink].probe = probe or self._clients[sink].probe
            return
        self._clients[sink] = _Client(sink, probe=probe)
        self.counters["clients_opened"] += 1
        if self.config.clear_partial_on_open and self._on_open is not None:
            self._on_open()

    def detach(self, sink: Sink) -> None:
        """The client behind ``sink`` left; the others stay connected."""
        client = self._clients.pop(sink, None)
        if client is None:
            return
        if client.baud is not None:
            self.last_client_baud = client.baud
        if not self._clients:
            self.purge("tx")

    def owns(self, sink: Sink) -> bool:
        """Whether ``sink`` is a connected client."""
        return sink in self._clients

    @property
    def sink(self) -> Sink | None:
        """The newest connected client, or None."""
        return next(reversed(self._clients), None) if self._clients else None

    @property
    def clients(self) -> int:
        return len(self._clients)

    def _newest(self) -> _Client | None:
        sink = self.sink
        return None if sink is None else self._clients[sink]

    @property
    def client_baud(self) -> int | None:
        """The newest client's baud (None: none connected, or its medium carries none)."""
        client = self._newest()
        return None if client is None else client.baud

    @client_baud.setter
    def client_baud(self, baud: int | None) -> None:
        client = self._newest()
        if client is not None:
            self._set_baud(client, baud)

    def set_client_baud(self, sink: Sink, baud: int | None) -> None:
        """The client behind ``sink`` now runs at ``baud`` (ignored if it is not connected)."""
        client = self._clients.get(sink)
        if client is not None:
            self._set_baud(client, baud)

    def _set_baud(self, client: _Client, baud: int | None) -> None:
        if baud == client.baud:
            return
        client.baud = baud
        if baud is not None:
            self.last_client_baud = baud
        wrong = self._wrong(baud)
        if wrong or client.warned:  # every change to a wrong baud, and the fix
            client.warned = wrong
            s = self.config
            if wrong:
                msg = (
                    f"esp32emu: serial client at {baud} baud, the board runs at {s.baud} baud: "
                    "the client reads and writes garbage (set the client to the board's baud)"
                )
            else:
                msg = f"esp32emu: serial client now at {baud} baud, the board's baud: the line is clean"
            self.counters["baud_notices"] += 1
            for handler in list(self.notice_handlers):
                handler(msg)

    def _wrong(self, baud: int | None) -> bool:
        s = self.config
        return s.kind == "ch343" and s.enforce_baud and baud is not None and baud != s.baud

    def _probe(self, client: _Client) -> None:
        if client.probe is not None:
            self._set_baud(client, client.probe())

    def baud_mismatch(self) -> bool:
        """True when a CH343 board enforcing its baud sees the newest client at another rate."""
        return self._wrong(self.client_baud)

    def count_stall_drop(self, nbytes: int) -> None:
        """A transport dropped one whole line because its client is not reading."""
        self.counters["tx_stall_lines"] += 1
        self.counters["tx_stall_bytes"] += nbytes
        self.counters["tx_overflow_lines"] += 1
        self.counters["tx_overflow_bytes"] += nbytes

    @property
    def paced(self) -> bool:
        """Whether the line runs at the UART's pace (CH343 with ``serial.pace``)."""
        s = self.config
        return s.kind == "ch343" and s.pace

    def _rate(self, direction: str, client: _Client | None = None) -> float:
        """Wire speed in bytes per second; RX is clocked by the host's (CH343's) baud."""
        baud = self.config.baud
        if direction == "rx" and client is not None and self._wrong(client.baud):
            assert client.baud is not None
            baud = client.baud
        return baud / 10.0

    # ------------------------------------------------------------------ directions
    def from_client(self, data: bytes, sink: Sink | None = None) -> None:
        """Bytes written by a client (``sink`` names it; default the newest), towards the firmware."""
        self.counters["rx_bytes"] += len(data)
        for tap in self.taps:
            tap("in", data)
        client = self._clients.get(sink) if sink is not None else self._newest()
        if client is not None:
            self._probe(client)
        if client is not None and self._wrong(client.baud):
            assert client.baud is not None
            wire = resample(data, client.baud, self.config.baud)
            segments = [(self._faults("rx", wire), len(data))]
        elif self.paced and data.count(b"\n") > 1:
            # each line arrives when its own last byte is through, not when the chunk is
            segments = [(self._faults("rx", seg), len(seg)) for seg in data.splitlines(keepends=True)]
        else:
            segments = [(self._faults("rx", data), len(data))]
        for seg, wire_len in segments:
            self._send("rx", seg, wire_len, client)

    def board_tx(self, data: bytes) -> None:
        """Bytes the firmware prints (one line), towards every client."""
        if not self._clients:
            self.counters["tx_dropped_no_client"] += len(data)
            return
        if self.paced and self.tx_backlog() + len(data) > self.config.tx_buffer:
            self.counters["tx_overflow_lines"] += 1
            self.counters["tx_overflow_bytes"] += len(data)
            return
        wire_len = len(data)
        data = self._faults("tx", data)
        self._send("tx", data, wire_len)

    def _send(self, direction: str, data: bytes, wire_len: int, client: _Client | None = None) -> None:
        now = float(self._now_us())
        due = now
        if self.paced:
            start = max(now, self._wire_free[direction])
            due = start + wire_len * 1e6 / self._rate(direction, client)
            self._wire_free[direction] = due
        if not data:
            return
        delay_ms = self.line_faults[direction].latency_ms
        if delay_ms:
            due += delay_ms * 1000.0
        due = max(due, self._last_due[direction])
        self._last_due[direction] = due
        if due <= now:
            self._release(direction, data)
            return
        self._seq += 1
        heapq.heappush(self.queue, (due, self._seq, direction, data))

    def _release(self, direction: str, data: bytes) -> None:
        if direction == "rx":
            self.counters["rx_delivered"] += len(data)
            for board_tap in self.board_taps:
                board_tap(data)
            self._deliver(data)
            return
        if not self._clients:
            self.counters["tx_dropped_no_client"] += len(data)
            return
        newest = self.sink
        board_baud = self.config.baud
        for sink, client in list(self._clients.items()):  # a sink may detach while we write
            self._probe(client)
            baud = client.baud
            out = resample(data, board_baud, baud) if baud is not None and self._wrong(baud) else data
            self.counters["tx_bytes"] += len(out)
            self.counters["tx_lines"] += 1
            if sink == newest:
                for tap in self.taps:
                    tap("out", out)
            sink(out)

    def poll(self) -> None:
        """Release delayed bytes whose time has come (called every emulator step)."""
        q = self.queue
        while q and q[0][0] <= self._now_us():
            _, _, direction, data = heapq.heappop(q)
            self._release(direction, data)

    def seconds_to_next_release(self) -> float:
        """Emulator seconds until the next queued bytes are due (the loop's wake-up).

        Several pending releases (a paced flood) are coalesced into one wake-up every few ms:
        each emulator step still releases at its exact board time, the loop just sleeps longer.
        """
        if not self.queue:
            return 1.0
        wait = max(0.0, (self.queue[0][0] - self._now_us()) / 1_000_000)
        if len(self.queue) > 1:
            wait = max(wait, _COALESCE_S)
        return wait

    # ------------------------------------------------------------------ pacing state
    def _backlog(self, direction: str) -> int:
        if not self.paced:
            return 0
        busy_us = self._wire_free[direction] - self._now_us()
        return max(0, int(busy_us * self._rate(direction, self._newest()) / 1e6 + 0.999))

    def tx_backlog(self) -> int:
        """Bytes in the firmware's TX buffer not yet shifted out."""
        return self._backlog("tx")

    def rx_backlog(self) -> int:
        """Bytes accepted from the host that the UART has not delivered yet."""
        return self._backlog("rx")

    def rx_room(self) -> int:
        """How many more bytes a transport may take from its client now (back-pressure)."""
        if not self.paced:
            return 1 << 30
        return max(0, RX_WINDOW - self.rx_backlog())

    def seconds_until_rx_room(self) -> float:
        """How long a paused transport should wait before reading again (half the window drains)."""
        if not self.paced:
            return 0.0
        target = RX_WINDOW // 2
        excess = self.rx_backlog() - target
        return max(0.005, excess / self._rate("rx", self._newest()))

    def purge(self, direction: str) -> None:
        """Discard bytes in flight one way (``rx``: towards the firmware, ``tx``: to the client)."""
        self.queue[:] = [item for item in self.queue if item[2] != direction]
        heapq.heapify(self.queue)
        self._wire_free[direction] = self._last_due[direction] = float(self._now_us())

    # ------------------------------------------------------------------ faults
    def set_link_fault(self, what: str, direction: str | None, value: float) -> None:
        """Set one ``serial_*`` effect (``drop``, ``corrupt`` or ``latency_ms``) on ``direction``
        (``rx``, ``tx`` or ``both``) and zero it on the other; ``None`` zeroes it both ways."""
        for way in ("rx", "tx"):
            on = direction in (way, "both")
            self.line_faults[way] = replace(self.line_faults[way], **{what: value if on else 0.0})

    def _faults(self, direction: str, data: bytes) -> bytes:
        faults = self.line_faults[direction]
        drop, corrupt = faults.drop, faults.corrupt
        if not drop and not corrupt:
            return data
        rng = self._rng
        out = bytearray()
        for byte in data:
            if drop and rng.random() < drop:
                self.counters["fault_dropped"] += 1
                continue
            if corrupt and rng.random() < corrupt:
                byte ^= 1 << rng.randrange(8)
            out.append(byte)
        return bytes(out)

    # ------------------------------------------------------------------ port events
    def hangup(self, ms: float) -> None:
        """Cable pull: the transport closes the port and brings it back after ``ms``."""
        self.purge("tx")
        for handler in list(self.hangup_handlers):
            handler(ms)

    def board_reset(self) -> None:
        """The board reset: bytes in flight are lost; a USB CDC port re-enumerates (transport)."""
        self.purge("rx")
        self.purge("tx")
        for handler in list(self.reset_handlers):
            handler()

    def stats(self) -> dict[str, Any]:
        """Counters and line state for ``emu.state()["serial"]``."""
        return {
            **self.counters,
            "client_baud": self.client_baud,
            "last_client_baud": self.last_client_baud,
            "board_baud": self.config.baud,
            "baud_mismatch": self._wrong(self.client_baud if self._clients else self.last_client_baud),
            "clients": len(self._clients),
            "err_suppressed": self._err_suppressed() if self._err_suppressed is not None else 0,
            "connected": bool(self._clients),
            "paced": self.paced,
            "rx_backlog": self.rx_backlog(),
            "tx_backlog": self.tx_backlog(),
        }
