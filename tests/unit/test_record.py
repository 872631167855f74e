"""Recordings: JSONL round trip, MCAP read back with the mcap reader, what Foxglove needs."""

from __future__ import annotations

import json
import time
from collections import Counter
from pathlib import Path

import pytest

from esp32emu import Emulator, VirtualClock
from esp32emu.record import Record, RecordError, open_recorder, read_recording
from esp32emu.topics import MCAP_CHANNELS


def _session(path: Path) -> Emulator:
    """Boot, arm, drive, a fault and its clear, with a serial client attached."""
    emu = Emulator(clock=VirtualClock(), seed=3)
    sent: list[bytes] = []
    emu.serial.attach(sent.append)  # a connected client: board output crosses the port
    with open_recorder(path, emu) as rec:
        emu.run_for(1.5)
        emu.feed(b"H\nA\n")
        emu.run_for(0.6)
        emu.feed(b"C200,0\n")
        emu.set_fault("battery_sag", volts=2.0)
        emu.run_for(0.5)
        emu.clear_fault("battery_sag")
        emu.run_for(0.2)
    assert rec.count > 300
    return emu


def test_jsonl_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    emu = _session(path)
    recs = list(read_recording(path))
    kinds = Counter(r.stream for r in recs)
    assert kinds["meta"] == 1 and recs[0].stream == "meta"
    assert recs[0].data["profile"] == "esp32s3-balance" and recs[0].data["seed"] == 3
    assert kinds["telemetry"] == 140 and kinds["motor"] == 140  # 2.8 s at 50 Hz each
    assert kinds["text"] > 5  # ROM banner lines, kept from before the recorder started
    assert [r.data["ev"] for r in recs if r.stream == "event"] == [e["ev"] for e in emu.events()]
    control = [r.data for r in recs if r.stream == "control"]
    assert [(c["fault"], c["set"]) for c in control] == [("battery_sag", True), ("battery_sag", False)]
    serial_in = "".join(r.data for r in recs if r.stream == "serial" and r.dir == "in")
    assert serial_in == "H\nA\nC200,0\n"
    serial_out = "".join(r.data for r in recs if r.stream == "serial" and r.dir == "out").encode("latin-1")
    assert serial_out and serial_out in emu.wire_bytes()
    # every line is plain JSON with the documented keys, and records survive a rewrite
    lines = path.read_text().splitlines()
    assert all({"ts", "stream", "t", "data"} <= json.loads(line).keys() for line in lines)
    again = [Record(**{**json.loads(line)}) for line in lines[1:]]
    assert again == recs[1:]
    ts = [r.ts for r in recs]
    assert ts == sorted(ts)  # emulator time never goes back


def test_mcap_read_back_with_the_mcap_reader(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    wall_before = time.time()
    _session(path)
    wall_after = time.time()
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        topics = {c.topic: c for c in summary.channels.values()}
        assert set(topics) == set(MCAP_CHANNELS)
        for ch in topics.values():
            assert ch.message_encoding == "json"
            schema = summary.schemas[ch.schema_id]
            assert schema.encoding == "jsonschema"
            assert json.loads(schema.data)["type"] == "object"
        assert summary.statistics is not None
        counts = dict(summary.statistics.channel_message_counts)
        by_topic = {summary.channels[cid].topic: n for cid, n in counts.items()}
        assert by_topic["/esp32emu/telemetry"] == 140 and by_topic["/esp32emu/motor"] == 140
        assert by_topic["/esp32emu/serial/in"] == 2 and by_topic["/esp32emu/control"] == 2
        f.seek(0)
        first_tel = next(m for _, c, m in make_reader(f).iter_messages(topics=["/esp32emu/telemetry"]))
        body = json.loads(first_tel.data)
        assert {"t", "st", "p", "ml", "mr"} <= body.keys()  # flat: Foxglove plots /esp32emu/telemetry.p
        # log times are wall clock (Foxglove shows the day of the run, not 1970), offset from the
        # meta message by emulator time; the body keeps emulator ms (ts) and board ms (t)
        f.seek(0)
        meta = next(m for _, c, m in make_reader(f).iter_messages(topics=["/esp32emu/meta"]))
        assert wall_before - 1e-3 <= meta.log_time / 1e9 <= wall_after + 1e-3  # when it started, on the wall clock
        assert meta.log_time / 1e9 == pytest.approx(json.loads(meta.data)["wall_start"], abs=1e-3)
        assert first_tel.log_time - meta.log_time == body["ts"] * 1_000_000


def test_mcap_events_on_a_foxglove_log_channel(tmp_path: Path) -> None:
    from mcap.reader import make_reader

    path = tmp_path / "run.mcap"
    _session(path)
    with path.open("rb") as f:
        msgs = list(make_reader(f).iter_messages(topics=["/esp32emu/log"]))
    assert msgs[0][0].name == "foxglove.Log"
    logs = [json.loads(m.data) for _, _, m in msgs]
    armed = next(x for x in logs if " armed " in x["message"] + " ")
    assert armed["message"] == "[board t=2.000 s] armed src=jetson"  # board time in the message
    assert set(armed) == {"timestamp", "level", "message", "name", "file", "line"}
    ns = armed["timestamp"]["sec"] * 1_000_000_000 + armed["timestamp"]["nsec"]
    assert ns == next(m.log_time for _, _, m in msgs if json.loads(m.data) == armed)
    fault = next(x for x in logs if "control fault" in x["message"])
    assert fault["level"] == 3 and "fault=battery_sag" in fault["message"]  # a fault set is a warning


def test_truth_is_recorded_beside_the_estimate(tmp_path: Path) -> None:
    path = tmp_path / "run.jsonl"
    _session(path)
    truth = [r for r in read_recording(path) if r.stream == "truth"]
    assert len(truth) > 100 and {"pitch", "v", "held", "x", "y", "heading"} == set(truth[0].data)
    assert truth[0].data["held"] is True and truth[-1].data["held"] is False  # arming released it


def test_mcap_and_jsonl_hold_the_same_records(tmp_path: Path) -> None:
    _session(tmp_path / "a.jsonl")
    _session(tmp_path / "a.mcap")
    a = [r for r in read_recording(tmp_path / "a.jsonl") if r.stream != "meta"]
    b = [r for r in read_recording(tmp_path / "a.mcap") if r.stream != "meta"]
    assert [(r.stream, r.t, r.data, r.dir) for r in a] == [(r.stream, r.t, r.data, r.dir) for r in b]
    assert [float(r.ts) for r in a] == [r.ts for r in b]


def test_unknown_suffix_and_bad_file(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match=r"unknown suffix '\.csv'"):
        open_recorder(tmp_path / "x.csv", Emulator(seed=1))
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"ts": 0, "stream": "meta", "t": 0, "data": {}}\nnot json\n')
    with pytest.raises(RecordError, match=r"bad\.jsonl:2"):
        list(read_recording(bad))


def test_close_unsubscribes(tmp_path: Path) -> None:
    emu = Emulator(seed=1)
    rec = open_recorder(tmp_path / "x.jsonl", emu)
    rec.close()
    rec.close()  # idempotent
    assert rec._on_emission not in emu._listeners
    assert rec._on_serial not in emu.serial.taps


def test_the_shipped_foxglove_layout_names_recorded_topics_and_fields() -> None:
    layout = json.loads((Path(__file__).resolve().parents[2] / "examples" / "foxglove-layout.json").read_text())
    paths = [p["value"] for cfg in layout["configById"].values() for p in cfg.get("paths", [])]
    paths += [cfg[k] for cfg in layout["configById"].values() for k in ("topicToRender", "topicPath") if k in cfg]
    assert paths
    for path in paths:
        topic, _, fld = path.partition(".")
        assert topic in MCAP_CHANNELS, path
        if fld:
            assert fld in MCAP_CHANNELS[topic][1]["properties"], path

    def panels(node: object) -> list[str]:
        if isinstance(node, str):
            return [node]
        assert isinstance(node, dict)
        return panels(node["first"]) + panels(node["second"])

    assert sorted(panels(layout["layout"])) == sorted(layout["configById"])
    # the live view: the 3D panel draws the scene, the publish panel sends on the command topic
    from esp32emu.foxglove_topics import COMMAND_TOPIC

    configs = layout["configById"]
    assert set(configs["3D!scene"]["topics"]) == {"/esp32emu/scene"} <= set(MCAP_CHANNELS)
    assert configs["Publish!command"]["topicName"] == COMMAND_TOPIC


def _record_an_estop(path: Path) -> None:
    """Arm, then an e-stop: one extra motor frame marked "cut"."""
    emu = Emulator(clock=VirtualClock(), seed=3)
    with open_recorder(path, emu):
        emu.run_for(1.5)
        emu.feed(b"H\nA\n")
        emu.run_for(0.6)
        emu.feed(b"E\n")
        emu.run_for(0.1)


def test_every_mcap_message_matches_its_schema_ts_and_cut_included(tmp_path: Path) -> None:
    """Each body's keys are properties of its topic's schema with the declared JSON type; the
    telemetry and motor schemas are the field tables', with the emulator time ``ts``."""
    from mcap.reader import make_reader

    from esp32emu import fields
    from esp32emu.topics import LOG_TOPIC, SCENE_TOPIC, TF_TOPIC, channels

    path = tmp_path / "cut.mcap"
    _record_an_estop(path)
    schemas = {c.topic: c.schema["properties"] for c in channels()}
    assert tuple(schemas["/esp32emu/telemetry"]) == ("ts", *fields.TELEMETRY_KEYS)
    assert tuple(schemas["/esp32emu/motor"]) == ("ts", *fields.MOTOR_FRAME_KEYS)
    json_type = {int: "integer", float: "number", str: "string", bool: "boolean", dict: "object", list: "array"}
    seen: Counter[str] = Counter()
    with path.open("rb") as f:
        for _schema, channel, msg in make_reader(f).iter_messages():
            body = json.loads(msg.data)
            props = schemas[channel.topic]
            if channel.topic not in ("/esp32emu/meta", LOG_TOPIC, SCENE_TOPIC, TF_TOPIC):  # Foxglove's own shapes
                assert "ts" in body and "t" in body, channel.topic
            for key, value in body.items():
                if key not in props:  # only meta's free-form extras, and events' extra fields
                    assert channel.topic in ("/esp32emu/meta", "/esp32emu/events"), (channel.topic, key)
                    continue
                want = props[key]["type"]
                got = json_type[type(value)]
                assert got == want or (want == "number" and got == "integer"), (channel.topic, key, value)
            seen[channel.topic] += 1
            seen["cut"] += body.get("cut") is True
    assert seen["cut"] == 1
    assert seen["/esp32emu/telemetry"] > 100


def test_a_recorded_cut_frame_reads_back_with_cut(tmp_path: Path) -> None:
    path = tmp_path / "cut.jsonl"
    _record_an_estop(path)
    motor = [r.data for r in read_recording(path) if r.stream == "motor"]
    assert [d for d in motor if "cut" in d] == [{"l": 0, "r": 0, "cut": True}]
