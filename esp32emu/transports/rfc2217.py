"""The board's serial port over RFC 2217 (Telnet COM-port control), for ``rfc2217://`` clients.

Built on pyserial's :class:`serial.rfc2217.PortManager`, the server-side Telnet/RFC 2217 state
machine: every byte off the socket goes through ``PortManager.filter()``, which answers the
option negotiation and applies SET-BAUDRATE / SET-CONTROL requests to a port object we give it.
That port object is the CH343 as the network client sees it:

- the baud the client sets counts exactly like a termios baud on the pty: with
  ``serial.enforce_baud`` a mismatch garbles both directions (:mod:`esp32emu.serial_link`);
- DTR/RTS drive the ESP32 auto-reset circuit of CH343 boards (two cross-coupled transistors):
  EN is pulled low while RTS is asserted and DTR is not, and the chip boots when EN is
  released — ``emu.reset("poweron")``, banner and recalibration included. (IO0 low at that
  moment would select the ROM download mode on real silicon; the emulator always boots the
  application.) pyserial's own open sequence asserts DTR before RTS, so merely opening the
  port never resets the board — as with a real CH343 and pyserial.

Connection handling (one client, a newcomer replaces the old one) is :mod:`.tcp`'s. The port
object, :class:`VirtualPort`, is also what ``esp32emu tap --rfc2217`` serves the Jetson
(:mod:`esp32emu.tap_rfc2217`): it hands every request to a :class:`PortOwner`, here the
emulated board, there the real board's port.

Hostile or broken clients: a SET-BAUDRATE outside the CH343's range
(:data:`~esp32emu.uart.MIN_CLIENT_BAUD`..:data:`~esp32emu.uart.MAX_CLIENT_BAUD`) is refused —
``PortManager`` answers with the rate kept — and a Telnet or RFC 2217 sequence that the state
machine chokes on (a truncated subnegotiation, an unknown parity code, a stray ``IAC SE``)
ends that client's connection with one line on stderr; the daemon and the board carry on.
"""

from __future__ import annotations

import sys
from typing import Any, Protocol

from serial import rfc2217 as _rfc2217

from esp32emu.transports.tcp import TcpTransport
from esp32emu.uart import MAX_CLIENT_BAUD, MIN_CLIENT_BAUD

__all__ = [
    "PortOwner",
    "Rfc2217Transport",
    "VirtualPort",
    "bad_sequence_reason",
    "filter_client_bytes",
    "port_manager",
    "telnet_escape",
]

_IAC = b"\xff"
#: RFC 2217 COM-PORT-OPTION commands a client sends, by code: the names a log line uses.
_COMMANDS = {
    0: "SIGNATURE",
    1: "SET-BAUDRATE",
    2: "SET-DATASIZE",
    3: "SET-PARITY",
    4: "SET-STOPSIZE",
    5: "SET-CONTROL",
    6: "NOTIFY-LINESTATE",
    7: "NOTIFY-MODEMSTATE",
    8: "FLOWCONTROL-SUSPEND",
    9: "FLOWCONTROL-RESUME",
    10: "SET-LINESTATE-MASK",
    11: "SET-MODEMSTATE-MASK",
    12: "PURGE-DATA",
}
#: Value bytes each setting command carries (SET-BAUDRATE a 32-bit rate, the others one code).
_VALUE_BYTES = {1: 4, 2: 1, 3: 1, 4: 1, 5: 1, 10: 1, 11: 1, 12: 1}


def bad_sequence_reason(suboption: bytes | bytearray | None, exc: Exception) -> str:
    """What was wrong with the Telnet/RFC 2217 sequence pyserial's ``PortManager`` choked on.

    ``suboption`` is the subnegotiation it was processing (``PortManager.suboption``; None when
    none was open), ``exc`` what it raised (a KeyError is a code its tables lack). The answer is
    a phrase for a log line, in protocol terms — never the Python exception text
    (``KeyError(9)`` tells a user nothing about what their client sent).
    """
    if suboption is None:
        return "an end of subnegotiation (IAC SE) with none begun"
    if suboption[:1] != _rfc2217.COM_PORT_OPTION or len(suboption) < 2:
        return f"a subnegotiation it could not apply (bytes {bytes(suboption).hex(' ') or 'none'})"
    code, value = suboption[1], bytes(suboption[2:])
    name = _COMMANDS.get(code, f"COM-PORT command {code}")
    want = _VALUE_BYTES.get(code)
    if want is not None and len(value) < want:
        return f"{name} cut short ({len(value)} of its {want} value bytes)"
    if want == 1 and isinstance(exc, KeyError):
        return f"{name} with value {value[0]}, which RFC 2217 does not define"
    return f"{name} with value bytes {value.hex(' ') or 'none'} that it could not apply"


class PortOwner(Protocol):
    """What a :class:`VirtualPort` applies its client's requests to: the emulated board or a tap's real one."""

    def current_baud(self) -> int:
        """The rate the client is told the port runs at."""
        ...

    def apply_baud(self, baud: int) -> bool:
        """The client set a rate (already within the CH343's range); False refuses it."""
        ...

    def modem_changed(self, dtr: bool, rts: bool, moved: str) -> None:
        """The client set DTR or RTS (``moved`` says which); both lines' levels after it."""
        ...

    def purge(self, direction: str) -> None:
        """The client purged a buffer: ``tx`` what is on its way to it, ``rx`` what it sent."""
        ...

    def send_raw(self, data: bytes) -> None:
        """A Telnet reply to the client, as it is (already escaped)."""
        ...


class VirtualPort:
    """The serial-port attributes ``PortManager`` reads and writes, handed to a :class:`PortOwner`.

    Args:
        owner: what baud, modem-line and purge requests are applied to.
        dtr, rts: the lines' levels before the client sets them.
    """

    def __init__(self, owner: PortOwner, *, dtr: bool, rts: bool) -> None:
        self._owner = owner
        self.bytesize = 8
        self.parity = "N"
        self.stopbits = 1
        self.xonxoff = False
        self.rtscts = False
        self.break_condition = False
        self._dtr = dtr
        self._rts = rts
        # CH343 modem inputs as wired on the BALANCE board: CTS/DSR pulled active, no RI/CD.
        self.cts = True
        self.dsr = True
        self.ri = False
        self.cd = False

    @property
    def baudrate(self) -> int:
        return self._owner.current_baud()

    @baudrate.setter
    def baudrate(self, value: int) -> None:
        if not MIN_CLIENT_BAUD <= value <= MAX_CLIENT_BAUD:  # PortManager keeps the old rate
            raise ValueError(f"baud rate {value!r} outside {MIN_CLIENT_BAUD}..{MAX_CLIENT_BAUD}")
        if not self._owner.apply_baud(int(value)):
            raise ValueError(f"the port refused {value} baud")

    @property
    def dtr(self) -> bool:
        return self._dtr

    @dtr.setter
    def dtr(self, value: bool) -> None:
        self._dtr = bool(value)
        self._owner.modem_changed(self._dtr, self._rts, "dtr")

    @property
    def rts(self) -> bool:
        return self._rts

    @rts.setter
    def rts(self, value: bool) -> None:
        self._rts = bool(value)
        self._owner.modem_changed(self._dtr, self._rts, "rts")

    def reset_input_buffer(self) -> None:
        """PURGE receive buffer: output still in flight towards the client is discarded."""
        self._owner.purge("tx")

    def reset_output_buffer(self) -> None:
        """PURGE transmit buffer: client bytes not yet delivered are discarded."""
        self._owner.purge("rx")


class _Replies:
    """What ``PortManager`` writes its Telnet replies to: the owner's client, as they are."""

    def __init__(self, owner: PortOwner) -> None:
        self._owner = owner

    def write(self, data: bytes) -> None:
        self._owner.send_raw(bytes(data))


def port_manager(owner: PortOwner, *, dtr: bool, rts: bool) -> _rfc2217.PortManager:
    """pyserial's server-side RFC 2217 state machine for one client connection of ``owner``.

    ``PortManager`` sends its option requests from its constructor, over the new connection.
    """
    return _rfc2217.PortManager(VirtualPort(owner, dtr=dtr, rts=rts), _Replies(owner))


def filter_client_bytes(manager: _rfc2217.PortManager, data: bytes, who: str) -> bytes | None:
    """The client's data bytes once ``manager`` has applied its Telnet/RFC 2217 requests, or
    None after a sequence it chokes on (said on stderr: the caller then drops that client)."""
    chunks: list[bytes] = []
    try:
        for chunk in manager.filter(data):
            chunks.append(chunk)
    except Exception as exc:  # pyserial's state machine trusts its peer; we cannot
        print(
            f"{who}: rfc2217: closing the client connection after a bad Telnet/RFC 2217 sequence: "
            f"{bad_sequence_reason(manager.suboption, exc)}",
            file=sys.stderr,
            flush=True,
        )
        return None
    return b"".join(chunks)


def telnet_escape(data: bytes) -> bytes:
    """Data bytes as Telnet carries them (``IAC`` doubled; ``PortManager.escape`` a byte at a time)."""
    return data.replace(_IAC, _IAC + _IAC)


class Rfc2217Transport(TcpTransport):
    """Serve the port over RFC 2217 on a listening TCP socket (see the module docstring)."""

    name = "rfc2217"
    scheme = "rfc2217"

    def __init__(self, serial: Any, loop: Any, **options: Any) -> None:
        super().__init__(serial, loop, **options)
        self.manager: _rfc2217.PortManager | None = None
        self.resets = 0
        self._baud = self.serial.config.baud
        self._en_low = False

    def _client_started(self) -> None:
        self._baud = self.serial.config.baud
        self._en_low = False
        self.manager = port_manager(self, dtr=False, rts=False)

    def _client_stopped(self) -> None:
        self.manager = None

    def _incoming(self, data: bytes) -> None:
        manager = self.manager
        if manager is None:
            return
        payload = filter_client_bytes(manager, data, "esp32emu")
        if payload is None:
            self._drop_client()
        elif payload:
            self.received(payload)

    def write(self, data: bytes) -> None:
        self.send_raw(telnet_escape(data))

    # ------------------------------------------------------------------ the port owner
    def current_baud(self) -> int:
        return self._baud

    def apply_baud(self, baud: int) -> bool:
        """The client set its baud over the network: it counts like a termios baud."""
        self._baud = baud
        self.board.sync()
        self.set_client_baud(baud)
        return True

    def modem_changed(self, dtr: bool, rts: bool, moved: str) -> None:
        """EN is held low while RTS is asserted and DTR is not; released, it boots the board."""
        en_low = rts and not dtr
        if self._en_low and not en_low:
            self.resets += 1
            emu = self.board
            emu.sync()
            emu.reset("poweron")
        self._en_low = en_low

    def purge(self, direction: str) -> None:
        self.serial.purge(direction)
