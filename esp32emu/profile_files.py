"""Which profiles esp32emu ships, found with ``os`` alone.

:mod:`esp32emu.profile` lists them from here, and so does the plain start
(:mod:`esp32emu.launch`), which must know that ``--profile NAME`` is a shipped profile (one
that loads: the tests load every one) before it prints the port, and long before the profile
code is imported.
"""

from __future__ import annotations

import os

__all__ = ["DEFAULT_PROFILE", "PROFILE_DIRECTORY", "shipped_profile_files"]

#: The profile a board gets when none is named (daemon, pytest plugin, scenarios, URLs, replay).
DEFAULT_PROFILE = "esp32s3-balance"

#: Where the shipped profiles live.
PROFILE_DIRECTORY = os.path.join(os.path.dirname(os.path.realpath(__file__)), "profiles")


def shipped_profile_files() -> dict[str, str]:
    """Shipped profile names -> their files, by name (``NAME.toml`` in :data:`PROFILE_DIRECTORY`)."""
    try:
        names = os.listdir(PROFILE_DIRECTORY)
    except OSError:
        return {}
    return {
        entry[: -len(".toml")]: os.path.join(PROFILE_DIRECTORY, entry)
        for entry in sorted(names)
        if entry.endswith(".toml") and not entry.startswith(".")
    }
