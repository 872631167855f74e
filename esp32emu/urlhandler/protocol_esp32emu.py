"""pyserial's handler for ``esp32emu://`` URLs: ``serial.serial_for_url`` finds it by this name.

pyserial maps a URL's scheme to a module ``protocol_<scheme>`` in one of the packages listed
in ``serial.protocol_handler_packages`` and instantiates its ``Serial`` class; importing
:mod:`esp32emu.urlhandler` adds that package to the list.

:class:`Serial` is a ``SerialBase`` like pyserial's own ports: opening it starts a board of
its own (:class:`~esp32emu.urlhandler.board.InProcessBoard`, real time, on a background
thread), closing it stops that board. Reads, writes and their timeouts behave as on a posix
port (``timeout=None`` blocks, ``0`` never waits, a number waits at most that long for the
whole request; ``write_timeout`` the same for ``write``, which raises ``SerialTimeoutException``
when it runs out), and the byte-level behaviour of the line (baud garbling, pacing, faults)
is the same code as behind the daemon's pty.
"""

from __future__ import annotations

from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException, SerialTimeoutException, Timeout, to_bytes

from esp32emu.transports.inprocess import InProcessTransport, PortGone
from esp32emu.uart import MAX_CLIENT_BAUD, MIN_CLIENT_BAUD
from esp32emu.urlhandler.board import InProcessBoard
from esp32emu.urlhandler.url import parse_url

__all__ = ["Serial"]


class Serial(SerialBase):  # type: ignore[misc]  # pyserial is untyped
    """A pyserial port with an emulated board behind it; see the module docstring.

    ``port.board`` (open ports only) is the board's control plane: ``port.board.state()``,
    ``port.board.fault("imu_noise", factor=5)``, ``port.board.ctl("stand")``...
    ``port.control(cmd, **fields)`` is ``port.board.request``.
    """

    is_open: bool

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._board: InProcessBoard | None = None
        super().__init__(*args, **kwargs)

    # ------------------------------------------------------------------ open / close
    def open(self) -> None:
        if self.is_open:
            raise SerialException("Port is already open.")
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        board = InProcessBoard(parse_url(self._port))  # a bad URL or profile raises here, before anything runs
        board.start()
        self._board = board
        self.is_open = True
        try:
            self._reconfigure_port()
            if not self._dsrdtr:
                self._update_dtr_state()
            if not self._rtscts:
                self._update_rts_state()
        except BaseException:
            self.close()
            raise
        self.reset_input_buffer()
        self.reset_output_buffer()

    def close(self) -> None:
        self.is_open = False
        board, self._board = self._board, None
        if board is not None:
            board.close()

    @property
    def board(self) -> InProcessBoard:
        """The board behind the open port (its control plane; see :class:`InProcessBoard`)."""
        if self._board is None:
            raise PortNotOpenError()
        return self._board

    def control(self, cmd: str, **fields: Any) -> dict[str, Any]:
        """One control request, as on the control socket: ``port.control("push", ns=2.0)``."""
        return self.board.request(cmd, **fields)

    def _line(self) -> InProcessTransport:
        if not self.is_open or self._board is None:
            raise PortNotOpenError()
        return self._board.transport

    # ------------------------------------------------------------------ settings
    def _reconfigure_port(self) -> None:
        """The baud is the one setting the board's line models (8N1 at another rate is garbage)."""
        baud = self._baudrate
        if not MIN_CLIENT_BAUD <= baud <= MAX_CLIENT_BAUD:
            raise ValueError(f"invalid baud rate {baud!r}: allowed {MIN_CLIENT_BAUD}..{MAX_CLIENT_BAUD}")
        if self.is_open:
            self._call(lambda line: line.change_baud(int(baud)))

    def _update_dtr_state(self) -> None:
        if self.is_open:
            self._call(lambda line: line.change_lines(self._dtr_state, self._rts_state))

    _update_rts_state = _update_dtr_state

    def _update_break_state(self) -> None:
        """A break reaches no part of the board that listens for one: nothing happens."""
        self._line()

    # The CH343's modem inputs as wired on the BALANCE board: CTS and DSR held active, no RI or CD.
    @property
    def cts(self) -> bool:
        self._line()
        return True

    @property
    def dsr(self) -> bool:
        self._line()
        return True

    @property
    def ri(self) -> bool:
        self._line()
        return False

    @property
    def cd(self) -> bool:
        self._line()
        return False

    # ------------------------------------------------------------------ I/O
    def _call(self, action: Any) -> Any:
        """``action(line)``, with a stopped board raised as pyserial raises a vanished device."""
        line = self._line()
        try:
            return action(line)
        except PortGone as exc:
            raise SerialException(f"{self._port}: {exc}") from None

    @property
    def in_waiting(self) -> int:
        return int(self._call(lambda line: line.in_waiting))

    @property
    def out_waiting(self) -> int:
        return int(self._call(lambda line: line.out_waiting))

    def read(self, size: int = 1) -> bytes:
        if size <= 0:
            self._line()
            return b""
        timeout = Timeout(self._timeout)
        data: bytes = self._call(lambda line: line.read(size, timeout.time_left))
        return data

    def write(self, data: Any) -> int:
        payload = to_bytes(data)
        timeout = Timeout(self._write_timeout)
        done: int = self._call(lambda line: line.send(payload, timeout.time_left))
        if done < len(payload) and not timeout.is_non_blocking and timeout.expired():
            raise SerialTimeoutException("Write timeout")
        return done

    def flush(self) -> None:
        """Wait until the board's line has taken everything written (``write_timeout`` bounds it)."""
        timeout = Timeout(self._write_timeout)
        if not self._call(lambda line: line.drain(timeout.time_left)) and not timeout.is_non_blocking:
            raise SerialTimeoutException("Write timeout")

    def reset_input_buffer(self) -> None:
        self._call(lambda line: line.clear_input())

    def reset_output_buffer(self) -> None:
        self._call(lambda line: line.clear_output())

    def cancel_read(self) -> None:
        self._call(lambda line: line.cancel_read())

    def cancel_write(self) -> None:
        self._call(lambda line: line.cancel_write())
