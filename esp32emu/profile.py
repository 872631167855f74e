"""Profiles: versioned TOML files validated at load into frozen dataclasses.

A profile names a board variant (``esp32s3-balance``, ``esp32s3-balance-cdc``, ...). It may
``extends`` another profile and override keys; the merged result is checked key by key against
the declarations in :mod:`esp32emu.config`. Any problem raises :class:`ProfileError` naming the
dotted key, the value and what is allowed, and nothing half-loaded escapes.
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from esp32emu import _shipped_profiles
from esp32emu import config as cfg
from esp32emu.errors import ProfileError, did_you_mean
from esp32emu.firmware.dialect import validate_dialect_table
from esp32emu.profile_files import DEFAULT_PROFILE, PROFILE_DIRECTORY, shipped_profile_files

__all__ = ["Profile", "PROFILE_DIR", "SCHEMA_VERSION", "available_profiles", "load_profile"]

#: Version of the profile format this code reads.
SCHEMA_VERSION = 1

#: Longest ``extends`` chain a profile may have (a chain longer than this is surely a mistake).
MAX_EXTENDS = 32

#: Where the shipped profiles live.
PROFILE_DIR = Path(PROFILE_DIRECTORY)

_TOP_KEYS = {"name", "version", "description", "extends"}


@dataclass(frozen=True, slots=True, repr=False, eq=False)
class Profile(cfg.FieldwiseMethods):
    """A fully resolved, validated profile."""

    name: str
    description: str
    source: str
    serial: cfg.SerialConfig
    firmware: cfg.FirmwareConfig
    telemetry: cfg.TelemetryConfig
    jetson: cfg.JetsonConfig
    safety: cfg.SafetyConfig
    estop: cfg.EstopConfig
    rc: cfg.RcConfig
    mode: cfg.ModeConfig
    motor: cfg.MotorConfig
    imu: cfg.ImuConfig
    robot: cfg.RobotConfig
    balance: cfg.BalanceConfig
    support: cfg.SupportConfig
    boot: cfg.BootConfig
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    esc: cfg.EscConfig = dataclasses.field(default_factory=cfg.EscConfig)
    floor: cfg.FloorConfig = dataclasses.field(default_factory=cfg.FloorConfig)
    battery: cfg.BatteryConfig = dataclasses.field(default_factory=cfg.BatteryConfig)

    def to_dict(self) -> dict[str, Any]:
        """The resolved profile as plain data (what ``esp32emu profile show`` prints)."""
        out: dict[str, Any] = {
            "name": self.name,
            "version": SCHEMA_VERSION,
            "description": self.description,
            "source": self.source,
        }
        for section in cfg.SECTIONS:
            out[section] = dataclasses.asdict(getattr(self, section))
        out.update(self.extra)
        return out

    def replace(self, **sections: Any) -> Profile:
        """A copy with some sections replaced (used by tests and factories)."""
        return dataclasses.replace(self, **sections)

    def with_telemetry_hz(self, hz: int) -> Profile:
        """A copy sending ``hz`` telemetry lines a second (``--telemetry-hz``, ``?telemetry_hz=``).

        Raises:
            ValueError: naming what is allowed, unless ``hz`` is 0 (events only) or a divisor
                of ``firmware.control_hz`` (the board sends telemetry on a control tick).
        """
        control_hz = self.firmware.control_hz
        if not 0 <= hz <= control_hz or (hz and control_hz % hz):
            raise ValueError(f"{hz}: allowed 0 (events only) or a divisor of firmware.control_hz = {control_hz}")
        return self.replace(telemetry=dataclasses.replace(self.telemetry, hz=hz))


def available_profiles() -> dict[str, Path]:
    """Shipped profile names -> their files."""
    return {name: Path(file) for name, file in shipped_profile_files().items()}


def _resolve_path(name_or_path: str, relative_to: Path | None) -> Path:
    shipped = available_profiles()
    if name_or_path in shipped:
        return shipped[name_or_path]
    candidates = [Path(name_or_path)]
    if relative_to is not None:
        candidates.insert(0, relative_to.parent / name_or_path)
        candidates.insert(1, relative_to.parent / f"{name_or_path}.toml")
    for candidate in candidates:
        if candidate.is_file():
            return candidate
    known = ", ".join(shipped) or "none"
    if any(candidate.is_dir() for candidate in candidates):  # "not found" would send them looking for it
        raise ProfileError(
            f"profile {name_or_path!r} is a directory, not a profile file "
            f"(shipped profiles: {known}; or give a path to a .toml file)",
            key="profile",
            value=name_or_path,
        )
    raise ProfileError(
        f"profile {name_or_path!r} not found{did_you_mean(name_or_path, shipped)} "
        f"(shipped profiles: {known}; or give a path to a .toml file)",
        key="profile",
        value=name_or_path,
    )


def _read(path: Path) -> dict[str, Any]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise ProfileError(f"{path}: cannot read: {exc.strerror}", value=str(path)) from None
    # Pays: parsing a shipped file here instead costs 22 M instructions (6.6 %) of the daemon's start-up (callgrind).
    shipped = _shipped_profiles.parsed(data)  # a shipped file, parsed ahead of time (profile_memo)
    if shipped is not None:
        return shipped
    from esp32emu._toml import tomllib
    from esp32emu.tomlfile import TomlFileError, decode_text, parse_text

    try:
        return parse_text(decode_text(data))
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path}: not valid TOML: {exc}", value=str(path)) from None
    except TomlFileError as exc:
        where = f"{path}:{exc.line}" if exc.line else str(path)
        raise ProfileError(f"{where}: {exc}", key=exc.key, value=str(path)) from None


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _load_raw(path: Path) -> dict[str, Any]:
    """Read ``path`` and the chain it ``extends`` (iteratively, at most MAX_EXTENDS deep), merged."""
    layers: list[dict[str, Any]] = []
    chain: list[Path] = []
    while True:
        if path.resolve() in chain:
            cycle = " -> ".join(str(p.name) for p in (*chain, path))
            raise ProfileError(f"profile extends itself: {cycle}", key="extends", value=str(path))
        if len(chain) > MAX_EXTENDS:
            raise ProfileError(
                f"{chain[0]}: key 'extends': chain of more than {MAX_EXTENDS} profiles (gave up at {path})",
                key="extends",
                value=str(path),
            )
        raw = _read(path)
        layers.append(raw)
        chain.append(path.resolve())
        parent = raw.get("extends")
        if parent is None:
            break
        if not isinstance(parent, str):
            raise ProfileError(
                f"{path}: key 'extends' = {parent!r}: expected a profile name or path (string)",
                key="extends",
                value=parent,
            )
        path = _resolve_path(parent, path)
    merged = layers.pop()
    while layers:
        merged.pop("name", None)
        merged.pop("description", None)
        merged = _merge(merged, {k: v for k, v in layers.pop().items() if k != "extends"})
    return merged


def _type_name(tp: Any) -> str:
    return {bool: "true/false", int: "integer", float: "number", str: "string"}.get(tp, str(tp))


def _check_text(key: str, value: str, max_chars: int, *, hint: str = "") -> str:
    """``value`` if it is one line of printable ASCII of at most ``max_chars``, else ProfileError.

    Free-text profile values (``name``, ``firmware.version``, ``boot.*``) are printed verbatim
    inside the board's lines: a ``\\n`` or ``\\r`` in one would forge whole lines on the wire (a
    fake ``{"ev":"armed"}`` in the boot banner), another control character or a non-ASCII
    one would reach a terminal or a parser the real firmware never feeds it, and a huge one
    would fill every boot. The length is checked first so the message never echoes a huge value.
    """
    if len(value) > max_chars:
        raise ProfileError(
            f"{key}: text of {len(value)} characters, allowed at most {max_chars}{hint}",
            key=key,
            value=value[:80],
        )
    if "\n" in value or "\r" in value:
        raise ProfileError(f"{key} = {value!r}: a text value is one line (no \\n or \\r){hint}", key=key, value=value)
    bad = next((c for c in value if not " " <= c <= "~"), None)
    if bad is not None:
        raise ProfileError(
            f"{key} = {value!r}: {bad!r} not allowed, text is printable ASCII (space to ~){hint}",
            key=key,
            value=value,
        )
    return value


def _coerce(key: str, value: Any, tp: Any, meta: typing.Mapping[str, Any]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ProfileError(f"{key} = {value!r}: expected true or false", key=key, value=value)
        return value
    if tp in (int, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProfileError(f"{key} = {value!r}: expected {_type_name(tp)}", key=key, value=value)
        if tp is int and not (isinstance(value, int) or float(value).is_integer()):
            raise ProfileError(f"{key} = {value!r}: expected an integer", key=key, value=value)
        lo, hi = meta.get("range", (float("-inf"), float("inf")))
        if not lo <= value <= hi:
            raise ProfileError(f"{key} = {value!r}: out of range, allowed {lo} to {hi}", key=key, value=value)
        return tp(value)
    if typing.get_origin(tp) is typing.Literal:  # a choice field: its type names the allowed values
        tp = str
    if tp is str:
        if not isinstance(value, str):
            raise ProfileError(f"{key} = {value!r}: expected a string", key=key, value=value)
        choices = meta.get("choices")
        if choices is not None and value not in choices:
            allowed = ", ".join(choices)
            raise ProfileError(f"{key} = {value!r}: allowed values are {allowed}", key=key, value=value)
        max_chars = meta.get("max_chars")
        if max_chars is not None:
            _check_text(key, value, max_chars)
        return value
    raise ProfileError(f"{key}: unsupported type {tp!r}", key=key, value=value)  # pragma: no cover


def build_section(section: str, table: Any, *, cls: type | None = None) -> Any:
    """Validate one TOML table into its section dataclass."""
    cls = cls or cfg.SECTIONS[section]
    if not isinstance(table, dict):
        raise ProfileError(f"[{section}] must be a table, got {table!r}", key=section, value=table)
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in table.items():
        dotted = f"{section}.{key}"
        if key not in fields:
            allowed = ", ".join(fields)
            hint = did_you_mean(key, fields)
            raise ProfileError(
                f"unknown key {dotted}{hint} (allowed in [{section}]: {allowed})", key=dotted, value=value
            )
        kwargs[key] = _coerce(dotted, value, hints[key], fields[key].metadata)
    return cls(**kwargs)


def profile_from_dict(raw: dict[str, Any], *, source: str = "<dict>") -> Profile:
    """Validate an already merged profile mapping."""
    version = raw.get("version", SCHEMA_VERSION)
    if version != SCHEMA_VERSION:
        raise ProfileError(
            f"version = {version!r}: this esp32emu reads profile version {SCHEMA_VERSION}",
            key="version",
            value=version,
        )
    sections: dict[str, Any] = {}
    extra: dict[str, Any] = {}
    for key, value in raw.items():
        if key in _TOP_KEYS:
            continue
        if key in cfg.SECTIONS:
            sections[key] = build_section(key, value)
        elif key in EXTRA_SECTIONS:
            extra[key] = EXTRA_SECTIONS[key](value)
        else:
            known = [*sorted(_TOP_KEYS), *cfg.SECTIONS, *EXTRA_SECTIONS]
            hint = did_you_mean(key, known)
            raise ProfileError(
                f"unknown key {key!r}{hint} (allowed at top level: {', '.join(known)})", key=key, value=value
            )
    for key, cls in cfg.SECTIONS.items():
        sections.setdefault(key, cls())
    name = raw.get("name", Path(source).stem)
    description = raw.get("description", "")
    for key, value in (("name", name), ("description", description)):
        if not isinstance(value, str):
            raise ProfileError(f"{key} = {value!r}: expected a string", key=key, value=value)
    # the name goes out in the boot event, the description in `esp32emu profiles`: both one line
    hint = "" if "name" in raw else f' (taken from the file name {Path(source).name!r}: set name = "...")'
    _check_text("name", name, cfg.MAX_TEXT_CHARS, hint=hint)
    _check_text("description", description, cfg.MAX_DESCRIPTION_CHARS)
    profile = Profile(name=name, description=description, source=source, extra=extra, **sections)
    _cross_check(profile)
    return profile


def _cross_check(p: Profile) -> None:
    if p.safety.arm_tilt_deg > p.safety.tilt_fault_deg:
        raise ProfileError(
            f"safety.arm_tilt_deg = {p.safety.arm_tilt_deg} must not exceed "
            f"safety.tilt_fault_deg = {p.safety.tilt_fault_deg}",
            key="safety.arm_tilt_deg",
            value=p.safety.arm_tilt_deg,
        )
    if p.mode.rc_below_us > p.mode.auto_above_us:
        raise ProfileError(
            f"mode.rc_below_us = {p.mode.rc_below_us} must not exceed mode.auto_above_us = {p.mode.auto_above_us}",
            key="mode.rc_below_us",
            value=p.mode.rc_below_us,
        )
    if p.firmware.control_hz % p.firmware.motor_hz:
        raise ProfileError(
            f"firmware.motor_hz = {p.firmware.motor_hz} must divide firmware.control_hz = {p.firmware.control_hz}",
            key="firmware.motor_hz",
            value=p.firmware.motor_hz,
        )
    if (p.telemetry.dialect == "template") != ("dialect" in p.extra):
        raise ProfileError(
            'telemetry.dialect = "template" and a [dialect] table go together '
            f"(telemetry.dialect = {p.telemetry.dialect!r}, "
            f"[dialect] {'present' if 'dialect' in p.extra else 'missing'})",
            key="telemetry.dialect",
            value=p.telemetry.dialect,
        )
    if p.telemetry.hz and p.firmware.control_hz % p.telemetry.hz:
        raise ProfileError(
            f"telemetry.hz = {p.telemetry.hz} must divide firmware.control_hz = {p.firmware.control_hz}",
            key="telemetry.hz",
            value=p.telemetry.hz,
        )


#: Optional top-level tables handled by other modules (e.g. output dialects): name -> validator.
EXTRA_SECTIONS: dict[str, typing.Callable[[Any], Any]] = {
    "dialect": validate_dialect_table,  # templates checked at load, never evaluated
}


def load_profile(name_or_path: str = DEFAULT_PROFILE) -> Profile:
    """Load, merge (``extends``) and validate a profile by shipped name or file path."""
    path = _resolve_path(name_or_path, None)
    raw = _load_raw(path)
    return profile_from_dict(raw, source=str(path))
