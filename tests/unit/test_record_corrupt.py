"""Damaged and cut-off recordings: one clear line and exit 2, or a warning and what was readable.

Every reader (``plot``, ``replay``) goes through :func:`esp32emu.record.read_recording`, so the
cases run through the real CLI entry; the fuzz tests mutate real small recordings and require
that reading either works or raises :class:`RecordError`, and that what reads is safe for the
consumers (plot's ``collect``, replay's ``load_session``).
"""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from esp32emu import Emulator, VirtualClock, record
from esp32emu.cli import main
from esp32emu.plot import collect
from esp32emu.record import Record, RecordError, open_recorder, read_recording, record_problem
from esp32emu.replay import ReplayError, load_session
from esp32emu.topics import MCAP_CHANNELS


def _make(path: Path, *, seconds: float = 1.2) -> Path:
    """A short real session: boot, arm, a drive command, a fault set and cleared."""
    emu = Emulator(clock=VirtualClock(), seed=7)
    with open_recorder(path, emu):
        emu.run_for(seconds / 2)
        emu.feed(b"H\nA\nC100,0\n")
        emu.set_fault("battery_sag", volts=2.0)
        emu.run_for(seconds / 2)
        emu.clear_fault("battery_sag")
    return path


@pytest.fixture(scope="module")
def recs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A JSONL and an MCAP recording; the MCAP flushed after every write, so it has many chunks
    (what a long real-time recording has, its writer flushing every FLUSH_INTERVAL_S)."""
    d = tmp_path_factory.mktemp("corrupt")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(record, "FLUSH_INTERVAL_S", 0.0)
        mcap = _make(d / "good.mcap")
    return {"jsonl": _make(d / "good.jsonl"), "mcap": mcap}


def _meta_line(good: Path) -> str:
    return good.read_text().splitlines()[0]


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str]:
    rc = main(list(argv))
    return rc, capsys.readouterr().err


def _one_error_line(err: str, command: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"esp32emu {command}: "), err
    assert "Traceback" not in err
    return lines[0]


# ---------------------------------------------------------------------- JSONL cases through the CLI
_BAD_SECOND_LINES = {
    "ts a string": ('{"ts":"x","stream":"telemetry","t":1,"data":{"t":1}}', "ts is 'x', not a finite number"),
    "telemetry data a number": ('{"ts":0,"stream":"telemetry","t":1,"data":5}', "telemetry data is 5, not an object"),
    "telemetry fields retyped": (
        '{"ts":0,"stream":"telemetry","t":1,"data":{"t":1,"st":"ARMED","p":"x"}}',
        "telemetry 'p' is 'x', not a finite number",
    ),
    "st a number": ('{"ts":0,"stream":"telemetry","t":1,"data":{"t":1,"st":5}}', "telemetry 'st' is 5, not a string"),
    "event data a string": ('{"ts":0,"stream":"event","t":1,"data":"x"}', "event data is 'x', not an object"),
    "NaN and Infinity": (
        '{"ts":NaN,"stream":"telemetry","t":Infinity,"data":{"t":1}}',
        "ts is nan, not a finite number",
    ),
    "t infinite": ('{"ts":1,"stream":"telemetry","t":Infinity,"data":{"t":1}}', "t is inf, not a finite number"),
    "unknown stream": ('{"ts":1,"stream":"bogus","t":1,"data":{}}', "unknown stream 'bogus'"),
    "motor frame without r": ('{"ts":1,"stream":"motor","t":1,"data":{"l":1}}', "motor 'r' is None"),
    "serial beyond latin-1": ('{"ts":1,"stream":"serial","t":1,"dir":"in","data":"\\u20ac"}', "serial data is"),
    "serial without dir": ('{"ts":1,"stream":"serial","t":1,"data":"H\\n"}', "serial dir is '', not 'in' or 'out'"),
    "control params not an object": (
        '{"ts":1,"stream":"control","t":1,"data":{"action":"fault","set":true,"params":5}}',
        "control params is 5, not an object",
    ),
    "not an object": ("[1, 2]", "a JSON list, not an object"),
    "a key missing": ('{"ts":1,"stream":"text","t":1}', "no 'data'"),
    "incomplete line in the middle": (
        '{"ts":1,"stream":"text","t":1,"da',
        "not JSON: Invalid control character at column 34",
    ),
    "not JSON": ("hello", "not JSON: Expecting value at column 1"),
}


@pytest.mark.parametrize("case", sorted(_BAD_SECOND_LINES))
@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_bad_record_is_one_line_naming_file_and_line_and_exit_2(
    case: str, command: str, recs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    line, why = _BAD_SECOND_LINES[case]
    path = tmp_path / "bad.jsonl"
    path.write_text(f"{_meta_line(recs['jsonl'])}\n{line}\n" + '{"ts":2,"stream":"text","t":2,"data":"ok"}\n')
    png = tmp_path / "o.png"
    rc, err = _run(capsys, command, str(path), *(["-o", str(png)] if command == "plot" else []))
    assert rc == 2
    msg = _one_error_line(err, command)
    assert msg.startswith(f"esp32emu {command}: {path}:2: not an esp32emu record ("), msg
    assert why in msg
    assert not png.exists()


@pytest.mark.parametrize(
    ("meta", "why"),
    [
        ("5", "meta data is 5, not an object"),
        (
            '{"format":"esp32emu-recording","version":99}',
            "format version 99, not 1: written by another esp32emu version?",
        ),
        ('{"version":"1"}', "format version '1'"),
        ('{"version":1,"seed":"x"}', "meta seed is 'x', not an integer"),
        ('{"version":1,"seed":true}', "meta seed is True, not an integer"),
        ('{"format":"something-else"}', "meta format is 'something-else'"),
    ],
)
@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_bad_meta_record_is_refused(
    meta: str, why: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "meta.jsonl"
    path.write_text(
        f'{{"ts":0,"stream":"meta","t":0,"data":{meta}}}\n'
        '{"ts":1,"stream":"telemetry","t":1,"data":{"t":1,"st":"CAL"}}\n'
    )
    rc, err = _run(capsys, command, str(path), *(["-o", str(tmp_path / "o.png")] if command == "plot" else []))
    assert rc == 2
    msg = _one_error_line(err, command)
    assert f"{path}:1: not an esp32emu record (" in msg and why in msg, msg


@pytest.mark.parametrize("command", ["plot", "replay"])
def test_bytes_that_are_not_utf8(command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bin.jsonl"
    path.write_bytes(b"\xff\xfe\n")
    rc, err = _run(capsys, command, str(path), *(["-o", str(tmp_path / "o.png")] if command == "plot" else []))
    assert rc == 2
    assert _one_error_line(err, command) == (
        f"esp32emu {command}: {path}:1: not an esp32emu record (byte 0xff at column 1 is not UTF-8 text)"
    )


def test_a_meta_without_version_is_read_as_version_1(tmp_path: Path) -> None:
    path = tmp_path / "old.jsonl"
    path.write_text('{"ts":0,"stream":"meta","t":0,"data":{}}\n{"ts":1,"stream":"text","t":1,"data":"hi"}\n')
    assert [r.stream for r in read_recording(path)] == ["meta", "text"]


def test_record_problem_accepts_what_the_recorder_writes(recs: dict[str, Path]) -> None:
    got = list(read_recording(recs["jsonl"]))
    assert len(got) > 100 and {r.stream for r in got} >= {"meta", "telemetry", "event", "motor", "control", "serial"}
    assert [record_problem(r) for r in got if record_problem(r) is not None] == []
    assert record_problem(Record(0, "telemetry", 1, {"t": True})) == "telemetry 't' is True, not an integer"
    assert record_problem(Record(0, "telemetry", 1, {"t": 1, "bat": 2**60})) is not None  # no recorder's number
    assert record_problem(Record(0, "telemetry", 1, {"st": "CAL"})) == "telemetry without its board time 't'"


# ---------------------------------------------------------------------- cut off: what a killed daemon leaves
@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_jsonl_cut_mid_line_reads_up_to_its_last_complete_record(
    command: str, recs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = recs["jsonl"].read_bytes()
    cut = data.rindex(b"\n", 0, len(data) * 2 // 3) + 25  # 25 bytes into a line
    path = tmp_path / "killed.jsonl"
    path.write_bytes(data[:cut])
    complete = data[:cut].count(b"\n")
    png = tmp_path / "o.png"
    rc, err = _run(capsys, command, str(path), *(["-o", str(png)] if command == "plot" else []))
    assert rc in ((0,) if command == "plot" else (0, 1)), err  # replay: agree or differ, never a bad file
    assert err.splitlines() == [
        f"esp32emu {command}: warning: {path}:{complete + 1}: the last line is incomplete (the recorder was stopped "
        f"mid-write, e.g. a killed daemon or a full disk); read the {complete} records before it"
    ]
    assert command != "plot" or png.stat().st_size > 1000
    warnings: list[str] = []
    assert list(read_recording(path, warn=warnings.append)) == list(read_recording(recs["jsonl"]))[:complete]
    assert len(warnings) == 1


def test_a_cut_inside_a_utf8_character_is_a_cut_too(tmp_path: Path) -> None:
    path = tmp_path / "cut.jsonl"
    path.write_bytes('{"ts":0,"stream":"meta","t":0,"data":{}}\n{"ts":1,"stream":"text","t":1,"data":"é'.encode()[:-1])
    warnings: list[str] = []
    assert [r.stream for r in read_recording(path, warn=warnings.append)] == ["meta"]
    assert "the last line is incomplete" in warnings[0]


def test_a_file_whose_only_line_is_cut_is_an_error(tmp_path: Path) -> None:
    path = tmp_path / "cut.jsonl"
    path.write_text('{"ts":0,"stream":"me')
    with pytest.raises(RecordError, match=r"cut\.jsonl:1: not an esp32emu record \(its only line is cut off"):
        list(read_recording(path))


def test_a_complete_last_line_without_newline_is_a_record(tmp_path: Path) -> None:
    path = tmp_path / "r.jsonl"
    path.write_text('{"ts":0,"stream":"meta","t":0,"data":{}}\n{"ts":1,"stream":"text","t":1,"data":"x"}')
    warnings: list[str] = []
    assert len(list(read_recording(path, warn=warnings.append))) == 2 and warnings == []


def test_plot_of_a_recording_without_telemetry_writes_nothing(
    recs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for name, text in (("empty.jsonl", ""), ("meta.jsonl", _meta_line(recs["jsonl"]) + "\n")):
        path, png = tmp_path / name, tmp_path / "o.png"
        path.write_text(text)
        rc, err = _run(capsys, "plot", str(path), "-o", str(png))
        assert rc == 2
        assert _one_error_line(err, "plot") == (
            f"esp32emu plot: {path}: no telemetry to plot (is it a recording of a board in the json dialect?)"
        )
        assert not png.exists()


# ---------------------------------------------------------------------- MCAP
@pytest.mark.parametrize(
    ("content", "why"),
    [
        (b"", "an empty file: the recorder wrote nothing"),
        (b"x\n", "not an MCAP file: no MCAP magic at the start"),
    ],
)
@pytest.mark.parametrize("command", ["plot", "replay"])
def test_an_mcap_that_is_no_mcap(
    content: bytes, why: str, command: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "x.mcap"
    path.write_bytes(content)
    rc, err = _run(capsys, command, str(path), *(["-o", str(tmp_path / "o.png")] if command == "plot" else []))
    assert rc == 2
    assert _one_error_line(err, command) == f"esp32emu {command}: {path}: not an esp32emu record ({why})"


@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_damaged_finished_mcap_is_an_error(
    command: str, recs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = bytearray(recs["mcap"].read_bytes())
    for i in range(len(data) // 3, len(data) // 3 + 64):  # inside the data section, not the footer
        data[i] ^= 0x5A
    path = tmp_path / "flipped.mcap"
    path.write_bytes(bytes(data))
    rc, err = _run(capsys, command, str(path), *(["-o", str(tmp_path / "o.png")] if command == "plot" else []))
    assert rc == 2
    msg = _one_error_line(err, command)
    assert msg.startswith(f"esp32emu {command}: {path}: not an esp32emu record (damaged MCAP after message "), msg


@pytest.mark.parametrize("command", ["plot", "replay"])
def test_a_cut_mcap_reads_up_to_its_last_complete_chunk(
    command: str, recs: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from mcap.reader import make_reader

    with recs["mcap"].open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    chunk = summary.chunk_indexes[len(summary.chunk_indexes) // 2]
    data = recs["mcap"].read_bytes()
    path = tmp_path / "killed.mcap"
    path.write_bytes(data[: chunk.chunk_start_offset + chunk.chunk_length // 2])  # mid-chunk, no summary
    png = tmp_path / "o.png"
    rc, err = _run(capsys, command, str(path), *(["-o", str(png)] if command == "plot" else []))
    assert rc in ((0,) if command == "plot" else (0, 1)), err
    (line,) = err.splitlines()
    assert line.startswith(f"esp32emu {command}: warning: {path}: the file stops early (its recorder did not finish")
    got = list(read_recording(path, warn=lambda _: None))
    full = list(read_recording(recs["mcap"]))
    assert 10 < len(got) < len(full) and got == full[: len(got)]
    assert got[-1].ts < full[-1].ts


def test_a_cleanly_closed_mcap_is_whole_and_indexed_though_flushed_in_chunks(recs: dict[str, Path]) -> None:
    from mcap.reader import make_reader

    with recs["mcap"].open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        assert len(summary.chunk_indexes) > 20  # one chunk per flush
        indexed = sum(1 for _ in reader.iter_messages())  # the seeking reader, through the chunk indexes
    assert indexed == summary.statistics.message_count
    warnings: list[str] = []
    got = list(read_recording(recs["mcap"], warn=warnings.append))
    assert warnings == [] and len(got) > 100
    assert [r for r in got if r.stream != "meta"] == [r for r in read_recording(recs["jsonl"]) if r.stream != "meta"]


def test_a_bad_mcap_message_names_its_topic(tmp_path: Path) -> None:
    path = _mcap_of(tmp_path / "m.mcap", [("/esp32emu/telemetry", b'{"ts":1,"t":"x"}')])
    with pytest.raises(RecordError, match=r"m\.mcap: message 1 on /esp32emu/telemetry: not an esp32emu record"):
        list(read_recording(path))


# ---------------------------------------------------------------------- fuzz
_json_scalar = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_json_value = st.recursive(
    _json_scalar,
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=4), inner, max_size=3),
    max_leaves=6,
)
_FIELDS = ("ts", "stream", "t", "data", "dir", "st", "p", "ev", "l", "r", "action", "params", "version", "seed")


@st.composite
def _mutation(draw: st.DrawFn) -> tuple[str, Any]:
    kind = draw(st.sampled_from(["flip", "truncate", "shuffle", "retype", "splice"]))
    if kind == "flip":
        return kind, draw(st.lists(st.tuples(st.floats(0, 1), st.integers(1, 255)), min_size=1, max_size=8))
    if kind in ("truncate", "splice"):
        return kind, draw(st.tuples(st.floats(0, 1), st.floats(0, 1)))
    if kind == "shuffle":
        return kind, draw(st.integers(0, 2**32))
    return kind, draw(
        st.lists(st.tuples(st.floats(0, 1), st.sampled_from(_FIELDS), _json_value), min_size=1, max_size=4)
    )


def _retype(obj: dict[str, Any], key: str, value: Any) -> None:
    """Set ``key`` on the record or, for a payload field, inside its data."""
    if key in ("ts", "stream", "t", "data", "dir") or not isinstance(obj.get("data"), dict):
        obj[key] = value
    else:
        obj["data"][key] = value


def _mutate_jsonl(data: bytes, mutation: tuple[str, Any]) -> bytes:
    kind, arg = mutation
    lines = data.split(b"\n")
    if kind == "shuffle":
        random.Random(arg).shuffle(lines)
        return b"\n".join(lines)
    if kind == "retype":
        for where, key, value in arg:
            i = min(int(where * (len(lines) - 1)), len(lines) - 2)
            obj = json.loads(lines[i])
            _retype(obj, key, value)
            lines[i] = json.dumps(obj).encode()
        return b"\n".join(lines)
    return _mutate_bytes(data, mutation)


def _mutate_bytes(data: bytes, mutation: tuple[str, Any]) -> bytes:
    kind, arg = mutation
    out = bytearray(data)
    if kind == "flip" or kind in ("retype", "shuffle"):  # (the last two: no lines in MCAP; flip instead)
        flips = arg if kind == "flip" else [(random.Random(str(arg)).random(), 0x40)]
        for where, xor in flips:
            out[min(int(where * len(out)), len(out) - 1)] ^= xor
        return bytes(out)
    a, b = sorted(int(x * len(out)) for x in arg)
    if kind == "truncate":
        return bytes(out[:a])
    return bytes(out[:a] + out[b:])  # splice: a stretch cut out of the middle


def _consumers_survive(path: Path) -> None:
    """Read ``path`` as plot and replay do: a clean result or RecordError, nothing else."""
    try:
        records = list(read_recording(path, warn=lambda _: None))
    except RecordError:
        return
    collect(records)
    with contextlib.suppress(ReplayError):  # no telemetry left to align on: replay's own clear error
        load_session(str(path), warn=lambda _: None)


@pytest.fixture(scope="module")
def originals(recs: dict[str, Path]) -> dict[str, bytes]:
    return {k: p.read_bytes() for k, p in recs.items()}


@pytest.fixture(scope="module")
def scratch() -> Iterator[Path]:
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


_FUZZ = settings(
    derandomize=True, max_examples=100, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_FUZZ
@given(mutation=_mutation())
def test_fuzz_a_mutated_jsonl_reads_or_is_a_record_error(
    mutation: tuple[str, Any], originals: dict[str, bytes], scratch: Path
) -> None:
    path = scratch / "fuzz.jsonl"
    path.write_bytes(_mutate_jsonl(originals["jsonl"], mutation))
    _consumers_survive(path)


@_FUZZ
@given(mutation=_mutation())
def test_fuzz_a_mutated_mcap_reads_or_is_a_record_error(
    mutation: tuple[str, Any], originals: dict[str, bytes], scratch: Path
) -> None:
    path = scratch / "fuzz.mcap"
    path.write_bytes(_mutate_bytes(originals["mcap"], mutation))
    _consumers_survive(path)


def _mcap_of(path: Path, messages: list[tuple[str, bytes]]) -> Path:
    """An MCAP with esp32emu's channels and the given raw message bodies."""
    from mcap.writer import Writer

    with path.open("wb") as f:
        w = Writer(f)
        w.start(profile="", library="esp32emu")
        ids = {}
        for topic, (name, schema) in MCAP_CHANNELS.items():
            sid = w.register_schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="json", schema_id=sid)
        for i, (topic, body) in enumerate(messages):
            w.add_message(channel_id=ids[topic], log_time=i, publish_time=i, data=body)
        w.finish()  # type: ignore[no-untyped-call]
    return path


@_FUZZ
@given(
    bodies=st.lists(
        st.tuples(
            st.sampled_from(sorted(MCAP_CHANNELS)),
            st.dictionaries(st.sampled_from((*_FIELDS, "line", "wall_start", "pitch", "v")), _json_value, max_size=5)
            | _json_value,
        ),
        min_size=1,
        max_size=6,
    )
)
def test_fuzz_mcap_messages_with_retyped_fields(bodies: list[tuple[str, Any]], scratch: Path) -> None:
    path = _mcap_of(scratch / "typed.mcap", [(t, json.dumps(b).encode()) for t, b in bodies])
    _consumers_survive(path)


# ---------------------------------------------------------------------- a real daemon, SIGKILLed
@pytest.mark.e2e
def test_a_sigkilled_daemons_mcap_reads_back(tmp_path: Path) -> None:
    from esp32emu.control.client import ControlClient
    from esp32emu.errors import ControlUnreachable

    rec, sock = tmp_path / "k.mcap", tmp_path / "ctl.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "esp32emu", "--pty", "--foreground", "--control", str(sock), "--record", str(rec)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        ctl: ControlClient | None = None
        while ctl is None:  # its path exists from bind(); it answers once the daemon listens
            assert proc.poll() is None, "the daemon exited"
            assert time.monotonic() < deadline, "the daemon did not start"
            try:
                ctl = ControlClient(str(sock))
            except ControlUnreachable:  # not there yet, or bound and not yet listening (a loaded machine)
                time.sleep(0.05)
        with ctl:
            board_ms = 0
            while board_ms < 2000:  # ~2 s of recording (the board's clock: it booted with the emulator)
                assert time.monotonic() < deadline, "the emulator does not run"
                time.sleep(0.1)
                board_ms = ctl.request("state")["state"]["t"]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    warnings: list[str] = []
    got = list(read_recording(rec, warn=warnings.append))
    assert len(warnings) == 1 and "the file stops early" in warnings[0]
    assert got[0].stream == "meta" and got[0].data["version"] == record.FORMAT_VERSION
    assert [r for r in got if r.stream == "telemetry"], "no telemetry survived the kill"
    # on disk up to about a second before the kill (flushed every FLUSH_INTERVAL_S)
    assert max(r.ts for r in got) >= board_ms - 1000
