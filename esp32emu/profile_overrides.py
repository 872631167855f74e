"""Numeric profile keys changed for one run: ``--matrix safety.arm_tilt_deg=5..15/3``.

A scenario suite or campaign can vary any number-valued profile key (``SECTION.KEY`` of
:mod:`esp32emu.config`) without a profile file per value. The changed profile goes through the
same validation as a file (ranges, cross-checks such as ``arm_tilt_deg <= tilt_fault_deg``), so
a value a profile file could not hold is refused the same way.
"""

from __future__ import annotations

import typing
from collections.abc import Iterable
from typing import Any

from esp32emu import config as cfg
from esp32emu.errors import ProfileError
from esp32emu.profile import Profile, profile_from_dict

__all__ = ["apply_overrides", "numeric_key_type"]


def numeric_key_type(dotted: str) -> type | None:
    """``int`` or ``float`` for a number-valued profile key ``SECTION.KEY``; None for any other name."""
    section, _, key = dotted.partition(".")
    cls = cfg.SECTIONS.get(section)
    if cls is None or not key:
        return None
    tp = typing.get_type_hints(cls).get(key)
    return tp if tp in (int, float) else None


def apply_overrides(profile: Profile, overrides: Iterable[tuple[str, float]]) -> Profile:
    """``profile`` with each numeric key set (raises ProfileError naming the key when refused)."""
    changes = list(overrides)
    if not changes:
        return profile
    raw: dict[str, Any] = profile.to_dict()
    raw.pop("source", None)
    for dotted, value in changes:
        tp = numeric_key_type(dotted)
        if tp is None:
            raise ProfileError(f"{dotted}: not a numeric profile key (SECTION.KEY)", key=dotted, value=value)
        section, _, key = dotted.partition(".")
        raw[section][key] = tp(value) if tp is float or float(value).is_integer() else value
    return profile_from_dict(raw, source=profile.source)
