"""The mode manager: who drives, RC sticks or the Jetson (SPEC §5)."""

from __future__ import annotations

from esp32emu.config import ModeConfig
from esp32emu.firmware.crsf import RC_CENTRE_US, RC_HALF_SPAN_US

__all__ = ["RC_CENTRE_US", "RC_HALF_SPAN_US", "select_mode", "stick_to_drive", "blend_drive"]


def select_mode(rc_live: bool, ch6_us: int, cfg: ModeConfig) -> str:
    """``RC`` / ``ASSIST`` / ``AUTO`` from CH6; ``AUTO`` whenever RC is not live."""
    if not rc_live:
        return "AUTO"
    if ch6_us < cfg.rc_below_us:
        return "RC"
    if ch6_us > cfg.auto_above_us:
        return "AUTO"
    return "ASSIST"


def stick_to_drive(us: int, drive_max: int) -> int:
    """A stick channel in microseconds mapped linearly to +/- ``drive_max``."""
    value = round((us - RC_CENTRE_US) * drive_max / RC_HALF_SPAN_US)
    return max(-drive_max, min(drive_max, value))


def blend_drive(
    mode: str,
    *,
    jetson: tuple[int, int],
    rc_sticks: tuple[int, int],
    cfg: ModeConfig,
) -> tuple[int, int]:
    """The drive setpoint (speed, steer) for a mode. ``rc_sticks`` is already in drive units."""
    if mode == "RC":
        return rc_sticks
    if mode == "ASSIST":
        w = cfg.assist_steer_rc_weight
        return jetson[0], round(w * rc_sticks[1] + (1.0 - w) * jetson[1])
    return jetson
