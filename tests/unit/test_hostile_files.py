"""Bad profile and scenario files: exit 2 with a message naming the file, the key and the problem.

Each of these once ended in a traceback (UnicodeDecodeError, RecursionError) or, for a template
width, in a daemon that hung formatting a 100-megabyte telemetry line.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from esp32emu.cli import main
from esp32emu.errors import ProfileError
from esp32emu.firmware.dialect import validate_dialect_table
from esp32emu.profile import load_profile


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return rc, err


def _deep_profile(tmp_path: Path) -> Path:
    p = tmp_path / "deep.toml"
    p.write_text("[serial]\nbaud = " + "[" * 5000 + "]" * 5000 + "\n")
    return p


def test_a_profile_with_a_non_utf8_byte_is_exit_2_naming_file_line_and_byte(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "ff.toml"
    p.write_bytes(b'[serial]\nbaud = 115200\ndescription = "x\xff"\n')
    rc, err = _run(capsys, "profile", "show", str(p))
    assert rc == 2
    assert f"{p}:3:" in err and "0xff" in err and "UTF-8" in err


def test_a_deeply_nested_profile_is_exit_2_at_show_and_at_daemon_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _deep_profile(tmp_path)
    rc, err = _run(capsys, "profile", "show", str(p))
    assert rc == 2 and f"{p}:2:" in err and "key baud" in err and "nested" in err
    rc, err = _run(capsys, "--pty", "--control", str(tmp_path / "c.sock"), "--profile", str(p))
    assert rc == 2 and "nested" in err
    assert not (tmp_path / "c.sock").exists()


def test_deep_dotted_keys_are_refused_naming_the_key(tmp_path: Path) -> None:
    p = tmp_path / "dotted.toml"
    p.write_text("[serial]\n" + "a." * 40 + "b = 1\n")
    with pytest.raises(ProfileError, match=r"dotted.toml:2: key a\.a\.a.*more than 32 dotted parts"):
        load_profile(str(p))


def test_a_1200_file_extends_chain_is_refused_naming_the_key(tmp_path: Path) -> None:
    (tmp_path / "p0.toml").write_text('extends = "esp32s3-balance"\n')
    for i in range(1, 1200):
        (tmp_path / f"p{i}.toml").write_text(f'extends = "p{i - 1}.toml"\n')
    with pytest.raises(ProfileError, match=r"p1199\.toml.*key 'extends': chain of more than 32") as info:
        load_profile(str(tmp_path / "p1199.toml"))
    assert info.value.key == "extends"


def test_a_chain_within_the_bound_still_merges_in_order(tmp_path: Path) -> None:
    (tmp_path / "p0.toml").write_text('extends = "esp32s3-balance"\n[serial]\nbaud = 9600\n')
    for i in range(1, 20):
        (tmp_path / f"p{i}.toml").write_text(f'extends = "p{i - 1}.toml"\n[telemetry]\nhz = {i * 0 + 25}\n')
    (tmp_path / "top.toml").write_text('extends = "p19.toml"\nname = "top"\n[serial]\nbaud = 57600\n')
    prof = load_profile(str(tmp_path / "top.toml"))
    assert (prof.name, prof.serial.baud, prof.telemetry.hz) == ("top", 57600, 25)


@pytest.mark.parametrize(
    ("template", "problem"),
    [("{t:>100000000}", "width 100000000: allowed 0 to 256"), ("{p:.500000000f}", "precision 500000000")],
)
def test_huge_template_widths_and_precisions_are_refused_at_validation(template: str, problem: str) -> None:
    with pytest.raises(ProfileError, match=problem) as info:
        validate_dialect_table({"telemetry": template})
    assert info.value.key == "dialect.telemetry"


def test_a_huge_width_in_a_profile_file_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "wide.toml"
    p.write_text(
        'extends = "esp32s3-balance"\n[telemetry]\ndialect = "template"\n[dialect]\ntelemetry = "{t:>100000000}"\n'
    )
    rc, err = _run(capsys, "profile", "show", str(p))
    assert rc == 2 and "dialect.telemetry" in err and "width" in err


def test_reasonable_specs_still_pass() -> None:
    table = validate_dialect_table({"telemetry": "{t:>10},{p:=+020.5e},{bat:.2f},{st:x<20}"})
    assert table["telemetry"]


def test_a_scenario_with_a_non_utf8_byte_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "ff.toml"
    p.write_bytes(b'[scenario]\nname = "x\xff"\n[[step]]\nwait = 10\n')
    rc, err = _run(capsys, "scenario", "--virtual", str(p))
    assert rc == 2 and f"{p}:2:" in err and "0xff" in err


def test_a_deeply_nested_scenario_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "deep.toml"
    p.write_text("[scenario]\nname = " + "{a=" * 5000 + "1" + "}" * 5000 + "\n")
    rc, err = _run(capsys, "scenario", "--virtual", str(p))
    assert rc == 2 and f"{p}:2:" in err and "key name" in err and "nested" in err


# An integer longer than Python's int-to-text limit (4300 digits) once raised ValueError from
# inside the parser, and a hex one that parsed could not be printed in the range message.
_HUGE_INTEGERS = {"decimal": "1" * 5000, "hex": "0x" + "f" * 4000, "just past int64": str(2**63)}


def _profile_with(tmp_path: Path, value: str) -> Path:
    p = tmp_path / "huge.toml"
    p.write_text(f'extends = "esp32s3-balance"\n[serial]\nbaud = {value}\n')
    return p


@pytest.mark.parametrize("value", _HUGE_INTEGERS.values(), ids=_HUGE_INTEGERS.keys())
def test_a_profile_integer_beyond_64_bits_is_exit_2_naming_file_line_and_key(
    value: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = _profile_with(tmp_path, value)
    rc, err = _run(capsys, "profile", "show", str(p))
    assert rc == 2, err
    assert f"{p}:3:" in err and "serial.baud" in err and "64-bit" in err
    assert len(err) < 400  # the number itself is not echoed back
    rc, err = _run(capsys, "--pty", "--control", str(tmp_path / "c.sock"), "--profile", str(p))
    assert rc == 2 and "64-bit" in err
    assert not (tmp_path / "c.sock").exists()


def test_a_scenario_integer_beyond_64_bits_is_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    p = tmp_path / "huge.toml"
    p.write_text(f'[scenario]\nname = "x"\nseed = {"9" * 5000}\n[[step]]\nwait = 10\n')
    rc, err = _run(capsys, "scenario", "--virtual", str(p))
    assert rc == 2, err
    assert f"{p}:3:" in err and "seed" in err and "64-bit" in err and len(err) < 400


def test_a_huge_integer_inside_an_inline_table_of_a_step_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "huge.toml"
    p.write_text(f'[scenario]\nname = "x"\n[[step]]\nrc = {{ up = true, ch5 = 0x{"f" * 4000} }}\n')
    rc, err = _run(capsys, "scenario", "--virtual", str(p))
    assert rc == 2, err
    assert "step" in err and "ch5" in err and "64-bit" in err and len(err) < 400


def test_a_scenario_naming_a_profile_file_with_a_huge_integer_is_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    prof = _profile_with(tmp_path, "1" * 5000)
    p = tmp_path / "sc.toml"
    p.write_text(f'[scenario]\nname = "x"\nprofile = "{prof}"\n[[step]]\nwait = 10\n')
    rc, err = _run(capsys, "scenario", "--virtual", str(p))
    assert rc == 2, err
    assert "serial.baud" in err and "64-bit" in err
    rc, err = _run(capsys, "scenario", "--virtual", str(p), "--matrix", f"profile=esp32s3-balance,{prof}")
    assert rc == 2 and "64-bit" in err


def test_the_largest_64_bit_integer_still_reaches_the_range_check(tmp_path: Path) -> None:
    p = _profile_with(tmp_path, str(2**63 - 1))
    with pytest.raises(ProfileError, match=r"serial.baud = 9223372036854775807: out of range, allowed 300"):
        load_profile(str(p))
