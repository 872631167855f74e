"""--foxglove's pieces without a viewer: the address, the network line, the scene from the truth."""

from __future__ import annotations

import io
import math
from typing import Any

import pytest

from esp32emu.foxglove_live import DEFAULT_HOST, DEFAULT_PORT, is_loopback, parse_address
from esp32emu.foxglove_scene import RobotShape, scene_update
from esp32emu.foxglove_topics import TopicMessages
from esp32emu.record import Record

SHAPE = RobotShape(wheel_radius_m=0.0825, com_height_m=0.30, track_m=0.48)


@pytest.mark.parametrize(
    ("text", "want"),
    [("8765", (DEFAULT_HOST, 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)), ("[::1]:8765", ("::1", 8765)),
     ("localhost:0", ("localhost", 0))],
)  # fmt: skip
def test_an_address_is_host_and_port_with_loopback_by_default(text: str, want: tuple[str, int]) -> None:
    assert parse_address(text) == want
    assert DEFAULT_PORT == 8765 and DEFAULT_HOST == "127.0.0.1"


@pytest.mark.parametrize("text", ["", ":8765", "host:", "h:65536", "h:-1", "h:80a"])
def test_a_bad_address_says_what_is_wrong(text: str) -> None:
    with pytest.raises(ValueError, match=r"port must be a number|no host"):
        parse_address(text)


def test_only_loopback_hosts_count_as_this_machine() -> None:
    assert all(is_loopback(h) for h in ("127.0.0.1", "127.1.2.3", "::1", "localhost"))
    assert not any(is_loopback(h) for h in ("0.0.0.0", "::", "192.168.1.5", "example.org"))


def test_a_non_loopback_host_gets_a_line_saying_the_port_is_open_to_the_network(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The line, without opening a port to the network: the server's start is replaced."""
    from esp32emu import foxglove_live
    from esp32emu.daemon import Daemon, DaemonOptions
    from esp32emu.profile import load_profile

    started: list[tuple[str, int]] = []

    def start(self: Any) -> str:
        started.append((self.host, self.port))
        return f"ws://{self.host}:{self.port}"

    monkeypatch.setattr(foxglove_live.FoxgloveLive, "start", start)
    for host, open_line in (("0.0.0.0", True), ("127.0.0.1", False)):
        opts = DaemonOptions(profile=load_profile("esp32s3-balance"), control="/nonexistent/c.sock",
                             foxglove=(host, 8765), foreground=True)  # fmt: skip
        daemon = Daemon(opts, out=io.StringIO())
        daemon._start_foxglove()
        err = capsys.readouterr().err
        assert f"Foxglove live view on ws://{host}:8765" in err
        assert ("the Foxglove port 0.0.0.0:8765 is open to the network" in err) is open_line, err
        daemon.loop.close()
    assert started == [("0.0.0.0", 8765), ("127.0.0.1", 8765)]


def test_a_viewer_alone_keeps_the_daemon_out_of_its_quiet_sleep() -> None:
    """With nobody on the port or the control socket the loop sleeps a quarter second at a time;
    a Foxglove viewer is somebody: its plots would otherwise arrive in bursts."""
    from esp32emu.daemon import Daemon, DaemonOptions
    from esp32emu.profile import load_profile

    class Live:
        viewers = False

        def has_viewers(self) -> bool:
            return self.viewers

    daemon = Daemon(DaemonOptions(profile=load_profile("esp32s3-balance"), control="/nonexistent/c.sock"))
    try:
        assert daemon._nobody_connected()
        live = Live()
        daemon.foxglove = live  # type: ignore[assignment]
        assert daemon._nobody_connected()
        live.viewers = True
        assert not daemon._nobody_connected()
    finally:
        daemon.loop.close()


def test_the_scene_poses_the_body_at_the_true_pitch_and_the_ghost_at_the_estimate() -> None:
    topics = TopicMessages(SHAPE)
    topics.wall_start_ns = 1_000_000_000_000
    list(topics.messages(Record(100, "telemetry", 100, {"t": 100, "p": -5.0})))
    truth = {"pitch": 10.0, "v": 0.0, "held": False, "x": 1.5, "y": -0.5, "heading": 90.0}
    out = {topic: (ns, body) for topic, ns, body in topics.messages(Record(120, "truth", 120, truth))}
    ns, tf = out["/esp32emu/tf"]
    assert ns == 1_000_000_000_000 + 120_000_000 and tf["timestamp"] == {"sec": 1000, "nsec": 120_000_000}
    assert tf["translation"] == {"x": 1.5, "y": -0.5, "z": SHAPE.wheel_radius_m}
    assert tf["rotation"]["z"] == pytest.approx(math.sin(math.radians(45))) and tf["rotation"]["w"] == pytest.approx(
        math.cos(math.radians(45))
    )
    entities = {e["id"]: e for e in out["/esp32emu/scene"][1]["entities"]}
    body, ghost = entities["body"]["cubes"][0], entities["estimate"]["cubes"][0]
    # leaning forward is the top moving +x: the box centre at the centre of mass, rotated about +y
    assert body["pose"]["position"]["x"] == pytest.approx(0.30 * math.sin(math.radians(10.0)))
    assert body["pose"]["orientation"]["y"] == pytest.approx(math.sin(math.radians(5.0)))
    assert ghost["pose"]["position"]["x"] == pytest.approx(0.30 * math.sin(math.radians(-5.0)))
    assert ghost["color"]["a"] < 1.0 == body["color"]["a"]
    assert [c["pose"]["position"]["y"] for c in entities["wheels"]["cylinders"]] == [0.24, -0.24]


def test_no_ghost_before_the_board_has_reported_an_estimate_and_no_scene_without_a_shape() -> None:
    assert [e["id"] for e in scene_update(0, 0.0, None, SHAPE)["entities"]] == ["body", "wheels"]
    truth = Record(0, "truth", 0, {"pitch": 0.0, "v": 0.0, "held": True})
    assert [topic for topic, _, _ in TopicMessages(None).messages(truth)] == ["/esp32emu/truth"]


def test_a_topic_nobody_wants_is_not_built() -> None:
    topics = TopicMessages(SHAPE)
    truth = Record(0, "truth", 0, {"pitch": 0.0, "v": 0.0, "held": True})
    assert [t for t, _, _ in topics.messages(truth, lambda topic: topic == "/esp32emu/scene")] == ["/esp32emu/scene"]
