"""Typed vocabularies: stream names defined once, and ControlError split by what went wrong."""

from __future__ import annotations

import json
import os
import socket
from typing import Any

import pytest

from esp32emu.control.client import ControlClient
from esp32emu.control.protocol import STREAMS
from esp32emu.errors import ControlError, ControlRefused, ControlTimeout, ControlUnreachable, FaultError
from esp32emu.record import STREAMS as RECORDED_STREAMS
from esp32emu.streams import RECORDED, SUBSCRIBABLE, Stream
from esp32emu.testing.handle import short_tmpdir


def test_stream_members_are_their_wire_strings() -> None:
    assert [str(s) for s in SUBSCRIBABLE] == ["telemetry", "event", "motor", "serial", "control"]
    assert STREAMS == SUBSCRIBABLE and RECORDED_STREAMS == RECORDED
    assert Stream.EVENT == "event" and f"{Stream.EVENT}" == "event" and str(Stream.MOTOR) == "motor"
    assert "event" in {Stream.EVENT} and Stream.EVENT in {"event"}  # hashes like its string
    assert json.dumps({"streams": [Stream.EVENT], Stream.MOTOR: 1}) == '{"streams": ["event"], "motor": 1}'
    assert Stream("telemetry") is Stream.TELEMETRY


def test_the_three_control_failures_are_told_apart_by_type() -> None:
    d = short_tmpdir()
    path = os.path.join(d, "c.sock")
    with pytest.raises(ControlUnreachable, match="cannot reach esp32emu"):
        ControlClient(path, timeout=1.0)
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(path)
    listener.listen(1)
    try:
        with ControlClient(path, timeout=0.2) as client, pytest.raises(ControlTimeout, match="did not answer"):
            client.request("ping")  # accepted by the kernel, never answered
        listener.accept()[0].close()
        with ControlClient(path, timeout=5.0) as client:
            peer, _ = listener.accept()
            peer.sendall(b'{"ok": false, "error": "push: \'ns\' must be a number, got None"}\n')
            with pytest.raises(ControlRefused, match="must be a number"):
                client.request("push")
            peer.close()
            with pytest.raises(ControlUnreachable, match="closed the control connection"):
                client.request("ping")
    finally:
        listener.close()
        os.unlink(path)
        os.rmdir(d)
    for cls in (ControlUnreachable, ControlTimeout, ControlRefused, FaultError):
        assert issubclass(cls, ControlError)  # `except ControlError` still catches every one
    assert issubclass(FaultError, ControlRefused)


def test_the_tui_reports_a_refusal_whatever_its_text_and_reconnects_on_the_rest() -> None:
    """A refusal that happens to say "closed" is still a refusal (the TUI used to match text)."""
    from esp32emu.tui.app import TuiApp

    class Client:
        def __init__(self, exc: ControlError) -> None:
            self.exc = exc

        def request(self, cmd: str, **fields: Any) -> dict[str, Any]:
            raise self.exc

    app = TuiApp("/nonexistent.sock", handle_signals=False)
    app._perform(Client(ControlRefused("send: the port is closed")), ("send", {"line": "A"}))  # type: ignore[arg-type]
    assert "the port is closed" in app.model.snapshot().status
    for exc in (ControlUnreachable("esp32emu closed the control connection"), ControlTimeout("no answer")):
        with pytest.raises(type(exc)):
            app._perform(Client(exc), ("state", {}))  # type: ignore[arg-type]


def test_profile_choice_fields_are_typed_by_their_allowed_values() -> None:
    import dataclasses
    import typing

    from esp32emu import config
    from esp32emu.errors import ProfileError
    from esp32emu.profile import build_section

    choice_fields = 0
    for cls in config.SECTIONS.values():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            if "choices" in f.metadata:
                choice_fields += 1
                assert typing.get_origin(hints[f.name]) is typing.Literal, f.name
                assert typing.get_args(hints[f.name]) == f.metadata["choices"], f.name
    assert choice_fields >= 8
    assert build_section("serial", {"kind": "usb_cdc"}).kind == "usb_cdc"
    with pytest.raises(ProfileError, match=r"serial.kind = 'usb': allowed values are ch343, usb_cdc"):
        build_section("serial", {"kind": "usb"})
