"""Board <-> Jetson wire dialects (SPEC §4): how output lines look, which command words count.

The firmware decides *what* to say and *when*; a dialect decides how it looks on the wire.
The default :class:`JsonDialect` prints one compact JSON object per line. A profile can swap
in a :class:`TemplateDialect` (``telemetry.dialect = "template"`` plus a ``[dialect]`` table)
so a team whose real firmware prints another format can run its client unmodified:

```toml
[dialect]
eol = "\\r\\n"                       # line ending of output lines (default "\\n")
unlisted = "drop"                    # events without a template: "drop" or "json"
telemetry = "T,{t},{st},{p:.2f},{bat:.2f}"

[dialect.events]
armed = "ARMED,{src}"
err = "ERR,{why}"

[dialect.commands]                   # extra command words -> the SPEC §3 command they mean
ARM = "A"
DRIVE = "C"                          # "DRIVE 250,-40" (or "DRIVE,250,-40") means "C250,-40"
```

Templates are data, never code: they are checked at profile load with
``string.Formatter().parse`` (only plain field names from the line kind's catalogue, no
attribute or index access, no nested fields; the format spec is tried on a sample value), and
formatted with ``str.format_map`` on a plain dict. Field widths and precisions are bounded
(:data:`MAX_FIELD_WIDTH`, :data:`MAX_PRECISION`) and so is a template's length, so a typo like
``{t:>100000000}`` cannot make every line hundreds of megabytes. An unknown field or event raises a
:class:`~esp32emu.errors.ProfileError` naming it. A reading the firmware has not got (a
non-finite pitch is ``None`` in telemetry) formats as ``nan``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable
from typing import Any, Protocol

from esp32emu.errors import ProfileError
from esp32emu.fields import TELEMETRY, TELEMETRY_KEYS
from esp32emu.firmware.protocol import Command, DecodeError, LineDecoder

__all__ = [
    "COMMAND_LETTERS",
    "EVENT_FIELDS",
    "TELEMETRY_FIELDS",
    "AliasDecoder",
    "Dialect",
    "JsonDialect",
    "TemplateDialect",
    "make_dialect",
    "validate_dialect_table",
]

#: Telemetry keys in wire order (an interface: clients parse these names).
TELEMETRY_FIELDS = TELEMETRY_KEYS

#: A representative value of each telemetry field, to try format specs on at load.
_TELEMETRY_SAMPLE: dict[str, Any] = {f.key: f.sample for f in TELEMETRY}

#: Every event of SPEC §4 and the fields it carries (all strings).
EVENT_FIELDS: dict[str, tuple[str, ...]] = {
    "boot": ("ev", "fw", "profile"),
    "ready": ("ev",),
    "arming": ("ev", "src"),
    "armed": ("ev", "src"),
    "arm_refused": ("ev", "src", "why"),
    "arm_aborted": ("ev", "why"),
    "disarmed": ("ev", "why"),
    "estop": ("ev", "src"),
    "estop_cleared": ("ev", "src"),
    "jetson": ("ev", "link"),
    "rc": ("ev", "link"),
    "err": ("ev", "why"),
}

#: The SPEC §3 commands an alias may stand for.
COMMAND_LETTERS = ("A", "D", "E", "Z", "H", "C")

_NAME_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_KEYS = ("eol", "unlisted", "telemetry", "events", "commands")
_EOLS = ("\n", "\r\n")
_UNLISTED = ("drop", "json")
_ARG_SEPARATORS = b" ,:=\t"
#: Widest field a template may pad to, most digits it may print after the point, longest template.
MAX_FIELD_WIDTH = 256
MAX_PRECISION = 32
MAX_TEMPLATE_CHARS = 1024
#: The format-spec mini-language: [[fill]align][sign][z][#][0][width][grouping][.precision][type].
_SPEC_RE = re.compile(r"(?:.?[<>=^])?[-+ ]?z?#?0?(?P<width>\d*)[,_]?(?:\.(?P<precision>\d*))?[a-zA-Z%]?", re.DOTALL)


class Dialect(Protocol):
    """Formats board output lines; every method returns the bytes of one line, or b"" for none."""

    def telemetry(self, fields: dict[str, Any]) -> bytes: ...

    def event(self, event: dict[str, Any]) -> bytes: ...

    def text(self, line: str) -> bytes: ...

    def decoder(self, *, max_line: int, drive_max: int) -> LineDecoder: ...


class JsonDialect:
    """SPEC §4 default: compact JSON objects, ``ev`` first in events."""

    def telemetry(self, fields: dict[str, Any]) -> bytes:
        return _dump(fields)

    def event(self, event: dict[str, Any]) -> bytes:
        return _dump(event)

    def text(self, line: str) -> bytes:
        return line.encode("ascii", "replace") + b"\r\n"

    def decoder(self, *, max_line: int, drive_max: int) -> LineDecoder:
        """The SPEC §3 command decoder."""
        return LineDecoder(max_line=max_line, drive_max=drive_max)


#: One compact encoder for every line (``json.dumps`` would build one per call).
_ENCODER = json.JSONEncoder(separators=(",", ":"), allow_nan=True)

#: A line like every board line, to check the fast encoder against the ordinary one.
_PROBE: dict[str, Any] = {**_TELEMETRY_SAMPLE, "p": -0.0, "r": None, "st": 'é"\\\n', "bat": 1e300, "gz": 2.5e-7}


def _c_encoder() -> Callable[[Any, int], Any] | None:
    """The C encoder that ``JSONEncoder.encode`` builds for each call, built once.

    ``encode`` runs two Python frames and builds a C encoder for each line (a fifth of a
    line's JSON cost at 50 Hz). Its constructor is the interpreter's own (``json.encoder``
    calls it with these arguments on every Python from 3.10 to 3.13), so it is used only if it
    exists and encodes a probe line exactly as ``encode`` does; anything else keeps ``encode``.
    ``markers`` is None: a board line is a flat dict, never a cycle.
    """
    make = getattr(json.encoder, "c_make_encoder", None)
    if make is None:
        return None
    try:
        enc = make(None, _ENCODER.default, json.encoder.encode_basestring_ascii, None, ":", ",", False, False, True)
        if "".join(enc(_PROBE, 0)) != _ENCODER.encode(_PROBE):
            return None
    except Exception:  # any surprise means the ordinary encoder
        return None
    return enc  # type: ignore[no-any-return]


# Pays: a telemetry line costs 41 k instructions through it, 49 k through ``_ENCODER.encode`` (callgrind).
_C_ENCODE = _c_encoder()


def _dump(obj: dict[str, Any]) -> bytes:
    if _C_ENCODE is not None:
        return "".join(_C_ENCODE(obj, 0)).encode("ascii") + b"\n"
    return _ENCODER.encode(obj).encode("ascii") + b"\n"


# ====================================================================== templates
class _Values(dict[str, Any]):
    """format_map mapping: a field an event does not carry formats as empty text."""

    def __missing__(self, key: str) -> str:
        return ""


class _Template:
    """One validated template: the checked format string and a spec-free fallback."""

    def __init__(self, text: str, allowed: tuple[str, ...], sample: dict[str, Any], key: str) -> None:
        self.text = text
        self.fields = _check_template(text, allowed, sample, key)
        self.plain = "".join(
            lit.replace("{", "{{").replace("}", "}}") + ("" if name is None else "{" + name + "}")
            for lit, name, _, _ in _template_parts(text)
        )

    def render(self, values: dict[str, Any]) -> str:
        mapping = _Values((k, float("nan") if v is None else v) for k, v in values.items())
        try:
            return self.text.format_map(mapping)
        except (ValueError, TypeError):
            # a value of an unexpected type at run time: print it plainly, never raise
            return self.plain.format_map(mapping)


# Pays: with string imported at the top, this module's import costs 5.6 M instructions, not 3.0 M (callgrind).
def _template_parts(text: str) -> list[tuple[str, str | None, str | None, str | None]]:
    """``string.Formatter().parse(text)``: (literal, field name, spec, conversion) of each part.

    ``string`` is imported here, by the template dialect alone: the default one never needs it.
    """
    import string

    return list(string.Formatter().parse(text))


def _check_template(text: Any, allowed: tuple[str, ...], sample: dict[str, Any], key: str) -> tuple[str, ...]:
    if not isinstance(text, str):
        raise ProfileError(f"{key} = {text!r}: expected a template string", key=key, value=text)
    if "\n" in text or "\r" in text:
        raise ProfileError(f"{key} = {text!r}: a template is one line (no \\n or \\r)", key=key, value=text)
    if len(text) > MAX_TEMPLATE_CHARS:
        raise ProfileError(
            f"{key}: template of {len(text)} characters, allowed at most {MAX_TEMPLATE_CHARS}", key=key, value=text[:80]
        )
    try:
        parts = _template_parts(text)
    except ValueError as exc:
        raise ProfileError(f"{key} = {text!r}: bad template: {exc}", key=key, value=text) from None
    names: list[str] = []
    for _, name, spec, conversion in parts:
        if name is None:
            continue
        if not _NAME_RE.fullmatch(name):
            raise ProfileError(
                f"{key}: field {{{name}}} is not a plain field name (no positions, attributes or indexes)",
                key=key,
                value=name,
            )
        if name not in allowed:
            raise ProfileError(f"{key}: unknown field {{{name}}} (allowed: {', '.join(allowed)})", key=key, value=name)
        if conversion not in (None, "s", "r"):
            raise ProfileError(f"{key}: field {{{name}}}: conversion !{conversion} not allowed", key=key, value=name)
        if spec and ("{" in spec or "}" in spec):
            raise ProfileError(f"{key}: field {{{name}}}: nested fields in a format spec", key=key, value=name)
        if spec:
            _check_spec_size(key, name, spec)
        names.append(name)
    try:
        text.format_map(_Values(sample))
    except (ValueError, TypeError) as exc:
        raise ProfileError(
            f"{key} = {text!r}: format spec does not fit the field: {exc}", key=key, value=text
        ) from None
    return tuple(names)


def _check_spec_size(key: str, name: str, spec: str) -> None:
    """Refuse a width or precision that would make each line huge (checked before any formatting)."""
    m = _SPEC_RE.fullmatch(spec)
    if m is None:  # not a valid spec (the trial format below says why); still never try a huge one
        if re.search(r"\d{4,}", spec):
            raise ProfileError(f"{key}: field {{{name}:{spec}}}: number too large in format spec", key=key, value=spec)
        return
    for part, limit in (("width", MAX_FIELD_WIDTH), ("precision", MAX_PRECISION)):
        digits = m.group(part)
        if digits and (len(digits) > 6 or int(digits) > limit):
            raise ProfileError(
                f"{key}: field {{{name}:{spec}}}: {part} {digits}: allowed 0 to {limit}", key=key, value=spec
            )


def _check_commands(table: Any) -> dict[str, str]:
    if not isinstance(table, dict):
        raise ProfileError(f"[dialect.commands] must be a table, got {table!r}", key="dialect.commands", value=table)
    out: dict[str, str] = {}
    for word, letter in table.items():
        key = f"dialect.commands.{word}"
        if not word or len(word) > 32 or word != word.strip() or any(not 0x20 < ord(c) < 0x7F for c in word):
            raise ProfileError(
                f"{key}: a command word is 1-32 printable ASCII characters, no spaces", key=key, value=word
            )
        if letter not in COMMAND_LETTERS:
            raise ProfileError(
                f"{key} = {letter!r}: must name a command: {', '.join(COMMAND_LETTERS)}",
                key=key,
                value=letter,
            )
        out[word] = letter
    return out


def validate_dialect_table(table: Any) -> dict[str, Any]:
    """Check a profile's ``[dialect]`` table; returns it normalised (plain data, JSON-able).

    Raises:
        ProfileError: naming the key and the offending field, event or value.
    """
    if not isinstance(table, dict):
        raise ProfileError(f"[dialect] must be a table, got {table!r}", key="dialect", value=table)
    for key in table:
        if key not in _KEYS:
            raise ProfileError(
                f"unknown key dialect.{key} (allowed in [dialect]: {', '.join(_KEYS)})",
                key=f"dialect.{key}",
                value=key,
            )
    eol = table.get("eol", "\n")
    if eol not in _EOLS:
        raise ProfileError(f"dialect.eol = {eol!r}: allowed values are '\\n', '\\r\\n'", key="dialect.eol", value=eol)
    unlisted = table.get("unlisted", "drop")
    if unlisted not in _UNLISTED:
        raise ProfileError(
            f"dialect.unlisted = {unlisted!r}: allowed values are {', '.join(_UNLISTED)}",
            key="dialect.unlisted",
            value=unlisted,
        )
    out: dict[str, Any] = {"eol": eol, "unlisted": unlisted, "telemetry": None, "events": {}, "commands": {}}
    if table.get("telemetry") is not None:
        _check_template(table["telemetry"], TELEMETRY_FIELDS, _TELEMETRY_SAMPLE, "dialect.telemetry")
        out["telemetry"] = table["telemetry"]
    events = table.get("events", {})
    if not isinstance(events, dict):
        raise ProfileError(f"[dialect.events] must be a table, got {events!r}", key="dialect.events", value=events)
    for name, text in events.items():
        key = f"dialect.events.{name}"
        if name not in EVENT_FIELDS:
            raise ProfileError(f"{key}: unknown event {name!r} (known: {', '.join(EVENT_FIELDS)})", key=key, value=name)
        fields = EVENT_FIELDS[name]
        _check_template(text, fields, dict.fromkeys(fields, name), key)
        out["events"][name] = text
    out["commands"] = _check_commands(table.get("commands", {}))
    return out


class TemplateDialect:
    """Output from per-line-kind templates, input through an optional command alias table.

    Args:
        spec: a table already checked by :func:`validate_dialect_table`.
    """

    def __init__(self, spec: dict[str, Any]) -> None:
        spec = validate_dialect_table(spec)  # cheap, and makes direct construction safe
        self._eol: str = spec["eol"]
        self._json_unlisted = spec["unlisted"] == "json"
        tel = spec["telemetry"]
        self._telemetry = None if tel is None else _Template(tel, TELEMETRY_FIELDS, _TELEMETRY_SAMPLE, "telemetry")
        self._events = {
            name: _Template(text, EVENT_FIELDS[name], dict.fromkeys(EVENT_FIELDS[name], name), name)
            for name, text in spec["events"].items()
        }
        self.commands: dict[str, str] = dict(spec["commands"])

    def _line(self, text: str) -> bytes:
        return (text + self._eol).encode("ascii", "replace")

    def telemetry(self, fields: dict[str, Any]) -> bytes:
        return b"" if self._telemetry is None else self._line(self._telemetry.render(fields))

    def event(self, event: dict[str, Any]) -> bytes:
        template = self._events.get(str(event.get("ev")))
        if template is not None:
            return self._line(template.render(event))
        return _dump(event) if self._json_unlisted else b""

    def text(self, line: str) -> bytes:
        return line.encode("ascii", "replace") + b"\r\n"  # the ROM prints its banner regardless

    def decoder(self, *, max_line: int, drive_max: int) -> LineDecoder:
        """The SPEC §3 decoder, behind the alias table when the profile has one."""
        if not self.commands:
            return LineDecoder(max_line=max_line, drive_max=drive_max)
        return AliasDecoder(self.commands, max_line=max_line, drive_max=drive_max)


class AliasDecoder(LineDecoder):
    """A :class:`LineDecoder` that first rewrites command words from an alias table.

    A line equal to an alias becomes its command; for a ``C`` alias, the alias followed by one
    optional separator (space, ``,``, ``:``, ``=``) and the arguments becomes ``C<args>``, so
    the arguments keep the SPEC §3 grammar. The canonical commands stay valid. Whole lines are
    rewritten, so a partial line is held until its newline — at most ``max_line`` + the
    longest alias bytes; a longer line cannot be an alias and streams through unchanged.
    """

    def __init__(self, aliases: dict[str, str], *, max_line: int = 64, drive_max: int = 1000) -> None:
        super().__init__(max_line=max_line, drive_max=drive_max)
        self._exact = {w.encode(): letter.encode() for w, letter in aliases.items()}
        self._drive = sorted((w.encode() for w, letter in aliases.items() if letter == "C"), key=len, reverse=True)
        self._hold_limit = max_line + max(len(w) for w in self._exact) + 2
        self._pending = bytearray()
        self._streaming = False  # the current line is too long to be an alias

    def reset(self) -> None:
        super().reset()
        self._pending.clear()
        self._streaming = False

    def feed(self, data: bytes) -> list[Command | DecodeError]:
        data = self._one_ending(data)  # the base decoder then sees '\n' endings only
        out = bytearray()
        start = 0
        while start <= len(data):
            nl = data.find(b"\n", start)
            piece = data[start:] if nl < 0 else data[start:nl]
            if self._streaming:
                out += piece
                if nl >= 0:
                    out += b"\n"
                    self._streaming = False
            else:
                self._pending += piece
                if nl >= 0:
                    out += self._rewrite(bytes(self._pending)) + b"\n"
                    self._pending.clear()
                elif len(self._pending) > self._hold_limit:
                    out += self._pending
                    self._pending.clear()
                    self._streaming = True
            if nl < 0:
                break
            start = nl + 1
        return super().feed(bytes(out)) if out else []

    def _rewrite(self, line: bytes) -> bytes:
        cr = line.endswith(b"\r")
        body = line[:-1] if cr else line
        letter = self._exact.get(body)
        if letter is not None:
            return letter + (b"\r" if cr else b"")
        for word in self._drive:
            if body.startswith(word) and len(body) > len(word):
                rest = body[len(word) :]
                if rest[0] in _ARG_SEPARATORS:
                    rest = rest[1:]
                return b"C" + rest + (b"\r" if cr else b"")
        return line


def make_dialect(name: str, spec: Any = None) -> Dialect:
    """The dialect a profile asks for (``telemetry.dialect`` and its ``[dialect]`` table)."""
    if name == "json":
        return JsonDialect()
    if name == "template":
        if spec is None:
            raise ProfileError(
                'telemetry.dialect = "template" needs a [dialect] table', key="telemetry.dialect", value=name
            )
        return TemplateDialect(spec)
    raise ValueError(f"unknown dialect {name!r}")  # profiles are validated before this
