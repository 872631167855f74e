"""The reference in docs/ matches the code's catalogues, so it cannot drift.

Adding a telemetry or motor frame field without its meaning and unit (``esp32emu/fields.py``),
or an event, ``why`` value, fault, profile key or control request without documenting it
(``esp32emu/reference.py``, the catalogue's own doc strings) fails here, and so
does a generated table in ``docs/`` that is out of date (fix: ``python -m esp32emu.docgen``).
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

import pytest

from esp32emu import Emulator, config, docgen, faults, fields
from esp32emu.argspec import ArgSpec
from esp32emu.commands import COMMANDS, Command
from esp32emu.firmware import dialect

ROOT = Path(__file__).resolve().parents[2]
DOCS = sorted((ROOT / "docs").glob("*.md"))


def test_every_name_in_the_code_is_documented() -> None:
    assert docgen.problems() == []


@pytest.mark.parametrize("path", DOCS, ids=lambda p: p.name)
def test_generated_tables_are_up_to_date(path: Path) -> None:
    text = path.read_text()
    assert docgen.update_text(text) == text, f"{path.name} is stale: run python -m esp32emu.docgen"


def test_the_board_sends_exactly_the_catalogued_telemetry_fields() -> None:
    emu = Emulator(seed=1)
    emu.run_for(1.5)
    tel = emu.board.telemetry()
    assert tuple(tel) == fields.TELEMETRY_KEYS == dialect.TELEMETRY_FIELDS
    for f in fields.TELEMETRY:
        assert type(tel[f.key]) is f.type, f.key
        if f.digits is not None:
            assert tel[f.key] == round(tel[f.key], f.digits), f.key


def test_the_board_sends_the_catalogued_motor_frame_fields_in_order() -> None:
    emu = Emulator(seed=1)
    emu.run_for(1.5)
    emu.feed(b"A\n")
    emu.run_for(1.0)
    emu.feed(b"E\n")  # an e-stop cuts at once: the extra frame marked "cut"
    emu.run_for(0.1)
    frames = [e.data for e in emu.outputs if e.kind == "motor"]
    assert any("cut" in d for d in frames)
    for data in frames:
        assert tuple(data) == tuple(k for k in fields.MOTOR_FRAME_KEYS if k in data)
        assert {"t", "l", "r"} <= set(data)
        for f in fields.MOTOR_FRAME:
            if f.key in data:
                assert type(data[f.key]) is f.type, f.key


def test_every_generated_block_is_in_some_document() -> None:
    used = {m for p in DOCS for m in re.findall(r"<!-- BEGIN generated: (\w+) -->", p.read_text())}
    assert used == set(docgen.BLOCKS)


# --------------------------------------------------------------- the check really checks
def _stale_docs() -> list[str]:
    return [p.name for p in DOCS if docgen.update_text(p.read_text()) != p.read_text()]


def test_a_new_telemetry_field_without_docs_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(docgen, "TELEMETRY", (*fields.TELEMETRY, fields.Field("temp", float, "", "")))
    assert "telemetry field 'temp' has no meaning or unit (esp32emu/fields.py)" in docgen.problems()
    assert "protocol.md" in _stale_docs()


def test_a_new_motor_frame_field_shows_in_the_docs_table(monkeypatch: pytest.MonkeyPatch) -> None:
    extra = fields.Field("brake", bool, "true / false", "both wheels shorted")
    monkeypatch.setattr(docgen, "MOTOR_FRAME", (*fields.MOTOR_FRAME, extra))
    assert docgen.problems() == []
    assert "| `brake` | both wheels shorted | true / false | boolean | - |" in docgen.render("motor_frame")
    assert _stale_docs() == ["protocol.md"]


def test_a_new_fault_without_docs_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    extra = faults.FaultSpec("wheel_slip", "", (ArgSpec("mu", "number", "", lo=0.0, hi=1.0, default=0.1),))
    monkeypatch.setattr(docgen, "FAULTS", {**faults.FAULTS, "wheel_slip": extra})
    assert "fault 'wheel_slip' has no doc" in docgen.problems()
    assert "fault wheel_slip parameter 'mu' has no doc" in docgen.problems()
    assert "faults.md" in _stale_docs()


def test_a_documented_new_fault_still_needs_the_tables_regenerated(monkeypatch: pytest.MonkeyPatch) -> None:
    mu = ArgSpec("mu", "number", "grip", lo=0.0, hi=1.0, default=0.1)
    extra = faults.FaultSpec("wheel_slip", "tyres slip", (mu,))
    monkeypatch.setattr(docgen, "FAULTS", {**faults.FAULTS, "wheel_slip": extra})
    assert docgen.problems() == []
    assert _stale_docs() == ["faults.md"]


def test_a_new_profile_key_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclasses.dataclass(frozen=True)
    class Wider(config.MotorConfig):  # type: ignore[misc]
        deadband: int = dataclasses.field(default=0)

    monkeypatch.setattr(docgen, "SECTIONS", {**config.SECTIONS, "motor": Wider})
    assert "profile key motor.deadband has no doc" in docgen.problems()
    assert "profiles.md" in _stale_docs()


def test_every_realistic_world_key_is_in_physical_md_with_its_unit_range_and_source() -> None:
    text = (ROOT / "docs" / "physical.md").read_text()
    block = text[text.index("<!-- BEGIN generated: world -->") : text.index("<!-- END generated: world -->")]
    keys = [
        (section, f)
        for section, cls in config.SECTIONS.items()
        for f in dataclasses.fields(cls)
        if "source" in f.metadata
    ]
    assert len(keys) >= 20  # the ESC, floor, pack, IMU and odometry keys
    for section, f in keys:
        row = next((line for line in block.splitlines() if line.startswith(f"| `{section}.{f.name}` |")), None)
        assert row is not None, f"{section}.{f.name} is not in physical.md's table"
        assert f.metadata["unit"] in row and f.metadata["source"] in row


def test_a_world_key_without_a_source_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    @dataclasses.dataclass(frozen=True)
    class Unsourced(config.FloorConfig):  # type: ignore[misc]
        ice: float = dataclasses.field(default=0.0, metadata={"range": (0.0, 1.0), "doc": "ice", "unit": "-"})

    monkeypatch.setattr(docgen, "SECTIONS", {**config.SECTIONS, "floor": Unsourced})
    assert "realistic-world key floor.ice needs both a unit and a source (esp32emu/config.py)" in docgen.problems()


def test_a_new_why_value_in_the_firmware_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    found = docgen.code_why_values()
    found["disarmed"] = found["disarmed"] | {"overheat"}
    monkeypatch.setattr(docgen, "code_why_values", lambda: found)
    assert "disarmed why 'overheat' is not documented (esp32emu/reference.py)" in docgen.problems()


def test_the_why_scan_sees_the_firmware() -> None:
    found = docgen.code_why_values()
    assert {"cmd", "estop", "tilt", "imu_fault", "rc_failsafe", "rc_switch", "jetson_timeout", "reset"} <= found[
        "disarmed"
    ]
    assert {"rc_required", "already_armed", "uncalibrated", "tilt"} <= found["arm_refused"]


def test_a_new_control_request_fails(monkeypatch: pytest.MonkeyPatch) -> None:
    teleport = Command("teleport", "", (ArgSpec("where", "text", ""),))
    monkeypatch.setitem(COMMANDS, "teleport", teleport)  # the core's catalogue: the docs read it
    found = docgen.problems()
    assert "control request 'teleport' has no help (esp32emu/commands.py)" in found
    assert "control request teleport field 'where' has no help" in found


def test_docgen_check_exits_1_on_stale_docs(tmp_path: Path) -> None:
    (tmp_path / "x.md").write_text("<!-- BEGIN generated: faults -->\nold\n<!-- END generated: faults -->\n")
    assert docgen.main(["--check", "--docs", str(tmp_path)]) == 1
    assert "old" in (tmp_path / "x.md").read_text()  # --check changes nothing
    assert docgen.main(["--docs", str(tmp_path)]) == 0
    assert "`imu_nan`" in (tmp_path / "x.md").read_text()
    assert docgen.main(["--check", "--docs", str(tmp_path)]) == 0


# --------------------------------------------------------------- what users can read
def test_user_docs_cite_only_what_ships() -> None:
    for path in [ROOT / "README.md", *DOCS]:
        text = path.read_text()
        for banned in ("SPEC.md", "AUTONOMOUS_ARMING", "SPEC §", "/work/shared"):
            assert banned not in text, f"{path.name} cites {banned!r}"


def test_readme_links_to_every_reference_document() -> None:
    readme = (ROOT / "README.md").read_text()
    for path in DOCS:
        if path.name != "README.md":
            assert f"docs/{path.name}" in readme, path.name
    for target in re.findall(r"\]\((docs/[^)#]+)", readme):
        assert (ROOT / target).exists(), target


def test_the_field_tables_give_meaning_unit_and_a_wire_type_for_every_field() -> None:
    for f in (*fields.TELEMETRY, *fields.MOTOR_FRAME):
        assert f.meaning and f.unit, f.key
        assert f.json_type in ("integer", "number", "string", "boolean"), f.key
        assert (f.digits is not None) == (f.type is float), f.key  # every float reading is rounded


def test_the_readme_test_command_is_the_one_ci_runs() -> None:
    readme = (ROOT / "README.md").read_text()
    ci = (ROOT / ".ci" / "run").read_text()
    quoted = re.search(r"runs the test command:\n\n```sh\n(.+)\n```", readme)
    assert quoted, "README.md no longer quotes the test command .ci/run runs"
    command = quoted.group(1).strip()
    ran = re.search(rf"^{re.escape(command)}( \|\| .+)?$", ci, re.MULTILINE)  # a command line of its own
    assert ran, f".ci/run does not run README's test command {command!r}"


def test_the_serial_stream_directions_are_the_ones_the_port_reports() -> None:
    """The ``dir`` values docs/control.md lists for the ``serial`` stream are exactly those the
    port's taps (what the control server streams and recordings store) carry."""
    row = next(
        line for line in (ROOT / "docs" / "control.md").read_text().splitlines() if line.startswith("| `serial` |")
    )
    documented = set(re.findall(r'"(\w+)"', row[row.index('"dir":') + 6 : row.index(',"data"')]))
    emu = Emulator(seed=1)
    seen: set[str] = set()
    emu.serial.taps.append(lambda direction, data: seen.add(direction))
    emu.serial.attach(lambda data: None, probe=lambda: 115200)
    emu.feed(b"H\n")
    emu.run_for(0.1)
    assert seen == documented == {"in", "out"}


def _state_table_rows() -> dict[str, str]:
    """Each name in the key column of docs/control.md's ``ctl state`` table, with its row."""
    text = (ROOT / "docs" / "control.md").read_text()
    section = text[text.index("## The state snapshot") :]
    section = section[: section.index("\n## ", 1)]
    rows: dict[str, str] = {}
    for line in section.splitlines():
        if line.startswith("| `"):
            rows.update((key, line) for key in re.findall(r"`(\w+)`", line.split("|")[1]))
    return rows


def _daemon_state(tmp_path: Path) -> dict[str, object]:
    """``ctl state`` as a daemon answers it: the emulator's snapshot, its control server's section
    and its live Foxglove server's (``--foxglove``, on a free loopback port)."""
    from esp32emu import MonotonicClock
    from esp32emu.control.server import ControlServer
    from esp32emu.foxglove_live import FoxgloveLive
    from esp32emu.runtime import Loop

    emu = Emulator(seed=1, clock=MonotonicClock())
    loop = Loop(emu)
    server = ControlServer(emu, loop, str(tmp_path / "c.sock"))
    server.start()
    live = FoxgloveLive(emu, loop, "127.0.0.1", 0)
    live.start()
    try:
        return emu.state()
    finally:
        live.close()
        server.close()
        loop.close()


def test_every_state_key_is_in_the_state_table(tmp_path: Path) -> None:
    """``ctl state`` carries the telemetry fields (protocol.md) and exactly what control.md lists."""
    state = _daemon_state(tmp_path)
    beside_telemetry = set(state) - set(dialect.TELEMETRY_FIELDS)
    rows = _state_table_rows()
    documented = set(rows)
    assert beside_telemetry - documented == set(), "ctl state keys missing from docs/control.md"
    assert documented - beside_telemetry == set(), "docs/control.md lists keys ctl state does not carry"
    for section in ("control", "foxglove"):
        fields = state[section]
        assert isinstance(fields, dict)
        for field in fields:
            assert f"`{field}`" in rows[section], f"state {section}.{field} is not described in docs/control.md"


def test_foxglove_md_lists_every_topic_and_the_servers_limits() -> None:
    from esp32emu import foxglove_live
    from esp32emu.foxglove_topics import CHANNELS, COMMAND_TOPIC

    text = " ".join((ROOT / "docs" / "foxglove.md").read_text().split())
    table = text[text.index("## Topics") : text.index("## Commands from Foxglove")]
    for topic, (schema, _) in CHANNELS.items():
        assert f"`{topic}`" in table and f"`{schema}`" in table, f"{topic} ({schema}) is not in docs/foxglove.md"
    assert f"on `{COMMAND_TOPIC}`" in text
    assert f"backlog of {foxglove_live.BACKLOG} messages" in text
    assert f"At most {foxglove_live.MAX_WAITING_COMMANDS} commands wait" in text
    assert foxglove_live.MAX_COMMAND_BYTES == 1 << 20 and "longer than 1 MiB" in text
    assert f"`{foxglove_live.DEFAULT_HOST}`" in text and f"127.0.0.1:{foxglove_live.DEFAULT_PORT}" in text


def test_tui_md_says_how_many_event_lines_the_dashboard_keeps() -> None:
    from esp32emu.tui.model import LOG_LEN

    text = " ".join((ROOT / "docs" / "tui.md").read_text().split())
    assert f"The last {LOG_LEN} lines are kept." in text


def test_the_files_states_and_the_stop_message_are_documented() -> None:
    from esp32emu.served_files import FILE_STATES, STOPPED_ACTION

    text = (ROOT / "docs" / "control.md").read_text()
    row = next(line for line in text.splitlines() if line.startswith("| `files` |"))
    assert [s for s in FILE_STATES if f"`{s}`" not in row] == []
    assert f'"action":"{STOPPED_ACTION}"' in text.split("## Write errors", 1)[1]


def test_every_esp32emu_url_key_is_in_the_python_api_table() -> None:
    from esp32emu.urlhandler.url import URL_KEYS

    rows = re.findall(r"^\| `(\w+)` \|", (ROOT / "docs" / "python-api.md").read_text(), re.M)
    assert set(URL_KEYS) <= set(rows), sorted(set(URL_KEYS) - set(rows))
