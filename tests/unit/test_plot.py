"""``esp32emu plot``: a PNG of the requested size from a JSONL or MCAP recording."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.plot import collect, main
from esp32emu.record import open_recorder, read_recording


def _png_size(path: Path) -> tuple[int, int]:
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = struct.unpack(">II", head[16:24])
    return w, h


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("rec") / "run.mcap"
    emu = Emulator(clock=VirtualClock(), seed=5)
    with open_recorder(path, emu):
        emu.run_for(1.5)
        emu.feed(b"H\nA\n")
        emu.run_for(1.0)
        for _ in range(10):
            emu.feed(b"C300,100\n")
            emu.run_for(0.1)
        emu.set_fault("motor_dead", side="left")
        emu.run_for(0.5)
        emu.clear_fault("motor_dead")
        emu.push(20.0)
        emu.run_for(1.5)
    return path


def test_plot_png_of_default_and_requested_size(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "a.png"
    assert main([str(recording), "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip() == str(out)
    assert _png_size(out) == (1600, 1000)
    small = tmp_path / "b.png"
    assert main([str(recording), "-o", str(small), "--size", "800x500", "--title", "t"]) == 0
    assert _png_size(small) == (800, 500)


def test_plot_from_jsonl_defaults_to_png_beside_it(tmp_path: Path) -> None:
    rec = tmp_path / "r.jsonl"
    emu = Emulator(seed=1)
    with open_recorder(rec, emu):
        emu.run_for(2.0)
    assert main([str(rec)]) == 0
    assert _png_size(tmp_path / "r.png") == (1600, 1000)


def test_collect_has_every_panel(recording: Path) -> None:
    s = collect(read_recording(recording))
    assert len(s.tel_t) == len(s.pitch) == len(s.state) == 275
    assert abs(len(s.motor_t) - 275) <= 1 and max(s.left) > 0  # 50 Hz each, phases differ
    assert max(s.spd) == 300 and max(s.steer) == 100
    assert {"CAL", "DISARMED", "ARMING", "ARMED"} <= set(s.state)
    labels = [m[1] for m in s.markers]
    assert labels == ["fault motor_dead side=left", "clear motor_dead", "push 20.0"]
    # the firmware's estimate beside the physics, and measured speed beside true speed
    assert len(s.speed) == len(s.tel_t) and max(abs(v) for v in s.speed) > 0.05
    assert abs(len(s.truth_t) - len(s.motor_t)) <= 1 and len(s.true_pitch) == len(s.true_speed) == len(s.truth_t)
    assert max(abs(p) for p in s.true_pitch) > 35  # the push tipped it over
    assert "disarmed" in [e[1] for e in s.events]  # the push tipped it over: tilt fault


def test_plot_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main([str(tmp_path / "missing.jsonl")]) == 2
    assert "esp32emu plot:" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([str(tmp_path / "x.jsonl"), "--size", "10x10"])


def test_a_tap_recording_plots_motors_from_telemetry_and_marks_the_unplug() -> None:
    from esp32emu.record import Record

    recs = [
        Record(0, "meta", 0, {"format": "esp32emu-recording", "source": "tap", "profile": ""}),
        Record(10, "telemetry", 500, {"t": 500, "st": "ARMED", "p": 1.0, "ml": 40, "mr": 38}),
        Record(15, "control", 505, {"action": "client", "state": "open"}),
        Record(20, "control", 510, {"action": "port", "state": "lost", "why": "hangup"}),
        Record(30, "telemetry", 520, {"t": 520, "st": "ARMED", "p": 1.1, "ml": 0, "mr": 0}),
    ]
    s = collect(recs)
    assert s.motor_t == [0.01, 0.03] and s.left == [40, 0] and s.right == [38, 0]
    assert s.markers == [(0.02, "port lost", True)], "client/modem records are not markers; the unplug is"
