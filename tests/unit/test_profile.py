"""Profiles: shipped files load, extends merges, and every bad value is named with its range."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from esp32emu.errors import ProfileError
from esp32emu.profile import available_profiles, load_profile


def test_shipped_profiles() -> None:
    names = set(available_profiles())
    assert {"esp32s3-balance", "esp32s3-balance-cdc", "legacy-rc-only"} <= names
    default = load_profile()
    assert default.name == "esp32s3-balance"
    assert (default.serial.kind, default.serial.baud) == ("ch343", 115200)
    cdc = load_profile("esp32s3-balance-cdc")
    assert cdc.serial.kind == "usb_cdc" and cdc.safety.arm_hold_ms == 500  # inherited
    assert load_profile("legacy-rc-only").jetson.arm_allowed is False


def test_spec_section_9_defaults() -> None:
    p = load_profile()
    assert p.jetson.heartbeat_timeout_ms == 500 and p.jetson.drive_timeout_ms == 200
    assert p.jetson.timeout_action == "zero_drive"
    assert p.rc.ch5_off_action == "kill" and p.rc.failsafe_action == "disarm"
    assert p.estop.disarms is True
    assert (p.safety.arm_tilt_deg, p.safety.tilt_fault_deg, p.safety.arm_hold_ms) == (10.0, 35.0, 500)
    assert (p.firmware.control_hz, p.firmware.motor_hz, p.telemetry.hz) == (1000, 50, 50)
    assert p.serial.max_line == 64 and p.jetson.drive_max == 1000 and p.motor.max == 1000


def write(tmp_path: Path, text: str, name: str = "p.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_extends_by_name_and_by_relative_path(tmp_path: Path) -> None:
    base = write(tmp_path, 'extends = "esp32s3-balance"\n[safety]\narm_hold_ms = 250\n', "base.toml")
    child = write(tmp_path, 'extends = "base.toml"\nname = "child"\n[jetson]\ntimeout_action = "cut"\n')
    p = load_profile(str(child))
    assert p.name == "child" and p.safety.arm_hold_ms == 250 and p.jetson.timeout_action == "cut"
    assert p.serial.baud == 115200
    assert load_profile(str(base)).safety.arm_hold_ms == 250


@pytest.mark.parametrize(
    ("text", "key", "fragment"),
    [
        ("[serial]\nbaud = 12\n", "serial.baud", "allowed 300 to 4000000"),
        ('[serial]\nbaud = "fast"\n', "serial.baud", "expected integer"),
        ('[serial]\nkind = "usb"\n', "serial.kind", "allowed values are ch343, usb_cdc"),
        ('[jetson]\ntimeout_action = "explode"\n', "jetson.timeout_action", "zero_drive, cut, disarm"),
        ("[safety]\narm_hold_ms = 1.5\n", "safety.arm_hold_ms", "integer"),
        ("[safety]\narm_tilt_deg = -1\n", "safety.arm_tilt_deg", "allowed 0.0 to 90.0"),
        ("[estop]\ndisarms = 1\n", "estop.disarms", "true or false"),
        ("[safety]\nbogus = 1\n", "safety.bogus", "allowed in [safety]"),
        ("[nonsense]\nx = 1\n", "nonsense", "allowed at top level"),
        ("version = 7\n", "version", "version 1"),
        ("[safety]\narm_tilt_deg = 40\n", "safety.arm_tilt_deg", "must not exceed"),
        ("[firmware]\nmotor_hz = 70\n", "firmware.motor_hz", "must divide"),
        ("serial = 3\n", "serial", "must be a table"),
    ],
)
def test_bad_values_name_key_value_and_range(tmp_path: Path, text: str, key: str, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    assert info.value.key == key
    assert fragment in str(info.value)


def test_broken_toml_and_missing_and_cycles(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="not valid TOML"):
        load_profile(str(write(tmp_path, "[serial\n")))
    with pytest.raises(ProfileError, match="not found"):
        load_profile("no-such-profile")
    write(tmp_path, 'extends = "b.toml"\n', "a.toml")
    write(tmp_path, 'extends = "a.toml"\n', "b.toml")
    with pytest.raises(ProfileError, match="extends itself"):
        load_profile(str(tmp_path / "a.toml"))


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "esp32emu", *args], capture_output=True, text=True, timeout=60)


def test_cli_profiles_and_show(tmp_path: Path) -> None:
    out = _cli("profiles")
    assert out.returncode == 0
    assert "esp32s3-balance-cdc" in out.stdout and "legacy-rc-only" in out.stdout
    shown = _cli("profile", "show", "legacy-rc-only")
    assert shown.returncode == 0
    import json

    data = json.loads(shown.stdout)
    assert data["jetson"]["arm_allowed"] is False and data["serial"]["baud"] == 115200


def test_cli_bad_profile_exits_2_naming_the_key(tmp_path: Path) -> None:
    bad = write(tmp_path, "[rc]\nfailsafe_ms = 0\n")
    out = _cli("--pty", "--profile", str(bad), "--control", str(tmp_path / "c.sock"))
    assert out.returncode == 2
    assert "rc.failsafe_ms" in out.stderr and "allowed 1 to 60000" in out.stderr
    assert out.stdout == ""
    out = _cli("profile", "show", str(bad))
    assert out.returncode == 2 and "rc.failsafe_ms" in out.stderr


def test_cli_bad_flag_prints_usage() -> None:
    out = _cli("--ptty")
    assert out.returncode == 2 and "usage: esp32emu" in out.stderr


# ------------------------------------------------------------------ free text: one line of printable ASCII
def _free_text_keys() -> list[str]:
    """Every string field of a section that is not a choice, plus the top-level name and description."""
    import dataclasses

    from esp32emu.config import SECTIONS

    keys = ["name", "description"]
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            if f.type in ("str", str) and "choices" not in f.metadata:
                keys.append(f"{section}.{f.name}")
    return keys


def _profile_text(key: str, value: str) -> str:
    import json

    section, _, field = key.rpartition(".")
    line = f"{field} = {json.dumps(value)}\n"  # a JSON string is a TOML basic string
    return f"[{section}]\n{line}" if section else line


def test_every_free_text_field_is_bounded() -> None:
    import dataclasses

    from esp32emu.config import SECTIONS

    keys = _free_text_keys()
    for key in ("firmware.version", "boot.idf_version", "boot.compile_time", "boot.chip_revision", "name"):
        assert key in keys
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            if f"{section}.{f.name}" in keys:
                assert f.metadata.get("max_chars"), f"{section}.{f.name} has no max_chars"


@pytest.mark.parametrize("key", _free_text_keys())
@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ('x\r\n{"ev":"armed"}', "one line (no \\n or \\r)"),
        ("x\ny", "one line (no \\n or \\r)"),
        ("x\ry", "one line (no \\n or \\r)"),
        ("a\tb", "printable ASCII"),
        ("a\x1b[2Jb", "printable ASCII"),
        ("v5.1.2\u00e9", "printable ASCII"),
        ("x" * 100_000, "text of 100000 characters, allowed at most"),
    ],
)
def test_free_text_is_one_line_of_printable_ascii(tmp_path: Path, key: str, value: str, fragment: str) -> None:
    path = write(tmp_path, _profile_text(key, value))
    with pytest.raises(ProfileError) as info:
        load_profile(str(path))
    assert info.value.key == key
    message = str(info.value)
    assert message.startswith(key) and fragment in message
    assert len(message) < 400  # a huge value is not echoed back


def test_free_text_within_the_rules_reaches_the_banner(tmp_path: Path) -> None:
    from esp32emu import Emulator, VirtualClock

    text = '[firmware]\nversion = "fw 2.0 (a+b) ~ok"\n[boot]\ncompile_time = "' + "9" * 64 + '"\n'
    profile = load_profile(str(write(tmp_path, 'name = "mine"\n' + text)))
    assert profile.firmware.version == "fw 2.0 (a+b) ~ok"
    emu = Emulator(profile, clock=VirtualClock(), seed=1)
    emu.run_for(0.3)
    emu.set_fault("brownout")
    emu.run_for(0.5)
    wire = emu.wire_bytes()
    assert wire.count(b"compile time " + b"9" * 64 + b"\r\n") == 2  # the first boot and the brownout's
    assert b"fw 2.0 (a+b) ~ok" in wire  # the boot event


def test_a_name_taken_from_the_file_name_follows_the_same_rule(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="taken from the file name") as info:
        load_profile(str(write(tmp_path, "", "caf\u00e9.toml")))
    assert info.value.key == "name"
    assert load_profile(str(write(tmp_path, 'name = "cafe"\n', "caf\u00e9.toml"))).name == "cafe"


def test_a_directory_is_named_as_a_directory(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match="is a directory, not a profile file") as info:
        load_profile(str(tmp_path))
    assert info.value.key == "profile"
    with pytest.raises(ProfileError, match="not found"):
        load_profile(str(tmp_path / "missing.toml"))


def test_cli_refuses_a_profile_that_forges_lines_and_names_a_directory(tmp_path: Path) -> None:
    forged = write(tmp_path, '[firmware]\nversion = "x\\r\\n{\\"ev\\":\\"armed\\"}"\n', "b2.toml")
    out = _cli("--pty", "--profile", str(forged), "--control", str(tmp_path / "c.sock"))
    assert out.returncode == 2 and out.stdout == ""
    assert "firmware.version" in out.stderr and "one line (no \\n or \\r)" in out.stderr
    out = _cli("--pty", "--profile", str(tmp_path), "--control", str(tmp_path / "c.sock"))
    assert out.returncode == 2 and "is a directory, not a profile file" in out.stderr
