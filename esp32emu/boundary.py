"""The types that cross the boundary between the firmware and the rest of esp32emu.

The firmware (``esp32emu.firmware``) is pure logic: it is handed IMU samples and hands back
what it put out. The plant makes the samples, the emulator and the transports carry the
output. Those two types live here, in a module that imports neither side, so the firmware
imports alone (``import esp32emu.firmware.board`` loads firmware, config and this module, and
nothing of the plant, the emulator or the I/O).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from esp32emu.streams import EmissionKind

__all__ = ["Emission", "ImuSample"]


# Pays: ImuSample and Emission as frozen dataclasses cost 24.5 k instructions a step more, compiled (callgrind).
class ImuSample:
    """One IMU reading in the body frame (x forward, y left, z up).

    Treated as immutable by every reader. Two are built every control tick, so the class is
    written out rather than made by ``dataclass``: a frozen dataclass costs 0.83 µs to build
    against 0.20 µs (CPython 3.11), and in the compiled build (``esp32emu.build``) the
    ``__init__`` a dataclass generates stays interpreted while this one compiles.

    Attributes:
        ax, ay, az: specific force, m/s^2 (upright at rest about (0, 0, +9.81)).
        gx, gy, gz: angular rate, deg/s: roll rate, pitch rate (+ pitching forward) and yaw
            rate (+ turning left).
    """

    __slots__ = ("ax", "ay", "az", "gx", "gy", "gz")

    def __init__(self, ax: float, ay: float, az: float, gx: float, gy: float, gz: float) -> None:
        self.ax = ax
        self.ay = ay
        self.az = az
        self.gx = gx
        self.gy = gy
        self.gz = gz

    def axes(self) -> tuple[float, float, float, float, float, float]:
        """``(ax, ay, az, gx, gy, gz)``."""
        return (self.ax, self.ay, self.az, self.gx, self.gy, self.gz)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ImuSample):
            return NotImplemented
        return self.axes() == other.axes()

    __hash__ = None  # type: ignore[assignment]  # equal by value but not immutable

    def __repr__(self) -> str:
        return "ImuSample(ax={!r}, ay={!r}, az={!r}, gx={!r}, gy={!r}, gz={!r})".format(*self.axes())

    def is_finite(self) -> bool:
        """False if any axis is NaN or infinite (a faulted sensor).

        Asked twice every control tick (the board's sensor check, the attitude filter), so it
        is arithmetic: a sum is non-finite exactly when one of its terms is NaN or infinite,
        and then ``v - v`` is NaN (``math.isfinite`` would be a generic call in the compiled
        build).
        """
        # Pays: all(math.isfinite(...)) over the axes costs 7.8 k instructions a step more, compiled (callgrind).
        v = self.ax + self.ay + self.az + self.gx + self.gy + self.gz
        return v - v == 0.0


class Emission:
    """One thing the board put out.

    Treated as immutable by every reader (the serial link, the control server, recorders and
    the TUI share one). Written out rather than a frozen dataclass for the same reason as
    :class:`ImuSample`: one is built for every line and motor frame, and a frozen dataclass's
    ``__init__`` is slow and stays interpreted in the compiled build.

    Attributes:
        kind: ``text`` (boot banner line), ``event``, ``telemetry`` or ``motor``.
        t: board time in ms since boot.
        data: the event/telemetry dict, the text line, or ``{"t","l","r"}`` for a motor frame.
        wire: the bytes sent to the Jetson, or None for what never reaches the serial port.
    """

    __slots__ = ("data", "kind", "t", "wire")

    def __init__(self, kind: EmissionKind, t: int, data: Any, wire: bytes | None) -> None:
        self.kind = kind
        self.t = t
        self.data = data
        self.wire = wire

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Emission):
            return NotImplemented
        return (self.kind, self.t, self.data, self.wire) == (other.kind, other.t, other.data, other.wire)

    __hash__ = None  # type: ignore[assignment]  # its data is a dict

    def __repr__(self) -> str:
        return f"Emission(kind={self.kind!r}, t={self.t!r}, data={self.data!r}, wire={self.wire!r})"
