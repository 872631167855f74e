"""Template dialects: validated at load, formatted as data (never code), command aliases."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from esp32emu import Emulator, VirtualClock, load_profile
from esp32emu.errors import ProfileError
from esp32emu.firmware.dialect import (
    EVENT_FIELDS,
    AliasDecoder,
    JsonDialect,
    TemplateDialect,
    make_dialect,
    validate_dialect_table,
)
from esp32emu.firmware.protocol import Command, CommandKind, DecodeError, LineDecoder

TELEMETRY = {
    "t": 1, "st": "ARMED", "es": 0, "kill": 0, "p": 0.5, "r": None, "gz": 0.0, "v": 0.0, "ml": 3,
    "mr": 4, "spd": 0, "str": 0, "mode": "AUTO", "rc": "NONE", "jet": 1, "cal": 1, "bat": 24.0,
}  # fmt: skip


def write_profile(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "p.toml"
    path.write_text('name = "p"\nversion = 1\nextends = "esp32s3-balance"\n' + body)
    return path


# ====================================================================== validation
@pytest.mark.parametrize(
    ("table", "names"),
    [
        ({"telemetry": "T,{pitch}"}, ["dialect.telemetry", "pitch"]),
        ({"events": {"armd": "A"}}, ["dialect.events.armd", "armd"]),
        ({"events": {"armed": "A,{why}"}}, ["dialect.events.armed", "why"]),
        ({"telemetry": "{t.__class__}"}, ["dialect.telemetry", "t.__class__"]),
        ({"telemetry": "{t[0]}"}, ["dialect.telemetry", "t[0]"]),
        ({"telemetry": "{0}"}, ["dialect.telemetry"]),
        ({"telemetry": "{}"}, ["dialect.telemetry"]),
        ({"telemetry": "{p:{t}}"}, ["dialect.telemetry", "nested"]),
        ({"telemetry": "{st:.2f}"}, ["dialect.telemetry", "format spec"]),
        ({"telemetry": "{t!x}"}, ["dialect.telemetry"]),
        ({"telemetry": "T\n{t}"}, ["dialect.telemetry", "one line"]),
        ({"telemetry": "{t"}, ["dialect.telemetry"]),
        ({"eol": "\r"}, ["dialect.eol"]),
        ({"unlisted": "keep"}, ["dialect.unlisted"]),
        ({"colour": "red"}, ["dialect.colour"]),
        ({"commands": {"ARM": "X"}}, ["dialect.commands.ARM"]),
        ({"commands": {"AR M": "A"}}, ["dialect.commands.AR M"]),
    ],
)
def test_bad_tables_are_refused_naming_the_key_and_the_culprit(table: dict[str, Any], names: list[str]) -> None:
    with pytest.raises(ProfileError) as info:
        validate_dialect_table(table)
    for name in names:
        assert name in str(info.value)
    assert info.value.key.startswith("dialect")


def test_an_unknown_field_in_a_profile_file_fails_the_load(tmp_path: Path) -> None:
    path = write_profile(tmp_path, '[telemetry]\ndialect = "template"\n[dialect]\ntelemetry = "T,{t},{speed}"\n')
    with pytest.raises(ProfileError, match=r"unknown field \{speed\}"):
        load_profile(str(path))


def test_template_and_table_go_together(tmp_path: Path) -> None:
    with pytest.raises(ProfileError, match=r"telemetry\.dialect"):
        load_profile(str(write_profile(tmp_path, '[telemetry]\ndialect = "template"\n')))
    with pytest.raises(ProfileError, match=r"telemetry\.dialect"):
        load_profile(str(write_profile(tmp_path, '[dialect]\ntelemetry = "T,{t}"\n')))


def test_the_shipped_csv_profile_loads_and_lists_every_event() -> None:
    p = load_profile("esp32s3-balance-csv")
    assert p.telemetry.dialect == "template"
    assert set(p.extra["dialect"]["events"]) == set(EVENT_FIELDS)
    assert p.to_dict()["dialect"]["commands"]["ARM"] == "A"  # plain data: `profile show` prints it


# ====================================================================== formatting
def test_templates_format_fields_with_specs_and_missing_readings_as_nan() -> None:
    d = TemplateDialect({"telemetry": "T,{t:05d},{st},{p:+.2f},{r:.1f},{bat:.1f}", "eol": "\r\n"})
    assert d.telemetry(TELEMETRY) == b"T,00001,ARMED,+0.50,nan,24.0\r\n"


def test_events_without_a_template_follow_the_unlisted_policy() -> None:
    drop = TemplateDialect({"events": {"armed": "ARMED {src}"}})
    assert drop.event({"ev": "armed", "src": "rc"}) == b"ARMED rc\n"
    assert drop.event({"ev": "ready"}) == b""
    keep = TemplateDialect({"unlisted": "json"})
    assert keep.event({"ev": "ready"}) == b'{"ev":"ready"}\n'
    assert keep.telemetry(TELEMETRY) == b""  # no telemetry template: no telemetry lines


def test_literal_braces_and_values_that_look_like_code_stay_text() -> None:
    d = TemplateDialect({"events": {"err": "{{err}} {why!r}"}})
    assert d.event({"ev": "err", "why": "{__import__('os')}"}) == b"{err} \"{__import__('os')}\"\n"


def test_a_value_of_an_unexpected_type_prints_plainly_instead_of_raising() -> None:
    d = TemplateDialect({"telemetry": "{p:.2f}"})
    assert d.telemetry({**TELEMETRY, "p": "weird"}) == b"weird\n"


def test_json_stays_the_default() -> None:
    d = make_dialect("json")
    assert isinstance(d, JsonDialect)
    assert type(d.decoder(max_line=64, drive_max=1000)) is LineDecoder


# ====================================================================== command aliases
def decode(dec: LineDecoder, *chunks: bytes) -> list[Command | DecodeError]:
    out: list[Command | DecodeError] = []
    for chunk in chunks:
        out += dec.feed(chunk)
    return out


def test_aliases_rewrite_whole_lines_and_keep_canonical_commands() -> None:
    dec = AliasDecoder({"ARM": "A", "HB": "H", "DRIVE": "C"})
    got = decode(dec, b"ARM\r\nHB\nA\nDRIVE 250,-40\nDRIVE,1,2\nDRIVE:3,4\nC5,6\nARMX\n")
    assert got[:3] == [Command(CommandKind.ARM), Command(CommandKind.HEARTBEAT), Command(CommandKind.ARM)]
    assert got[3:7] == [Command(CommandKind.DRIVE, s, t) for s, t in ((250, -40), (1, 2), (3, 4), (5, 6))]
    assert isinstance(got[7], DecodeError)  # "ARMX" is no alias: the SPEC decoder refuses it


def test_aliases_work_across_chunk_boundaries() -> None:
    dec = AliasDecoder({"DRIVE": "C"})
    assert decode(dec, b"DR", b"IVE 1", b"0,2", b"0\n") == [Command(CommandKind.DRIVE, 10, 20)]


def test_an_over_long_line_streams_through_and_is_refused_once() -> None:
    dec = AliasDecoder({"ARM": "A"}, max_line=16)
    got = decode(dec, b"A" * 40, b"B" * 40, b"\nARM\n")
    assert [type(g) for g in got] == [DecodeError, Command]
    assert isinstance(got[0], DecodeError) and got[0].why == "too_long"


def test_a_board_reset_forgets_a_partial_aliased_line() -> None:
    dec = AliasDecoder({"ARM": "A"})
    dec.feed(b"AR")
    dec.reset()
    assert dec.feed(b"M\n") == [DecodeError("unknown_cmd", b"M")]


# ====================================================================== the whole board
def test_a_csv_board_arms_from_aliases_and_prints_csv() -> None:
    p = load_profile("esp32s3-balance-csv")
    p = p.replace(support=dataclasses.replace(p.support, release_on_arm=False))
    emu = Emulator(p, clock=VirtualClock(), seed=3)
    emu.run_until(lambda e: e.board.calibrator.calibrated, 5.0)
    emu.feed(b"HB\nARM\n")
    emu.run_for(0.6)
    wire = emu.wire_bytes().decode()
    assert "EV,boot,esp32emu-balance" in wire
    assert "EV,ready\r\n" in wire and "EV,arming,jetson\r\n" in wire and "EV,armed,jetson\r\n" in wire
    last = [line for line in wire.split("\r\n") if line.startswith("T,")][-1].split(",")
    assert last[2] == "ARMED" and len(last) == 18 and not math.isnan(float(last[5]))
    assert "{" not in wire.split("ESP-ROM")[0]  # no JSON anywhere before the banner either


# ====================================================================== the JSON line
_JSON_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.text()
)


@settings(max_examples=300, derandomize=True)
@given(st.dictionaries(st.text(), _JSON_VALUES, max_size=20))
def test_a_json_line_is_exactly_what_json_dumps_prints(line: dict[str, Any]) -> None:
    """The encoder built once gives the bytes ``json.dumps`` gives (any keys, values, floats)."""
    want = (json.dumps(line, separators=(",", ":")) + "\n").encode("ascii")
    assert JsonDialect().telemetry(line) == want
    assert JsonDialect().event(line) == want


def test_without_the_c_encoder_a_json_line_is_the_same(monkeypatch: pytest.MonkeyPatch) -> None:
    from esp32emu.firmware import dialect

    assert dialect._C_ENCODE is not None  # CPython 3.10 to 3.13 have it
    want = JsonDialect().telemetry(TELEMETRY)
    monkeypatch.setattr(dialect, "_C_ENCODE", None)
    assert JsonDialect().telemetry(TELEMETRY) == want
    real = dialect.json.encoder.c_make_encoder
    monkeypatch.setattr(dialect.json.encoder, "c_make_encoder", None)
    assert dialect._c_encoder() is None

    def disagreeing(markers: Any, *args: Any) -> Any:  # json's own call passes markers={}
        return real(markers, *args) if markers is not None else (lambda obj, level: ["{}"])

    monkeypatch.setattr(dialect.json.encoder, "c_make_encoder", disagreeing)
    assert dialect._c_encoder() is None  # an encoder that disagrees with json is not used
