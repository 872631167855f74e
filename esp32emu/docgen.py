"""Generate the reference tables of ``docs/`` from the code's own catalogues.

``python -m esp32emu.docgen`` rewrites every block between ``<!-- BEGIN generated: NAME -->``
and ``<!-- END generated: NAME -->`` in ``docs/*.md``; ``--check`` only reports blocks that are
out of date and names missing documentation (exit 1). The test suite runs the check, so adding
a telemetry or motor frame field, an event, a ``why`` value, a fault, a profile key or a control request
without documenting it fails the build.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from esp32emu import reference as ref
from esp32emu.config import SECTIONS
from esp32emu.control.actions import ACTIONS
from esp32emu.faults import FAULTS
from esp32emu.fields import MOTOR_FRAME, TELEMETRY, Field
from esp32emu.firmware.dialect import EVENT_FIELDS
from esp32emu.firmware.protocol import ERR_REASONS
from esp32emu.streams import SUBSCRIBABLE

__all__ = ["BLOCKS", "DOCS_DIR", "code_why_values", "main", "problems", "render", "update_text"]

#: The docs directory of a source checkout.
DOCS_DIR = Path(__file__).resolve().parent.parent / "docs"

_BLOCK_RE = re.compile(
    r"(<!-- BEGIN generated: (?P<name>[a-z_]+) -->\n)(?P<body>.*?)(<!-- END generated: (?P=name) -->)", re.S
)


def _cell(text: object) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _table(head: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def _commands() -> str:
    return _table(["line", "what the board does"], [(f"`{k}`", v) for k, v in ref.COMMAND_DOCS.items()])


def _field_table(fields: Sequence[Field]) -> str:
    rows = [(f"`{f.key}`", f.meaning or "UNDOCUMENTED", f.unit, f.json_type, f.rounding) for f in fields]
    return _table(["key", "meaning", "unit / values", "type", "rounding"], rows)


def _telemetry() -> str:
    return _field_table(TELEMETRY)


def _motor_frame() -> str:
    return _field_table(MOTOR_FRAME)


def _replay_tolerances() -> str:
    rows = [(f"`{f.key}`", "equal" if f.tolerance == 0 else f"±{f.tolerance:g} {f.unit}") for f in TELEMETRY
            if f.tolerance is not None]  # fmt: skip
    return _table(["field", "default tolerance"], rows)


def _events() -> str:
    rows = []
    for name, fields in EVENT_FIELDS.items():
        extra = ", ".join(f"`{f}`" for f in fields if f != "ev") or "-"
        rows.append((f"`{name}`", extra, ref.EVENT_DOCS.get(name, "UNDOCUMENTED")))
    return _table(["ev", "fields", "sent when"], rows)


def _whys() -> str:
    out = []
    for event, whys in ref.WHY_DOCS.items():
        out.append(f"**`{event}`**\n\n")
        out.append(_table(["why", "meaning"], [(f"`{w}`", m) for w, m in whys.items()]))
        out.append("\n")
    return "".join(out).rstrip("\n") + "\n"


def _srcs() -> str:
    return _table(["src", "meaning"], [(f"`{k}`", v) for k, v in ref.SRC_DOCS.items()])


def _states() -> str:
    return _table(["st", "meaning"], [(f"`{k}`", v) for k, v in ref.STATE_DOCS.items()])


def _faults() -> str:
    rows = []
    for f in FAULTS.values():
        params = "; ".join(f"`{p.name}` = {p.default!r} ({p.allowed()}): {p.doc}" for p in f.params) or "-"
        rows.append((f"`{f.name}`", f.doc + (" (momentary)" if f.momentary else ""), params))
    return _table(["fault", "effect", "parameters: default (allowed): meaning"], rows)


def _profile() -> str:
    out = []
    for section, cls in SECTIONS.items():
        doc = (cls.__doc__ or "").strip().splitlines()[0]
        out.append(f"### `[{section}]`\n\n{_strip_spec(doc)}\n\n")
        rows = []
        for f in dataclasses.fields(cls):
            meta = f.metadata
            if "range" in meta:
                lo, hi = meta["range"]
                allowed = f"{_num(lo)} to {_num(hi)}"
            elif "choices" in meta:
                allowed = ", ".join(f"`{c}`" for c in meta["choices"])
            elif f.type in ("bool", bool):
                allowed = "true, false"
            elif "max_chars" in meta:
                allowed = f"text: one line, printable ASCII, at most {meta['max_chars']} characters"
            else:
                allowed = "text"
            default = f.default
            shown = _toml(default)
            rows.append((f"`{section}.{f.name}`", shown, allowed, meta.get("doc", "UNDOCUMENTED")))
        out.append(_table(["key", "default", "allowed", "meaning"], rows))
        out.append("\n")
    return "".join(out).rstrip("\n") + "\n"


def _world() -> str:
    """Every realistic-world key: its default (the effect off), unit, range, the ``realistic``
    profile's value and where that value comes from."""
    from esp32emu.profile import load_profile

    realistic = load_profile("realistic")
    rows = []
    for section, cls in SECTIONS.items():
        for f in dataclasses.fields(cls):
            meta = f.metadata
            if "source" not in meta:
                continue
            if "range" in meta:
                lo, hi = meta["range"]
                allowed = f"{_num(lo)} to {_num(hi)}"
            else:
                allowed = ", ".join(f"`{c}`" for c in meta["choices"])
            value = getattr(getattr(realistic, section), f.name)
            rows.append(
                (f"`{section}.{f.name}`", _toml(f.default), meta["unit"], allowed, _toml(value), meta["source"])
            )
    return _table(["key", "default", "unit", "range", "`realistic`", "source"], rows)


def _num(x: float) -> str:
    return str(int(x)) if float(x).is_integer() and abs(x) < 1e15 else repr(x)


def _toml(value: object) -> str:
    """A default as it would be written in a profile file."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return '"' + value.encode("unicode_escape").decode() + '"'
    return repr(value)


def _strip_spec(text: str) -> str:
    """Section docstrings cite the behaviour contract by section number; users do not have it."""
    return re.sub(r"\s*\(SPEC [^)]*\)", "", text)


def _control() -> str:
    rows = [
        (f"`{a.name}`", ", ".join(arg.describe() for arg in a.args), a.reply, a.help or "UNDOCUMENTED")
        for a in ACTIONS.values()
    ]
    return _table(["cmd", "request fields", "reply fields (besides `ok`)", "what it does"], rows)


def _streams() -> str:
    shapes = {
        "telemetry": '`{"type":"telemetry","t":MS,"data":{...telemetry...}}`',
        "event": '`{"type":"event","t":MS,"data":{"ev":...}}`, and `{"type":"text",...}` for banner lines',
        "motor": '`{"type":"motor","t":MS,"l":L,"r":R}` (`"cut":true` on an immediate cut)',
        "serial": '`{"type":"serial","t":MS,"dir":"in"|"out","data":"..."}`: `in` what a client wrote, '
        "`out` what the board sent (latin-1 text of the bytes)",
        "control": '`{"type":"control","t":MS,"data":{"action":...}}`: faults, RC, supports, resets, '
        "and `file_stopped` when a file the daemon writes stops (see Write errors)",
    }
    return _table(["stream", "message"], [(f"`{s}`", shapes.get(s, "UNDOCUMENTED")) for s in SUBSCRIBABLE])


def _tui_keys() -> str:
    from esp32emu.tui.keys import BINDINGS

    names = {" ": "Space", "arrows": "arrow keys", "tab": "Tab"}
    rows = []
    for b in BINDINGS:
        if b.fault is not None:
            params = " ".join(f"{k}={v}" for k, v in b.params)
            what = f"toggle fault `{b.fault}`" + (f" ({params})" if params else "")
            if b.fault == "motor_dead":
                what = "fault `motor_dead`: each press steps left, right, both, off"
            elif FAULTS[b.fault].momentary:
                what = f"fault `{b.fault}` (momentary: fires each press)"
        else:
            what = b.label
        rows.append((f"`{names.get(b.key, b.key)}`", b.group, what))
    return _table(["key", "group", "what it does"], rows)


#: Block name -> renderer.
BLOCKS: dict[str, Callable[[], str]] = {
    "commands": _commands,
    "telemetry": _telemetry,
    "motor_frame": _motor_frame,
    "replay_tolerances": _replay_tolerances,
    "events": _events,
    "whys": _whys,
    "srcs": _srcs,
    "states": _states,
    "faults": _faults,
    "profile": _profile,
    "world": _world,
    "control": _control,
    "streams": _streams,
    "tui_keys": _tui_keys,
}


def render(name: str) -> str:
    return BLOCKS[name]()


def code_why_values() -> dict[str, set[str]]:
    """The ``why`` values the firmware source can emit, found by reading it (event -> values)."""
    fw = Path(__file__).resolve().parent / "firmware"
    safety = (fw / "safety.py").read_text()
    board = (fw / "board.py").read_text()
    disarm = set(re.findall(r"\.disarm\(\"(\w+)\"\)", safety + board))
    conditions = set(re.findall(r"return \"(\w+)\"", safety))
    refused = set(re.findall(r"refuse_arm\(\"\w+\", \"(\w+)\"\)", board))
    refused |= set(re.findall(r"\"why\": \"(\w+)\"", safety))
    return {
        "disarmed": disarm,
        "arm_aborted": disarm | conditions,
        "arm_refused": refused | conditions,
        "err": set(ERR_REASONS),
    }


def problems() -> list[str]:
    """Names the code has and the reference does not (or the other way round)."""
    out: list[str] = []

    def compare(what: str, code: Sequence[str] | set[str], docs: dict[str, Any]) -> None:
        for name in sorted(set(code) - set(docs)):
            out.append(f"{what} {name!r} is not documented (esp32emu/reference.py)")
        for name in sorted(set(docs) - set(code)):
            out.append(f"{what} {name!r} is documented but does not exist")

    for kind, fields in (("telemetry", TELEMETRY), ("motor frame", MOTOR_FRAME)):
        out += [f"{kind} field {f.key!r} has no meaning or unit (esp32emu/fields.py)"
                for f in fields if not (f.meaning and f.unit)]  # fmt: skip
    compare("event", list(EVENT_FIELDS), ref.EVENT_DOCS)
    for action in ACTIONS.values():
        if not action.help:
            out.append(f"control request {action.name!r} has no help (esp32emu/commands.py)")
        out += [f"control request {action.name} field {arg.name!r} has no help" for arg in action.args if not arg.doc]
    for event, values in code_why_values().items():
        compare(f"{event} why", values, ref.WHY_DOCS.get(event, {}))
    for f in FAULTS.values():
        if not f.doc:
            out.append(f"fault {f.name!r} has no doc")
        out += [f"fault {f.name} parameter {p.name!r} has no doc" for p in f.params if not p.doc]
    for section, cls in SECTIONS.items():
        out += [
            f"profile key {section}.{f.name} has no doc" for f in dataclasses.fields(cls) if not f.metadata.get("doc")
        ]
        out += [
            f"realistic-world key {section}.{f.name} needs both a unit and a source (esp32emu/config.py)"
            for f in dataclasses.fields(cls)
            if ("unit" in f.metadata) != ("source" in f.metadata)
        ]
    return out


def update_text(text: str) -> str:
    """``text`` with every generated block re-rendered."""

    def sub(m: re.Match[str]) -> str:
        name = m["name"]
        if name not in BLOCKS:
            raise KeyError(f"unknown generated block {name!r}")
        return m.group(1) + render(name) + m.group(4)

    return _BLOCK_RE.sub(sub, text)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m esp32emu.docgen", description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true", help="report stale blocks and missing docs; change nothing")
    p.add_argument("--docs", type=Path, default=DOCS_DIR, help="docs directory (default: %(default)s)")
    args = p.parse_args(argv)
    bad = problems()
    for msg in bad:
        print(f"docgen: {msg}", file=sys.stderr)
    stale = []
    for path in sorted(args.docs.glob("*.md")):
        text = path.read_text()
        new = update_text(text)
        if new != text:
            stale.append(path)
            if not args.check:
                path.write_text(new)
    for path in stale:
        print(f"docgen: {'stale' if args.check else 'updated'}: {path}", file=sys.stderr)
    return 1 if bad or (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
