"""``esp32emu replay`` on recordings made in-process on a virtual clock (no pty, no sleeps)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.profile import load_profile
from esp32emu.record import open_recorder
from esp32emu.replay import DEFAULT_TOLERANCES, compare_events, compare_gating, load_session, main, replay


def _record(path: Path, *, profile: str = "esp32s3-balance", seed: int = 4, late_start_s: float = 1.5) -> None:
    """A board already running for ``late_start_s`` when the recording starts, then a Jetson session."""
    emu = Emulator(load_profile(profile), clock=VirtualClock(), seed=seed)
    emu.keep_outputs = False
    emu.run_for(late_start_s)
    script = [(0, b"H\n"), (300, b"A\n"), (1300, b"C250,0\n"), (2500, b"D\n"), (2800, b"Xyz\n")]
    with open_recorder(path, emu):
        t = 0
        for at, line in script:
            while t < at:
                emu.feed(b"H\n")
                emu.run_for(0.1)
                t += 100
            emu.feed(line)
        emu.run_for(0.5)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("replay") / "session.jsonl"
    _record(path)
    return path


def test_same_profile_and_seed_agree_on_all_four(recording: Path) -> None:
    res = replay(load_session(str(recording)))
    assert res.agree, [c.summary + c.detail for c in res.checks]
    assert [c.name for c in res.checks] == ["events", "states", "motor gating", "telemetry"]
    assert res.warmup_ms == res.session.board_t0 and 1400 <= res.session.board_t0 <= 1600
    events = [e["ev"] for _, e in res.emulated.events]
    assert "boot" not in events and "ready" not in events, "warm-up events happened before anyone listened"
    assert events[:3] == ["jetson", "arming", "armed"] and "err" in events


def test_legacy_profile_diverges_at_the_arm_request(recording: Path) -> None:
    res = replay(load_session(str(recording)), profile="legacy-rc-only")
    assert not res.agree
    ev = res.checks[0]
    assert not ev.ok and "real arming, emulator arm_refused why=rc_required" in ev.summary
    assert "> #1" in ev.detail and "| emulator" in ev.detail
    assert not res.checks[2].ok, "the real board's motors ran, the emulator's never did"


def test_an_event_too_late_is_a_time_divergence(recording: Path, tmp_path: Path) -> None:
    lines = recording.read_text().splitlines()
    out = []
    for line in lines:
        rec = json.loads(line)
        if rec["stream"] == "event" and rec["data"].get("ev") == "armed":
            rec["ts"] += 400  # the "real board" armed 400 ms later than the emulator will
        out.append(json.dumps(rec))
    path = tmp_path / "late.jsonl"
    path.write_text("\n".join(out) + "\n")
    res = replay(load_session(str(path)), time_tol_ms=100)
    assert not res.checks[0].ok and "armed" in res.checks[0].summary and "tolerance 100" in res.checks[0].summary
    assert replay(load_session(str(path)), time_tol_ms=600).checks[0].ok


def test_one_zero_frame_while_armed_is_not_a_gating_difference() -> None:
    def tel(ms: list[int]) -> list[tuple[float, dict[str, int | str]]]:
        return [(i * 20.0, {"st": "ARMED", "ml": m, "mr": m}) for i, m in enumerate(ms)]

    real = tel([5, 7, 0, 6, 4, 3, 2, 8])
    assert compare_gating(real, tel([3] * 8), 40).ok
    cut = tel([5, 7, 0, 0, 0, 0, 0, 0])
    assert not compare_gating(cut, tel([3] * 8), 40).ok


def test_event_comparison_names_the_side_with_an_extra_event() -> None:
    a = [(0.0, {"ev": "jetson", "link": "active"})]
    b = [*a, (10.0, {"ev": "err", "why": "unknown_cmd"})]
    res = compare_events(a, b, 50)
    assert not res.ok and "only the emulator has" in res.summary and "err" in res.summary


def test_mcap_recording_replays_too(tmp_path: Path) -> None:
    pytest.importorskip("mcap")
    path = tmp_path / "s.mcap"
    _record(path, seed=2)
    assert replay(load_session(str(path))).agree


def test_cli_exit_codes_and_clear_errors(recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(recording)]) == 0
    assert "AGREE" in capsys.readouterr().out
    assert main([str(recording), "--profile", "legacy-rc-only", "--junit", str(tmp_path / "j.xml")]) == 1
    assert "DIFFER: events first" in capsys.readouterr().out
    assert 'failures="' in (tmp_path / "j.xml").read_text()
    assert main([str(recording), "--tol", "p"]) == 2
    assert "expected FIELD=VALUE" in capsys.readouterr().err
    assert main([str(recording), "--tol", "pitch=1"]) == 2  # a typo is an error, not a tolerance ignored
    assert "'pitch' is not a telemetry field (t, st, es," in capsys.readouterr().err
    assert main([str(tmp_path / "missing.jsonl")]) == 2
    assert "missing.jsonl" in capsys.readouterr().err
    empty = tmp_path / "empty.jsonl"
    empty.write_text('{"ts":0,"stream":"meta","t":0,"data":{}}\n')
    assert main([str(empty)]) == 2
    assert "no telemetry" in capsys.readouterr().err
    assert main([str(recording), "--profile", "no-such-profile"]) == 2
    assert main([str(recording), "--tol", "bat=skip", "--tol", "p=0.0001"]) == 1
    assert "telemetry    FAIL" in capsys.readouterr().out


def test_default_tolerances_are_the_field_tables() -> None:
    """Discrete fields must be equal, readings within their noise; ``t`` and ``ml``/``mr`` are not compared."""
    assert DEFAULT_TOLERANCES == {
        "st": 0, "es": 0, "kill": 0, "spd": 0, "str": 0, "mode": 0, "rc": 0, "jet": 0, "cal": 0,
        "p": 3.0, "r": 3.0, "gz": 20.0, "v": 0.25, "bat": 1.0,
    }  # fmt: skip
