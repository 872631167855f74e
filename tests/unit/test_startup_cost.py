"""The cheaper ways ``esp32emu --pty`` starts give exactly what the ordinary ways give.

The daemon prints its port after importing only what serving needs (what it leaves out is
checked in ``test_startup_imports.py``). What stands in for the rest: shared dataclass methods,
the shipped profiles parsed ahead of time, argparse's width without shutil, ``--version``'s text
found only when asked for.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

import pytest

from esp32emu import _shipped_profiles, cli, config, profile_memo
from esp32emu.profile import PROFILE_DIR, available_profiles, load_profile


def test_the_parsed_shipped_profiles_are_current() -> None:
    """Fails after a shipped profile is edited until ``python -m esp32emu.profile_memo`` is run."""
    assert profile_memo.stale() == []
    assert profile_memo.main(["--check"]) == 0
    for path in PROFILE_DIR.glob("*.toml"):
        assert _shipped_profiles.parsed(path.read_bytes()) is not None, path.name


def test_every_shipped_profile_loads_the_same_without_the_memo(monkeypatch: pytest.MonkeyPatch) -> None:
    remembered = {name: load_profile(name) for name in available_profiles()}
    monkeypatch.setattr(_shipped_profiles, "parsed", lambda content: None)
    for name, prof in remembered.items():
        parsed = load_profile(name)
        assert repr(parsed) == repr(prof)
        assert parsed == prof


def test_the_memo_hands_out_a_fresh_document_each_time() -> None:
    data = (PROFILE_DIR / "esp32s3-balance.toml").read_bytes()
    first = _shipped_profiles.parsed(data)
    assert first is not None
    first["robot"]["body_mass_kg"] = 1.0
    first.clear()
    second = _shipped_profiles.parsed(data)
    assert second is not None and second["robot"]["body_mass_kg"] == load_profile().robot.body_mass_kg


def test_a_shipped_file_edited_by_one_byte_is_parsed_again(tmp_path: Path) -> None:
    text = (PROFILE_DIR / "esp32s3-balance.toml").read_text()
    assert "body_mass_kg = 8.0" in text
    edited = tmp_path / "mine.toml"
    edited.write_text(text.replace("body_mass_kg = 8.0", "body_mass_kg = 9.0"))
    assert _shipped_profiles.parsed(edited.read_bytes()) is None
    assert load_profile(str(edited)).robot.body_mass_kg == 9.0
    broken = tmp_path / "broken.toml"
    broken.write_text(text + "\n[robot\n")
    with pytest.raises(Exception, match="not valid TOML"):
        load_profile(str(broken))


def test_a_copy_of_a_shipped_file_loads_as_the_original(tmp_path: Path) -> None:
    copy = tmp_path / "copy.toml"
    copy.write_bytes((PROFILE_DIR / "esp32s3-balance.toml").read_bytes())
    assert load_profile(str(copy)).replace(source="x") == load_profile().replace(source="x")


# ---------------------------------------------------------------- shared dataclass methods
def _ordinary_twin(cls: type) -> type:
    """The same fields in a dataclass whose methods ``@dataclass`` generated."""
    specs = [(f.name, f.type, dataclasses.field(default=f.default)) for f in dataclasses.fields(cls)]
    return dataclasses.make_dataclass(cls.__name__, specs, frozen=True, slots=True)


@pytest.mark.parametrize("cls", list(config.SECTIONS.values()), ids=list(config.SECTIONS))
def test_a_section_compares_prints_and_hashes_as_a_generated_dataclass(cls: type) -> None:
    twin = _ordinary_twin(cls)
    first = dataclasses.fields(cls)[0].name
    a, b = cls(), twin()
    assert repr(a) == repr(b)
    assert hash(a) == hash(b)
    assert a == cls()
    assert (a != cls()) is False
    other_value = dataclasses.replace(a, **{first: _another(getattr(a, first))})
    assert (a == other_value) == (b == dataclasses.replace(b, **{first: _another(getattr(b, first))}))
    assert a.__eq__(b) is NotImplemented and a != b  # another class is never equal
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(a, first, getattr(a, first))
    assert not hasattr(a, "__dict__")


def _another(value: object) -> object:
    if isinstance(value, bool):
        return not value
    if isinstance(value, (int, float)):
        return value + 1
    return f"{value}x"


def test_shared_methods_honour_the_field_options() -> None:
    @dataclasses.dataclass(frozen=True, slots=True, repr=False, eq=False)
    class Shared(config.FieldwiseMethods):
        a: int = 1
        hidden: int = dataclasses.field(default=2, repr=False)
        ignored: int = dataclasses.field(default=3, compare=False)
        hashed_only: int = dataclasses.field(default=4, compare=False, hash=True)

    @dataclasses.dataclass(frozen=True, slots=True)
    class Shared_(config.FieldwiseMethods):  # generated methods (a subclass may still ask for them)
        a: int = 1
        hidden: int = dataclasses.field(default=2, repr=False)
        ignored: int = dataclasses.field(default=3, compare=False)
        hashed_only: int = dataclasses.field(default=4, compare=False, hash=True)

    assert repr(Shared()).replace("Shared", "S") == repr(Shared_()).replace("Shared_", "S")
    assert hash(Shared(ignored=9)) == hash(Shared_(ignored=9)) != hash(Shared(hashed_only=9))
    assert Shared(ignored=9) == Shared() and Shared(hidden=9) != Shared()


def test_a_profile_keeps_its_generated_behaviour() -> None:
    prof = load_profile()
    assert repr(prof).startswith("Profile(name='esp32s3-balance', description=")
    assert prof == load_profile() and prof != prof.replace(extra={"x": 1})
    with pytest.raises(TypeError, match="unhashable type: 'dict'"):
        hash(prof)  # its extra field is a dict, as with the generated __hash__


# ---------------------------------------------------------------- the daemon's help width
@pytest.mark.parametrize("columns", [None, "50", "200", "0", "wide"])
def test_the_daemon_help_is_as_wide_as_argparse_would_make_it(
    monkeypatch: pytest.MonkeyPatch, columns: str | None
) -> None:
    if columns is None:
        monkeypatch.delenv("COLUMNS", raising=False)
    else:
        monkeypatch.setenv("COLUMNS", columns)
    assert cli._terminal_columns() == shutil.get_terminal_size().columns
    ours = cli._daemon_parser()
    plain = cli._daemon_parser()
    plain.formatter_class = argparse.RawDescriptionHelpFormatter
    assert ours.format_help() == plain.format_help()


# ---------------------------------------------------------------- the daemon's --version
def _printed_version(parser: argparse.ArgumentParser, capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as stop:
        parser.parse_args(["--version"])
    assert stop.value.code == 0
    return capsys.readouterr().out


@pytest.mark.parametrize("columns", ["30", "200"])
def test_the_daemon_version_is_what_argparse_prints(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], columns: str
) -> None:
    monkeypatch.setenv("COLUMNS", columns)
    # The compiled build's text is longer than 30 columns; the pure one's is not. The daemon's
    # help keeps its own line breaks (a raw description), and so does its version line.
    text = f"{cli._version()} and some words to pass thirty columns"
    monkeypatch.setattr(cli, "_version", lambda: text)
    plain = argparse.ArgumentParser(prog="esp32emu", formatter_class=argparse.RawDescriptionHelpFormatter)
    plain.add_argument("--version", action="version", version=f"esp32emu {text}")
    ours = _printed_version(cli._daemon_parser(), capsys)
    assert ours == _printed_version(plain, capsys) == f"esp32emu {text}\n"
    assert ours.startswith("esp32emu 0.1.0 (")


def test_the_daemon_names_its_build_only_when_asked_for_its_version(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    asked: list[bool] = []
    monkeypatch.setattr(cli, "_version", lambda: asked.append(True) or "9.9 (a build)")
    parser = cli._daemon_parser()
    assert parser.parse_args(["--pty", "--seed", "3"]).seed == 3
    assert "--version" in parser.format_help()
    assert asked == []
    assert _printed_version(parser, capsys) == "esp32emu 9.9 (a build)\n"
    assert asked == [True]
