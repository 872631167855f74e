"""``esp32emu://`` URLs: what each part sets, and a clear refusal for every bad one, before any board runs."""

from __future__ import annotations

import threading

import pytest
import serial

import esp32emu.urlhandler
from esp32emu.profile import PROFILE_DIR, available_profiles
from esp32emu.urlhandler.url import BoardUrl, UrlError, parse_url


def test_importing_the_package_registers_it_once_in_pyserials_list() -> None:
    import importlib

    importlib.reload(esp32emu.urlhandler)
    assert serial.protocol_handler_packages.count("esp32emu.urlhandler") == 1


@pytest.mark.parametrize(
    ("url", "expected"),
    [
        ("esp32emu://", BoardUrl("esp32emu://")),
        ("ESP32EMU://?seed=3", BoardUrl("ESP32EMU://?seed=3", seed=3)),
        (
            "esp32emu://?profile=legacy-rc-only&seed=-2&telemetry_hz=5&record=/tmp/x.mcap",
            BoardUrl(
                "esp32emu://?profile=legacy-rc-only&seed=-2&telemetry_hz=5&record=/tmp/x.mcap",
                profile="legacy-rc-only",
                seed=-2,
                telemetry_hz=5,
                record="/tmp/x.mcap",
            ),
        ),
        ("esp32emu://esp32s3-balance-cdc", BoardUrl("esp32emu://esp32s3-balance-cdc", profile="esp32s3-balance-cdc")),
        (
            "esp32emu:///tmp/my%20board.toml?seed=1",
            BoardUrl("esp32emu:///tmp/my%20board.toml?seed=1", profile="/tmp/my board.toml", seed=1),
        ),
        ("esp32emu://profiles/x.toml", BoardUrl("esp32emu://profiles/x.toml", profile="profiles/x.toml")),
    ],
)
def test_a_url_names_the_profile_and_the_daemon_options(url: str, expected: BoardUrl) -> None:
    assert parse_url(url) == expected


@pytest.mark.parametrize(
    ("url", "words"),
    [
        (
            "esp32emu://?sede=3",
            ["unknown key 'sede'", "did you mean 'seed'", "allowed: profile, seed, telemetry_hz, record"],
        ),
        ("esp32emu://?telemetry-hz=5", ["unknown key 'telemetry-hz'", "did you mean 'telemetry_hz'"]),
        ("esp32emu://?seed=three", ["seed='three' is not a whole number"]),
        ("esp32emu://?seed=1&seed=2", ["seed given twice"]),
        ("esp32emu://?seed", ["seed needs a value"]),
        ("esp32emu://?record=", ["record needs a value"]),
        ("esp32emu://legacy-rc-only?profile=esp32s3-balance", ["two profiles", "'legacy-rc-only'", "give one"]),
        ("loop://", ["not an esp32emu:// URL"]),
    ],
)
def test_a_bad_url_is_refused_naming_the_key_and_what_is_allowed(url: str, words: list[str]) -> None:
    with pytest.raises(UrlError) as info:
        parse_url(url)
    for word in words:
        assert word in str(info.value)
    assert url in str(info.value)


@pytest.mark.parametrize(
    ("url", "words"),
    [
        (
            "esp32emu://?profile=realistc",
            ["'realistc'", "not found", "shipped profiles: " + ", ".join(available_profiles())],
        ),
        ("esp32emu://no-such-board", ["'no-such-board'", "not found", "esp32s3-balance"]),
        ("esp32emu://?telemetry_hz=7", ["telemetry_hz=7", "divisor of firmware.control_hz = 1000"]),
        ("esp32emu://?telemetry_hz=2000", ["telemetry_hz=2000", "allowed 0 (events only)"]),
    ],
)
def test_serial_for_url_refuses_a_bad_profile_or_rate_and_starts_no_board(url: str, words: list[str]) -> None:
    threads = set(threading.enumerate())
    for error in (ValueError, serial.SerialException):  # either is what a pyserial program catches
        with pytest.raises(error) as info:
            serial.serial_for_url(url)
        for word in words:
            assert word in str(info.value)
    assert set(threading.enumerate()) == threads


def test_a_profile_file_path_loads_that_file(tmp_path: object) -> None:
    path = PROFILE_DIR / "esp32s3-balance-csv.toml"
    profile = parse_url(f"esp32emu://{path}").load_profile()
    assert profile.name == "esp32s3-balance-csv"
    assert profile.source == str(path)
