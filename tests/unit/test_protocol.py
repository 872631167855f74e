"""The SPEC §3 line decoder: grammar, limits, and a fuzz run of random bytes."""

from __future__ import annotations

import random

import pytest

from esp32emu.firmware.protocol import ERR_REASONS, Command, CommandKind, DecodeError, LineDecoder


def decode(data: bytes, **kw: int) -> list[Command | DecodeError]:
    return LineDecoder(**kw).feed(data)


@pytest.mark.parametrize(
    ("line", "kind"),
    [(b"A", CommandKind.ARM), (b"D", CommandKind.DISARM), (b"E", CommandKind.ESTOP),
     (b"Z", CommandKind.CLEAR_ESTOP), (b"H", CommandKind.HEARTBEAT)],
)  # fmt: skip
def test_single_letter_commands(line: bytes, kind: CommandKind) -> None:
    assert decode(line + b"\n") == [Command(kind)]
    assert decode(line + b"\r\n") == [Command(kind)]


@pytest.mark.parametrize(
    ("line", "speed", "steer"),
    [(b"C200,0", 200, 0), (b"C-500,+30", -500, 30), (b"C+0,-0", 0, 0), (b"C0001,0002", 1, 2),
     (b"C5000,-5000", 1000, -1000), (b"C" + b"9" * 40 + b",1", 1000, 1)],
)  # fmt: skip
def test_drive_grammar_and_clamp(line: bytes, speed: int, steer: int) -> None:
    assert decode(line + b"\n") == [Command(CommandKind.DRIVE, speed, steer)]


@pytest.mark.parametrize(
    ("line", "why"),
    [(b"C", "bad_args"), (b"C200", "bad_args"), (b"C200,", "bad_args"), (b"C 200,0", "bad_args"),
     (b"C200,0 ", "bad_args"), (b"C1.5,0", "bad_args"), (b"C200,0,1", "bad_args"), (b"C--1,0", "bad_args"),
     (b"AA", "bad_args"), (b"A ", "bad_args"), (b"H1", "bad_args"), (b"a", "unknown_cmd"),
     (b"X", "unknown_cmd"), (b" A", "unknown_cmd"), (b"{}", "unknown_cmd"), (b"A\x00", "non_ascii"),
     (b"\xffA", "non_ascii"), (b"\tH", "non_ascii"), (b"C\xb2,0", "non_ascii")],
)  # fmt: skip
def test_invalid_lines(line: bytes, why: str) -> None:
    out = decode(line + b"\n")
    assert len(out) == 1 and isinstance(out[0], DecodeError) and out[0].why == why


def test_blank_lines_ignored() -> None:
    assert decode(b"\n\r\n\n") == []


@pytest.mark.parametrize("eol", [b"\n", b"\r", b"\r\n"])
def test_every_line_ending_ends_one_line(eol: bytes) -> None:
    """picocom, screen and minicom send CR on Enter; C programs LF; some CR LF."""
    assert decode(b"H" + eol + b"A" + eol + b"C10,-2" + eol) == [
        Command(CommandKind.HEARTBEAT), Command(CommandKind.ARM), Command(CommandKind.DRIVE, 10, -2)
    ]  # fmt: skip


def test_cr_completes_the_line_at_once_and_a_following_lf_is_not_another_line() -> None:
    dec = LineDecoder()
    assert dec.feed(b"H\r") == [Command(CommandKind.HEARTBEAT)]  # Enter in picocom: no wait
    assert dec.feed(b"\nX\r") == [DecodeError("unknown_cmd", b"X")]  # the LF of CR LF is not a line
    assert dec.feed(b"\r\n") == []  # a bare CR LF is one blank line, ignored
    assert decode(b"A\rB\n") == [Command(CommandKind.ARM), DecodeError("unknown_cmd", b"B")]


def test_too_long_line_ends_at_a_cr_too() -> None:
    assert decode(b"A" * 70 + b"\rE\r") == [DecodeError("too_long", b"A" * 64), Command(CommandKind.ESTOP)]


def test_line_limit_is_64_bytes_by_default() -> None:
    ok = b"C" + b"0" * 61 + b",0"  # 64 bytes
    assert len(ok) == 64
    assert decode(ok + b"\r\n") == [Command(CommandKind.DRIVE, 0, 0)]
    out = decode(ok + b"0\nH\n")
    assert out == [DecodeError("too_long", out[0].line), Command(CommandKind.HEARTBEAT)]  # type: ignore[union-attr]


def test_too_long_line_discarded_up_to_newline_across_chunks() -> None:
    dec = LineDecoder()
    out = dec.feed(b"A" * 50)
    out += dec.feed(b"A" * 50)  # over the limit here: one error
    out += dec.feed(b"A" * 500)  # still the same line: nothing more
    out += dec.feed(b"\nE\n")
    assert [o.why if isinstance(o, DecodeError) else o.kind for o in out] == ["too_long", CommandKind.ESTOP]


def test_chunking_does_not_matter() -> None:
    data = b"H\r\nC100,-20\nA\nX\n\nC5\n"
    whole = decode(data)
    dec = LineDecoder()
    bytewise = [item for i in range(len(data)) for item in dec.feed(data[i : i + 1])]
    assert bytewise == whole
    assert len(whole) == 5


def test_fuzz_random_bytes_never_raise_and_one_error_per_invalid_line() -> None:
    """10^5 random lines: each is exactly one command or one error, never an exception."""
    rng = random.Random(20261213)
    dec = LineDecoder()
    alphabet = b"ACDEHZ0123456789,+-\r \x00\xff\x7f\x1bxyz"
    lines = 0
    for _ in range(100_000):
        n = rng.randrange(0, 90)
        body = bytes(rng.choice(alphabet) for _ in range(n)) if rng.random() < 0.5 else rng.randbytes(n)
        body = body.replace(b"\n", b"")
        out = dec.feed(body + b"\n")
        lines += 1
        pieces = [p for p in body.split(b"\r") if p]  # a CR ends a line too
        assert len(out) == len(pieces), (body, out)
        for piece, item in zip(pieces, out, strict=True):
            if isinstance(item, DecodeError):
                assert item.why in ERR_REASONS
            else:
                assert len(piece) <= 64
                assert piece in (b"A", b"D", b"E", b"Z", b"H") or piece.startswith(b"C")
    assert lines == 100_000
