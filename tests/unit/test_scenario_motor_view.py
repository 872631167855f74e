"""The realtime driver's motor stream is a real sequence: length, indexing and iteration agree."""

from __future__ import annotations

from esp32emu.scenario.drivers import _MotorFramesAsDicts
from esp32emu.testing.handle import MotorFrame


def test_motor_frames_read_as_dicts_every_way() -> None:
    frames = [MotorFrame(1, 10, -10), MotorFrame(2, 20, -20)]
    view = _MotorFramesAsDicts(frames)
    assert len(view) == 2
    assert view[1] == {"t": 2, "l": 20, "r": -20} and view[-1] == view[1]
    assert list(view) == [{"t": 1, "l": 10, "r": -10}, {"t": 2, "l": 20, "r": -20}]  # was empty: a list subclass
    assert view[:1] == [{"t": 1, "l": 10, "r": -10}]
    frames.append(MotorFrame(3, 0, 0))  # the handle's list grows: the view follows
    assert len(view) == 3 and [f["t"] for f in view] == [1, 2, 3]
    assert {"t": 3, "l": 0, "r": 0} in view
