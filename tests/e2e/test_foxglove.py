"""``--foxglove``: the live Foxglove server, seen by clients nobody here wrote.

A ``websockets`` client speaking the published protocol (tests/clients/foxglove_viewer.py), the
``@foxglove/ws-protocol`` package's own client run with node (tests/clients/foxglove_node), and a
viewer stopped with SIGSTOP beside a serial client that must lose nothing.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from esp32emu.foxglove_topics import CHANNELS, COMMAND_TOPIC
from esp32emu.testing import BoardHandle
from tests.clients.foxglove_viewer import SUBPROTOCOL, decode_message, publish_frame, subscribe_all
from tests.e2e.conftest import BoardFactory
from tests.e2e.wire import lines, open_port, wait_state

pytestmark = pytest.mark.e2e

ROOT = Path(__file__).resolve().parents[2]
NODE_CLIENT = ROOT / "tests" / "clients" / "foxglove_node"
VIEWER = ROOT / "tests" / "clients" / "foxglove_viewer.py"


def _live_board(start_board: BoardFactory) -> tuple[BoardHandle, str]:
    d = start_board(args=("--foxglove", "127.0.0.1:0"))
    wait_state(d, lambda s: s["cal"] == 1)
    return d, d.state()["foxglove"]["url"]


async def _status(ws: Any) -> dict[str, Any]:
    """The next status message (data messages meanwhile are skipped)."""
    while True:
        frame = await ws.recv()
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg["op"] == "status":
                return msg


async def _session(url: str) -> dict[str, Any]:
    import websockets

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], proxy=None, max_size=None) as ws:
        info, topic_of, channels = await subscribe_all(ws)
        telemetry: list[tuple[int, dict[str, Any]]] = []
        scenes: list[dict[str, Any]] = []
        frames: list[dict[str, Any]] = []
        while len(telemetry) < 60 or not scenes or not frames:
            frame = await asyncio.wait_for(ws.recv(), 30)
            if not isinstance(frame, bytes):
                continue
            sub, log_time, payload = decode_message(frame)
            topic = topic_of[sub]
            if topic == "/esp32emu/telemetry":
                telemetry.append((log_time, json.loads(payload)))
            elif topic == "/esp32emu/scene":
                scenes.append(json.loads(payload))
            elif topic == "/esp32emu/tf":
                frames.append(json.loads(payload))
        await ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": 7, "topic": COMMAND_TOPIC, "encoding": "json", "schemaName": "esp32emu.Command"},
            {"id": 8, "topic": "/elsewhere", "encoding": "json", "schemaName": "x"},
        ]}))  # fmt: skip
        await ws.send(publish_frame(7, json.dumps({"cmd": "fault", "name": "battery_sag"}).encode()))
        accepted = await asyncio.wait_for(_status(ws), 30)
        refusals = []
        for channel, payload in (
            (7, json.dumps({"cmd": "fault", "name": "no_such_fault"}).encode()),
            (7, json.dumps({"cmd": "hold", "deg": 1e9}).encode()),
            (7, b"not json {"),
            (7, json.dumps({"cmd": "subscribe", "streams": ["telemetry"]}).encode()),
            (8, json.dumps({"cmd": "clear"}).encode()),
        ):
            await ws.send(publish_frame(channel, payload))
            refusals.append(await asyncio.wait_for(_status(ws), 30))
    return {"info": info, "channels": channels, "telemetry": telemetry, "scenes": scenes, "frames": frames,
            "accepted": accepted, "refusals": refusals}  # fmt: skip


def test_a_websockets_client_gets_the_recordings_topics_50_hz_telemetry_the_scene_and_its_commands_answered(
    start_board: BoardFactory,
) -> None:
    wall_start = time.time()
    d, url = _live_board(start_board)
    got = asyncio.run(_session(url))
    wall_end = time.time()
    assert got["info"]["capabilities"] == ["clientPublish"] and got["info"]["supportedEncodings"] == ["json"]
    # the MCAP recording's channels, one for one: topic, encoding, schema name and schema
    advertised = {c["topic"]: c for c in got["channels"]}
    assert set(advertised) == set(CHANNELS)
    for topic, (name, schema) in CHANNELS.items():
        c = advertised[topic]
        assert (c["encoding"], c["schemaName"], c["schemaEncoding"]) == ("json", name, "jsonschema")
        assert json.loads(c["schema"]) == schema
    # 50 Hz in board time: every telemetry line of the run, 20 ms apart, none missing
    ts = [body["t"] for _, body in got["telemetry"]]
    assert all(b - a == 20 for a, b in itertools.pairwise(ts)), ts
    first = got["telemetry"][0][1]
    assert set(first) - {"ts"} <= set(CHANNELS["/esp32emu/telemetry"][1]["properties"]) and "p" in first
    # log times are the wall clock of the run (not board time, not 1970)
    assert all(wall_start <= log_time / 1e9 <= wall_end for log_time, _ in got["telemetry"])
    # the scene: body, wheels and the estimate's ghost, posed in the axle frame the transform places
    entities = {e["id"]: e for e in got["scenes"][-1]["entities"]}
    assert set(entities) == {"body", "wheels", "estimate"}
    assert entities["body"]["frame_id"] == "base_link" and len(entities["wheels"]["cylinders"]) == 2
    tf = got["frames"][-1]
    assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("world", "base_link")
    # a command accepted, applied like the control socket's; bad ones refused, naming the problem
    assert got["accepted"]["level"] == 0 and "command fault" in got["accepted"]["message"]
    assert "accepted" in got["accepted"]["message"]
    why = [r["message"] for r in got["refusals"]]
    assert all(r["level"] == 2 for r in got["refusals"]), got["refusals"]
    assert "unknown fault 'no_such_fault'" in why[0]
    assert "hold deg=1e+09: out of range" in why[1]
    assert "not a JSON object" in why[2]
    assert "subscribe" in why[3]
    assert "'/elsewhere' is not read" in why[4] and COMMAND_TOPIC in why[4]
    state = d.state()
    assert list(state["faults"]) == ["battery_sag"]  # the one accepted; the refused changed nothing
    assert state["foxglove"]["commands_accepted"] == 1 and state["foxglove"]["commands_refused"] == 5
    assert d.stop() == 0  # served on through every bad command


def test_the_ws_protocol_packages_own_client_subscribes_and_publishes(start_board: BoardFactory) -> None:
    """The ``@foxglove/ws-protocol`` client (npm), run with node: installed by .ci/run."""
    node = shutil.which("node")
    assert node is not None, "node is needed (Node.js 20: apt-get install nodejs)"
    assert (NODE_CLIENT / "node_modules" / "@foxglove" / "ws-protocol").is_dir(), (
        f"the node client's packages are missing: npm ci --prefix {NODE_CLIENT}"
    )
    d, url = _live_board(start_board)
    r = subprocess.run([node, str(NODE_CLIENT / "client.js"), url], capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stdout + r.stderr
    report = json.loads(r.stdout.splitlines()[-1])
    assert set(report["topics"]) == set(CHANNELS)
    ts = report["telemetry_t"]
    assert len(ts) >= 50 and all(b - a == 20 for a, b in itertools.pairwise(ts)), ts
    assert report["telemetry"]["st"] in ("DISARMED", "ARMED") and "p" in report["telemetry"]
    assert {"body", "wheels"} <= set(report["scene_ids"])
    assert report["accepted"]["level"] == 0 and "accepted" in report["accepted"]["message"]
    assert report["refused"]["level"] == 2 and "unknown fault" in report["refused"]["message"]
    assert list(d.state()["faults"]) == ["imu_noise"]
    assert d.stop() == 0


def test_a_stalled_viewer_costs_the_serial_client_no_line(start_board: BoardFactory) -> None:
    d, url = _live_board(start_board)
    viewers = []
    try:
        for _ in range(2):  # two viewers subscribed to everything, then stopped: they read nothing more
            v = subprocess.Popen([sys.executable, str(VIEWER), url], stdout=subprocess.PIPE, text=True, cwd=ROOT)
            assert v.stdout is not None and v.stdout.readline().startswith("subscribed"), "viewer did not subscribe"
            viewers.append(v)
        wait_state(d, lambda s: s["foxglove"]["viewers"] == 2, timeout=30)
        for v in viewers:
            os.kill(v.pid, signal.SIGSTOP)
        sent_before = d.state()["foxglove"]["messages_sent"]
        ts: list[int] = []
        with open_port(d) as port:  # 400 telemetry lines: 8 s of board time, however long it takes
            for item in lines(port, 120.0, keepalive=b"H\n"):
                if isinstance(item, dict) and "st" in item:
                    ts.append(int(item["t"]))
                    if len(ts) == 400:
                        break
        assert len(ts) == 400
        assert all(b - a == 20 for a, b in itertools.pairwise(ts)), [
            (a, b) for a, b in itertools.pairwise(ts) if b - a != 20
        ]  # 50 Hz in board time, 0 lines lost
        s = d.state()
        assert s["foxglove"]["viewers"] == 2  # still connected, still stalled
        assert s["foxglove"]["messages_sent"] - sent_before > 4 * 400  # the board kept publishing to them
    finally:
        for v in viewers:
            os.kill(v.pid, signal.SIGCONT)
            v.kill()
            v.wait()
    assert d.stop() == 0


def _run_cli(*args: str, env: dict[str, str] | None = None, tmp: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "esp32emu", "--pty", "--control", str(tmp / "c.sock"), *args],
        capture_output=True, text=True, timeout=30, env=env, cwd=ROOT,
    )  # fmt: skip


@pytest.mark.parametrize("value", ["host:", ":8765", "127.0.0.1:99999", "127.0.0.1:port"])
def test_a_bad_address_is_a_usage_error(value: str, tmp_path: Path) -> None:
    r = _run_cli("--foxglove", value, tmp=tmp_path)
    assert r.returncode == 2 and "usage:" in r.stderr and "--foxglove" in r.stderr, r.stderr
    assert not (tmp_path / "c.sock").exists()  # nothing started


def test_without_the_extra_the_flag_says_how_to_install_it(tmp_path: Path) -> None:
    shadow = tmp_path / "shadow"
    shadow.mkdir()
    (shadow / "foxglove.py").write_text("raise ImportError('foxglove-sdk is not installed')\n")
    env = {**os.environ, "PYTHONPATH": f"{shadow}{os.pathsep}{ROOT}"}
    r = _run_cli("--foxglove", env=env, tmp=tmp_path)
    assert r.returncode == 2, r.stderr
    assert "pip install 'esp32emu[foxglove]'" in r.stderr
    assert not (tmp_path / "c.sock").exists()


def test_a_port_in_use_is_refused_before_the_board_starts(tmp_path: Path) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        r = _run_cli("--foreground", "--foxglove", f"127.0.0.1:{port}", tmp=tmp_path)
    assert r.returncode == 2 and f"--foxglove 127.0.0.1:{port}: cannot serve" in r.stderr, r.stderr


def test_a_daemon_that_detaches_serves_foxglove_from_its_detached_child(tmp_path: Path) -> None:
    """``PORT=$(esp32emu --pty --foxglove | head -1)``: the server starts in the child that serves on."""
    control = tmp_path / "c.sock"
    daemon = f"{sys.executable} -m esp32emu --pty --control {control} --foxglove 127.0.0.1:0"
    script = f'PORT=$({daemon} | head -1); echo "$PORT"'
    r = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 0 and r.stdout.startswith("/dev/pts/"), r.stdout + r.stderr
    assert "starts once the daemon detaches" in r.stderr

    def ctl(*words: str) -> subprocess.CompletedProcess[str]:
        cmd = [sys.executable, "-m", "esp32emu", "ctl", "--control", str(control), *words]
        return subprocess.run(cmd, capture_output=True, text=True, timeout=30, cwd=ROOT)

    try:
        url = ""
        deadline = time.monotonic() + 30
        while not url and time.monotonic() < deadline:  # the child starts it right after the fork
            state = ctl("state")
            if state.returncode == 0:
                url = json.loads(state.stdout).get("foxglove", {}).get("url", "")
            time.sleep(0.1)
        assert url.startswith("ws://127.0.0.1:"), url
        v = subprocess.run([sys.executable, str(VIEWER), url, "3"], capture_output=True, text=True, timeout=60)
        counts = json.loads(v.stdout.splitlines()[-1])
        assert counts.get("/esp32emu/telemetry", 0) > 0 and counts.get("/esp32emu/scene", 0) > 0, v.stdout + v.stderr
    finally:
        assert ctl("shutdown").returncode == 0


async def _bodies(url: str, topics: tuple[str, ...], count: int) -> dict[str, list[dict[str, Any]]]:
    """The first ``count`` message bodies of each of ``topics``, as a viewer receives them."""
    import websockets

    got: dict[str, list[dict[str, Any]]] = {topic: [] for topic in topics}
    async with websockets.connect(url, subprotocols=[SUBPROTOCOL], proxy=None, max_size=None) as ws:
        _, topic_of, _ = await subscribe_all(ws)
        while any(len(v) < count for v in got.values()):
            frame = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(frame, bytes):
                sub, _, payload = decode_message(frame)
                if topic_of[sub] in got:
                    got[topic_of[sub]].append(json.loads(payload))
    return got


def test_a_recording_and_a_live_session_hold_the_same_topics_schemas_and_bodies(
    start_board: BoardFactory, tmp_path: Path
) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    d = start_board(record=path, args=("--foxglove", "127.0.0.1:0"))
    wait_state(d, lambda s: s["cal"] == 1)
    live_topics = ("/esp32emu/telemetry", "/esp32emu/motor", "/esp32emu/truth", "/esp32emu/scene")
    live = asyncio.run(_bodies(d.state()["foxglove"]["url"], live_topics, 20))
    assert d.stop() == 0
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        recorded = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
        assert set(recorded) == set(CHANNELS)
        for topic, (name, schema) in CHANNELS.items():
            assert recorded[topic].name == name and json.loads(recorded[topic].data) == schema
        f.seek(0)
        in_file: dict[tuple[str, int], list[dict[str, Any]]] = {}
        for _, channel, message in make_reader(f).iter_messages(topics=list(live_topics)):
            body = json.loads(message.data)
            t = body["t"] if "t" in body else body["entities"][0]["timestamp"]["sec"]
            in_file.setdefault((channel.topic, t), []).append(body)
    for topic in live_topics[:3]:  # the board's own topics: the same body for the same board time
        for body in live[topic]:
            assert body in in_file[(topic, body["t"])], (topic, body)

    def posed(scene: dict[str, Any]) -> list[dict[str, Any]]:  # the entities without their log times
        return [{k: v for k, v in e.items() if k != "timestamp"} for e in scene["entities"]]

    file_scenes = [b for (topic, _), bodies in in_file.items() if topic == "/esp32emu/scene" for b in bodies]
    assert any(posed(b) == posed(live["/esp32emu/scene"][-1]) for b in file_scenes)
