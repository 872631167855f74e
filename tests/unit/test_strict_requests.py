"""A request field its verb does not take is refused; the CLI's usage errors say what is wrong.

Each of these was measured doing the wrong thing quietly: a misspelt or misplaced field left
its default in force (``"knd": "poweron"`` reset the board in software), ``ctl watch bogus``
never named ``bogus``, ``ctl`` alone called its optional words required, and ``tui --fps 0``
ran at 1 fps.
"""

from __future__ import annotations

import pytest

from esp32emu import cli
from esp32emu.control.actions import ACTIONS, build_request, spec_for
from esp32emu.control.protocol import parse_request
from esp32emu.errors import ControlRefused
from esp32emu.tui import app as tui_app


@pytest.mark.parametrize("cmd", list(ACTIONS))
def test_every_verb_refuses_a_field_it_does_not_take_and_lists_the_ones_it_does(cmd: str) -> None:
    spec = spec_for(cmd)
    with pytest.raises(ControlRefused) as exc:
        spec.validate({"cmd": cmd, "zzz_stray": 1})
    text = str(exc.value)
    assert text.startswith(f"{cmd}: unknown field 'zzz_stray'"), text
    takes = ", ".join(a.name for a in spec.args) if spec.args else "no fields"
    assert text.endswith(f"{cmd} takes {takes}"), text


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        (
            b'{"cmd":"fault","name":"imu_noise","factor":50}',
            "fault: unknown field 'factor' (a parameter of imu_noise: put it in \"params\"",
        ),
        (b'{"cmd":"rc","up":true,"chanels":{"5":2000}}', "rc: unknown field 'chanels' (did you mean 'channels'?)"),
        (b'{"cmd":"reset","knd":"poweron"}', "reset: unknown field 'knd' (did you mean 'kind'?); reset takes kind"),
        (b'{"cmd":"subscribe","stream":["event"]}', "unknown field 'stream' (did you mean 'streams'?)"),
    ],
)
def test_the_measured_typos_are_refused_with_a_suggestion(line: bytes, expected: str) -> None:
    req = parse_request(line)
    with pytest.raises(ControlRefused) as exc:
        spec_for(req["cmd"]).validate(req)
    assert expected in str(exc.value)


def test_cmd_and_the_verbs_own_fields_are_still_accepted() -> None:
    assert spec_for("reset").validate({"cmd": "reset", "kind": "poweron"}) == {"kind": "poweron"}
    assert spec_for("ping").validate({"cmd": "ping"}) == {}
    assert build_request("fault", name="imu_noise", params={"factor": 50})[1] == {
        "name": "imu_noise",
        "params": {"factor": 50},
    }


def test_build_request_refuses_a_stray_field_as_the_daemon_would() -> None:
    """The TUI and the pytest handle build requests with it: a stray field fails before sending."""
    with pytest.raises(ControlRefused, match=r"push: unknown field 'n' \(did you mean 'ns'\?\); push takes ns"):
        build_request("push", n=1.0)


def test_an_unknown_stream_is_named() -> None:
    with pytest.raises(ControlRefused) as exc:
        build_request("subscribe", streams=["event", "bogus"])
    assert str(exc.value) == "subscribe: unknown stream 'bogus'; streams: telemetry, event, motor, serial, control"
    with pytest.raises(ControlRefused, match="did you mean 'event'"):
        build_request("subscribe", streams=["evnt"])


def test_ctl_watch_names_an_unknown_stream_without_a_daemon(capsys: pytest.CaptureFixture[str]) -> None:
    assert cli.main(["ctl", "--control", "/nonexistent/hq.sock", "watch", "bogus"]) == 1
    err = capsys.readouterr().err
    assert "unknown stream 'bogus'" in err and "cannot reach" not in err


def test_ctl_without_an_action_names_only_the_action(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        cli.main(["ctl"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "the following arguments are required: action\n" in err, err


@pytest.mark.parametrize("fps", ["0", "-5", "0.5", "61", "nan", "inf"])
def test_tui_refuses_an_fps_out_of_range_naming_the_range(fps: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        tui_app.main(["--control", "/nonexistent/hq.sock", "--fps", fps])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"--fps: {fps}: out of range, allowed 1 to 60 frames per second" in err, err


def test_tui_takes_an_fps_in_range() -> None:
    assert tui_app._fps("1") == 1.0 and tui_app._fps("60") == 60.0 and tui_app._fps("15") == 15.0
