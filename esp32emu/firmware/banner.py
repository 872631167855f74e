"""The boot banner an ESP32-S3 prints on its UART before the application starts.

The ROM bootloader prints the chip's ROM build, the reset reason and the segments it loads;
the ESP-IDF second-stage bootloader and the application's startup log follow. Clients that
scan for the first protocol line must skip all of this, exactly as they do on the real board —
which is why the emulator prints it. The profile's ``[boot]`` table sets the build details
(IDF version, chip revision, flash), the reset kind sets the ``rst:`` line.
"""

from __future__ import annotations

from typing import Literal

from esp32emu.config import BootConfig

__all__ = ["RESET_REASONS", "ResetKind", "boot_banner"]

#: Why the chip booted, as the wire and the control socket spell it.
ResetKind = Literal["poweron", "software", "brownout", "usb"]

#: reset kind -> the ROM's ``rst:`` text (ESP32-S3 reset reason codes).
RESET_REASONS: dict[ResetKind, str] = {
    "poweron": "0x1 (POWERON)",
    "software": "0xc (RTC_SW_CPU_RST)",
    "brownout": "0xf (RTCWDT_BROWN_OUT_RESET)",
    "usb": "0x15 (USB_UART_CHIP_RESET)",
}


def boot_banner(reset: ResetKind, *, version: str, profile: str, boot: BootConfig | None = None) -> list[str]:
    """The banner lines for a reset kind (see :data:`RESET_REASONS`).

    Args:
        reset: why the chip booted.
        version: the application version (``firmware.version``).
        profile: the project name the app prints.
        boot: the profile's ``[boot]`` table (defaults: ESP-IDF v5.1.2 on a v0.2 chip, 8 MB DIO).
    """
    b = boot or BootConfig()
    rst = RESET_REASONS[reset]
    mode = b.flash_mode
    return [
        "ESP-ROM:esp32s3-20210327",
        "Build:Mar 27 2021",
        f"rst:{rst},boot:0x8 (SPI_FAST_FLASH_BOOT)",
        "SPIWP:0xee",
        f"mode:{mode}, clock div:1",
        "load:0x3fce3818,len:0x16f8",
        "load:0x403c9700,len:0x4",
        "load:0x403c9704,len:0xc00",
        "load:0x403cc700,len:0x2eb0",
        "entry 0x403c9908",
        f"I (27) boot: ESP-IDF {b.idf_version} 2nd stage bootloader",
        f"I (27) boot: compile time {b.compile_time}",
        "I (28) boot: Multicore bootloader",
        f"I (31) boot: chip revision: {b.chip_revision}",
        "I (35) boot.esp32s3: Boot SPI Speed : 80MHz",
        f"I (40) boot.esp32s3: SPI Mode       : {mode}",
        f"I (45) boot.esp32s3: SPI Flash Size : {b.flash_size}",
        "I (50) boot: Enabling RNG early entropy source...",
        "I (61) boot: Loaded app from partition at offset 0x10000",
        "I (62) boot: Disabling RNG early entropy source...",
        "I (250) cpu_start: Multicore app",
        "I (250) cpu_start: Pro cpu up.",
        "I (251) cpu_start: Starting app cpu, entry point is 0x40375a2c",
        "I (262) cpu_start: Pro cpu start user code",
        f"I (262) app_init: Project name:     {profile}",
        f"I (267) app_init: App version:      {version}",
        f"I (272) app_init: Compile time:     {b.compile_time}",
        f"I (277) app_init: ESP-IDF:          {b.idf_version}",
        "I (300) main_task: Calling app_main()",
    ]
