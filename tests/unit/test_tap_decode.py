"""How the tap reads the board's output into records: lines split on any newline, JSON classified."""

from __future__ import annotations

from esp32emu.tap import _LineDecoder


def test_lines_split_across_chunks_and_classified() -> None:
    d = _LineDecoder()
    assert d.feed(b'{"t":20,"st":"DISARMED","p":0.1}\n{"ev":"re') == [
        ("telemetry", {"t": 20, "st": "DISARMED", "p": 0.1})
    ]
    assert d.feed(b'ady"}\r\nESP-ROM:esp32s3-20210327\r\n') == [
        ("event", {"ev": "ready"}),
        ("text", "ESP-ROM:esp32s3-20210327"),
    ]
    assert d.feed(b"{not json\n[1,2]\n") == [("text", "{not json"), ("text", "[1,2]")]


def test_a_stream_without_newlines_stays_bounded() -> None:
    d = _LineDecoder()
    out = d.feed(b"x" * 5000)
    assert out == [("text", "x" * 5000)] and d.feed(b"y\n") == [("text", "y")]
