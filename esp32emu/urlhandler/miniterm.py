"""``python -m esp32emu.urlhandler.miniterm [OPTIONS] esp32emu://... [BAUD]``: pyserial's miniterm
on an emulated board.

Exactly ``python -m serial.tools.miniterm``, with ``esp32emu://`` registered first (miniterm
itself never imports esp32emu) and the board's baud, 115200, as the default instead of
miniterm's 9600 (which a CH343 profile turns into garbage, as on the real board).
"""

from __future__ import annotations

import esp32emu.urlhandler  # noqa: F401  (registers esp32emu://)
from esp32emu.urlhandler.url import DEFAULT_PROFILE

__all__ = ["main"]


def main() -> None:
    from serial.tools import miniterm

    from esp32emu.profile import load_profile

    miniterm.main(default_baudrate=load_profile(DEFAULT_PROFILE).serial.baud)


if __name__ == "__main__":
    main()
