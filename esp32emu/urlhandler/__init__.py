"""``esp32emu://`` URLs for pyserial: an emulated board in any program that uses pyserial.

``import esp32emu.urlhandler`` once, and ``serial.serial_for_url("esp32emu://?seed=3")`` opens
a port with a board of its own behind it, in this process and in real time: no daemon, no
pty, so it works wherever pyserial does. The URL (:mod:`.url`) names the profile and the
daemon options; the port (:mod:`.protocol_esp32emu`) is a pyserial ``SerialBase``; the board
(:mod:`.board`) runs the daemon's loop on a background thread, and ``port.board`` is its
control plane.

Registration is pyserial's documented one: ``serial_for_url`` looks for a module
``protocol_esp32emu`` in each package named in ``serial.protocol_handler_packages``, and this
import appends this package to that list (once, however often it is imported). pyserial has
no other discovery, so a program that never imports esp32emu does not know the scheme;
``python -m esp32emu.urlhandler.miniterm`` is pyserial's miniterm with the import done.
"""

from __future__ import annotations

import serial

__all__ = ["PACKAGE", "register"]

#: What ``serial.protocol_handler_packages`` gains.
PACKAGE = __name__


def register() -> None:
    """Make ``serial.serial_for_url`` know ``esp32emu://`` (done by importing this package)."""
    if PACKAGE not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append(PACKAGE)


register()
