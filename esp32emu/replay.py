"""``esp32emu replay FILE``: what the real board answered, held against what the emulator answers.

A recording (from ``esp32emu tap``, or the emulator's own ``--record``) holds every byte the
Jetson sent, with host times, and everything the board said back. Replay feeds the Jetson's
bytes to a fresh emulator at the same times on a virtual clock and compares four things:

- **events**: the sequence of event names and ``why``, and each event's time offset;
- **states**: the changes of the telemetry state (``st``, with ``kill``/``es`` flags) and when;
- **motor gating**: the motors are non-zero exactly when the real board's were;
- **telemetry**: each field within a tolerance (``--tol FIELD=VALUE``).

**Alignment.** The tap usually starts with the board already running. Time zero of the
comparison is the first telemetry line of the recording: the real board said ``t = T0`` then.
The emulator is run on its own for ``T0`` ms first (capped at :data:`MAX_WARMUP_MS`) so it has
booted and calibrated, and from there both sides are compared by offset from that point. A
recording that begins before the board's ``boot`` (the tap was up first) simply has a small
``T0``, and the boot events are compared too. Events the emulator emitted before the
recording's first board output are not compared: the real board's happened before anyone
listened.

**Limits.** Only the serial line is replayed. Physical actions — the RC transmitter, a hand
holding or pushing the robot, a reset button, an unplug — leave no Jetson bytes, so the replay
shows a divergence where they happened (a tapped esp32emu daemon's own ``control`` records
are not replayed either). The board's output must be the ``json`` dialect. Sensor noise
and physics differ from a real robot, hence the tolerances; ``ml``/``mr`` are compared only as
gating, never by value.
"""

from __future__ import annotations

import argparse
import bisect
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from esp32emu.errors import EmuError
from esp32emu.fields import TELEMETRY, TELEMETRY_KEYS
from esp32emu.junit_file import check_junit_path, write_junit_file
from esp32emu.profile_files import DEFAULT_PROFILE
from esp32emu.record import Record, RecordError, Warn, read_recording
from esp32emu.streams import Stream

__all__ = ["DEFAULT_TOLERANCES", "Comparison", "ReplayResult", "Session", "load_session", "main", "replay"]

#: The emulator runs at most this long on its own before the recording's first telemetry.
MAX_WARMUP_MS = 60_000
#: Field -> allowed difference (from :data:`esp32emu.fields.TELEMETRY`). 0: must be equal
#: (discrete fields). Fields not listed: ignored.
DEFAULT_TOLERANCES: dict[str, float] = {f.key: f.tolerance for f in TELEMETRY if f.tolerance is not None}
_LEAD_MS = 1000  # emulator telemetry kept from before the first real line, for matching windows
_WINDOW = 3  # items either side of a divergence in the report


@dataclass
class Side:
    """What one board answered, as offsets (ms) from the alignment point."""

    events: list[tuple[float, dict[str, Any]]] = field(default_factory=list)
    telemetry: list[tuple[float, dict[str, Any]]] = field(default_factory=list)

    def states(self, since: float = -math.inf) -> list[tuple[float, str]]:
        """Each change of the state (``st`` plus ``kill``/``e-stop`` flags) and when, from ``since`` on."""
        out: list[tuple[float, str]] = []
        for off, tel in self.telemetry:
            if off < since:
                continue
            name = str(tel.get("st"))
            if tel.get("kill"):
                name += "+kill"
            if tel.get("es"):
                name += "+estop"
            if not out or out[-1][1] != name:
                out.append((off, name))
        return out


@dataclass
class Session:
    """A recording, aligned: the Jetson's input and the real board's answers."""

    path: str
    profile: str
    seed: int
    board_t0: int  # the real board's t at the alignment point
    start_offset: float  # offset of the first record the tap made (<= 0)
    end_offset: float
    inputs: list[tuple[float, str, Any]]  # (offset, "bytes"|"baud", payload)
    real: Side
    initial_baud: int | None = None


@dataclass
class Comparison:
    """One of the four checks."""

    name: str
    ok: bool
    summary: str
    detail: str = ""


@dataclass
class ReplayResult:
    session: Session
    profile: str
    seed: int
    warmup_ms: int
    emulated: Side
    checks: list[Comparison]

    @property
    def agree(self) -> bool:
        return all(c.ok for c in self.checks)


class ReplayError(EmuError):
    """The recording cannot be replayed (no telemetry to align on, not a recording, ...)."""


# ====================================================================== loading
#: Records this far before the first telemetry line belong to the board's history, not the session.
_HISTORY_GAP_MS = 100.0


def load_session(path: str, *, warn: Warn | None = None) -> Session:
    """Read a recording and put every record on the offset axis of its first telemetry.

    :func:`read_recording` has checked every record's types, so this trusts them; ``warn`` is
    told when the recording was read only in part (a killed recorder's file).
    """
    records: list[Record] = list(read_recording(path, warn=warn))
    meta: dict[str, Any] = next((r.data for r in records if r.stream == Stream.META), {}) or {}
    first_tel = next((r for r in records if r.stream == Stream.TELEMETRY and isinstance(r.data, dict)), None)
    if first_tel is None:
        raise ReplayError(f"{path}: no telemetry line to align on (is the board's dialect json?)")
    board_t0 = int(first_tel.data.get("t", first_tel.t))
    skew = _clock_skew(records)
    real = Side()
    inputs: list[tuple[float, str, Any]] = []
    profile = str(meta.get("profile") or "")

    def offset(rec: Record) -> float:  # host time -> the real board's clock -> offset from T0
        return rec.ts + skew - board_t0

    # the first thing the tap saw, either way: from there on, the real board was being listened to
    # (a recording that starts late may still carry the board's boot from its history: what lies
    # further before the first telemetry line than a telemetry period or two was not listened to)
    board_out = [offset(r) for r in records if r.stream in (Stream.TELEMETRY, Stream.EVENT, Stream.TEXT, Stream.SERIAL)]
    board_out = [o for o in board_out if o >= -_HISTORY_GAP_MS]
    for r in records:
        off = offset(r)
        if off < -_HISTORY_GAP_MS and r.stream in (Stream.EVENT, Stream.TEXT):
            continue
        if r.stream == Stream.TELEMETRY and isinstance(r.data, dict) and isinstance(r.data.get("t"), int):
            off = r.data["t"] - board_t0  # the board's own clock, exact
        if r.stream == Stream.SERIAL and r.dir == "in":
            inputs.append((off, "bytes", str(r.data).encode("latin-1")))
        elif r.stream == Stream.CONTROL and isinstance(r.data, dict) and r.data.get("action") == "baud":
            inputs.append((off, "baud", r.data.get("baud")))
        elif r.stream == Stream.EVENT and isinstance(r.data, dict):
            real.events.append((off, r.data))
            if r.data.get("ev") == "boot" and not profile:
                profile = str(r.data.get("profile") or "")
        elif r.stream == Stream.TELEMETRY and isinstance(r.data, dict):
            real.telemetry.append((off, r.data))
    return Session(
        path=path,
        profile=profile or DEFAULT_PROFILE,
        seed=int(meta.get("seed") or 0),
        board_t0=board_t0,
        start_offset=min(board_out),
        end_offset=max([offset(r) for r in records] + [o for o, _ in real.telemetry]),
        inputs=inputs,
        real=real,
        initial_baud=meta.get("baud") if isinstance(meta.get("baud"), int) else None,
    )


def _clock_skew(records: list[Record]) -> float:
    """Board clock minus host clock, from the telemetry that arrived fastest.

    Each telemetry line says the board's time ``t`` and was recorded at host time ``ts``; a
    loaded host or a USB frame only ever makes ``ts`` later, so the largest ``t - ts`` is the
    best estimate of the clock offset (the minimum-delay rule of clock synchronisation). Only
    the first boot's telemetry counts: a reset restarts ``t``.
    """
    best = -math.inf
    last_t = -1
    for r in records:
        if r.stream != Stream.TELEMETRY or not isinstance(r.data, dict) or not isinstance(r.data.get("t"), int):
            continue
        t = r.data["t"]
        if t < last_t:
            break
        last_t = t
        best = max(best, t - r.ts)
    return best


# ====================================================================== running
def emulate(session: Session, *, profile: str, seed: int) -> tuple[Side, int]:
    """Feed the session's input to a fresh emulator on a virtual clock; its answers and warm-up."""
    from esp32emu.clock import VirtualClock
    from esp32emu.emulator import Emulator
    from esp32emu.profile import load_profile

    emu = Emulator(load_profile(profile), clock=VirtualClock(), seed=seed)
    emu.keep_outputs = False
    warmup = min(session.board_t0, MAX_WARMUP_MS)
    side = Side()
    from_ms = session.start_offset

    def on_emission(item: Any) -> None:
        off = emu.now_ms - warmup
        if item.kind == "event" and off >= from_ms - 2:  # (2 ms: host times vs whole board ms)
            # (earlier events happened before anyone listened to the real board)
            side.events.append((off, item.data))
        elif item.kind == "telemetry" and off >= from_ms - _LEAD_MS:  # some before: matching windows
            side.telemetry.append((float(item.data.get("t", item.t)) - warmup, item.data))

    emu.add_listener(on_emission)
    for item in emu.boot_emissions:  # emitted at construction; kept when the recording starts at boot
        on_emission(item)
    if session.initial_baud:
        emu.serial.client_baud = session.initial_baud

    def advance_to(off: float) -> None:
        target_ms = max(0.0, warmup + off)
        if target_ms > emu.now_ms:
            emu.run_for((math.floor(target_ms) - emu.now_ms) / 1000)

    for off, kind, payload in session.inputs:
        advance_to(off)
        if kind == "baud":
            emu.serial.client_baud = payload
        else:
            emu.feed(payload)
    advance_to(session.end_offset)
    emu.remove_listener(on_emission)
    return side, warmup


def replay(
    session: Session,
    *,
    profile: str | None = None,
    seed: int | None = None,
    time_tol_ms: float = 100.0,
    tolerances: dict[str, float] | None = None,
) -> ReplayResult:
    """Run the emulator on ``session``'s input and compare (the library form of the command)."""
    prof = profile or session.profile
    sd = session.seed if seed is None else seed
    emulated, warmup = emulate(session, profile=prof, seed=sd)
    tol = dict(DEFAULT_TOLERANCES if tolerances is None else tolerances)
    real = session.real
    # the emulator's tail beyond the recording's last real line is not comparable
    last = max([o for o, _ in real.telemetry] + [o for o, _ in real.events] + [session.start_offset])
    emulated.events = [(o, e) for o, e in emulated.events if o <= last + time_tol_ms]
    checks = [
        compare_events(real.events, emulated.events, time_tol_ms),
        compare_states(real.states(), emulated.states(since=real.telemetry[0][0] - 1), time_tol_ms),
        compare_gating(real.telemetry, emulated.telemetry, time_tol_ms),
        compare_telemetry(real.telemetry, emulated.telemetry, tol, time_tol_ms),
    ]
    return ReplayResult(session, prof, sd, warmup, emulated, checks)


# ====================================================================== comparing
def _event_key(ev: dict[str, Any]) -> tuple[str, str]:
    return str(ev.get("ev")), str(ev.get("why", ""))


def _fmt_event(off: float, ev: dict[str, Any]) -> str:
    rest = " ".join(f"{k}={v}" for k, v in ev.items() if k not in ("ev", "fw"))
    return f"{off:+8.0f} ms  {ev.get('ev')} {rest}".rstrip()


def _two_columns(
    real: Sequence[tuple[float, Any]], emu: Sequence[tuple[float, Any]], at: int, fmt: Any, width: int = 46
) -> str:
    lines = [f"      {'real board':<{width}}| emulator"]
    for i in range(max(0, at - _WINDOW), at + _WINDOW + 1):
        if i >= len(real) and i >= len(emu):
            break
        left = fmt(*real[i]) if i < len(real) else "(none)"
        right = fmt(*emu[i]) if i < len(emu) else "(none)"
        mark = ">" if i == at else " "
        lines.append(f"  {mark} #{i:<3}{left[:width]:<{width}}| {right}")
    return "\n".join(lines)


def compare_events(
    real: list[tuple[float, dict[str, Any]]], emu: list[tuple[float, dict[str, Any]]], tol_ms: float
) -> Comparison:
    """Same names and ``why`` in the same order, each within ``tol_ms`` of its offset."""
    worst = 0.0
    for i in range(max(len(real), len(emu))):
        if i >= len(real) or i >= len(emu):
            side, extra = ("emulator", emu[i]) if i >= len(real) else ("real board", real[i])
            why = f"event #{i}: only the {side} has {_fmt_event(*extra).strip()}"
            return Comparison("events", False, why, _two_columns(real, emu, i, _fmt_event))
        (ro, rev), (eo, eev) = real[i], emu[i]
        if _event_key(rev) != _event_key(eev):
            why = f"event #{i} at {ro:+.0f} ms: real {_label(rev)}, emulator {_label(eev)}"
            return Comparison("events", False, why, _two_columns(real, emu, i, _fmt_event))
        worst = max(worst, abs(ro - eo))
        if abs(ro - eo) > tol_ms:
            why = f"event #{i} {_label(rev)}: real at {ro:+.0f} ms, emulator at {eo:+.0f} ms (tolerance {tol_ms:g})"
            return Comparison("events", False, why, _two_columns(real, emu, i, _fmt_event))
    return Comparison("events", True, f"{len(real)} events agree (largest offset difference {worst:.0f} ms)")


def _label(ev: dict[str, Any]) -> str:
    name, why = _event_key(ev)
    return f"{name} why={why}" if why else name


def compare_states(real: list[tuple[float, str]], emu: list[tuple[float, str]], tol_ms: float) -> Comparison:
    """The same state changes, each within ``tol_ms``."""

    def fmt(off: float, name: str) -> str:
        return f"{off:+8.0f} ms  {name}"

    for i in range(max(len(real), len(emu))):
        if i >= len(real) or i >= len(emu):
            side = "emulator" if i >= len(real) else "real board"
            return Comparison(
                "states", False, f"state change #{i}: only the {side} has it", _two_columns(real, emu, i, fmt)
            )
        (ro, rn), (eo, en) = real[i], emu[i]
        if rn != en or (i > 0 and abs(ro - eo) > tol_ms):  # #0 is the state at the start, not a change
            why = f"state change #{i}: real {rn} at {ro:+.0f} ms, emulator {en} at {eo:+.0f} ms"
            return Comparison("states", False, why, _two_columns(real, emu, i, fmt))
    return Comparison("states", True, f"{len(real)} state changes agree")


def _near(
    emu: list[tuple[float, dict[str, Any]]], offsets: list[float], off: float, tol_ms: float
) -> list[dict[str, Any]]:
    lo = bisect.bisect_left(offsets, off - tol_ms)
    hi = bisect.bisect_right(offsets, off + tol_ms)
    return [tel for _, tel in emu[lo:hi]]


def _tel_window(real: list[tuple[float, dict[str, Any]]], i: int, fields: Sequence[str]) -> str:
    out = []
    for j in range(max(0, i - _WINDOW), min(len(real), i + _WINDOW + 1)):
        off, tel = real[j]
        mark = ">" if j == i else " "
        out.append(f"  {mark} {off:+8.0f} ms  " + " ".join(f"{k}={tel.get(k)}" for k in fields))
    return "\n".join(out)


def _closest(emu: list[tuple[float, dict[str, Any]]], offsets: list[float], off: float) -> tuple[float, dict[str, Any]]:
    i = bisect.bisect_left(offsets, off)
    best = min((j for j in (i - 1, i) if 0 <= j < len(emu)), key=lambda j: abs(offsets[j] - off))
    return emu[best]


def _nonzero(tel: dict[str, Any]) -> bool:
    return bool(tel.get("ml")) or bool(tel.get("mr"))


def compare_gating(
    real: list[tuple[float, dict[str, Any]]], emu: list[tuple[float, dict[str, Any]]], tol_ms: float
) -> Comparison:
    """Motors non-zero on the emulator exactly when on the real board (within ``tol_ms``).

    Two ways to differ. The real board drove its motors (a non-zero frame) while every
    emulator frame within ``tol_ms`` was zero: the emulator cut them. Or the real board held
    its motors at zero for the whole window while most emulator frames in it were non-zero:
    the emulator drove them. A balancing controller's output crosses zero or rounds to zero
    now and then, so a single zero frame on either side is never a difference.
    """
    if not emu:
        return Comparison("motor gating", False, "the emulator sent no telemetry")
    offsets = [o for o, _ in emu]
    real_offsets = [o for o, _ in real]
    emu_on = [_nonzero(t) for _, t in emu]
    for i, (off, tel) in enumerate(real):
        if off > offsets[-1] + tol_ms:
            break
        lo, hi = bisect.bisect_left(offsets, off - tol_ms), bisect.bisect_right(offsets, off + tol_ms)
        window = emu_on[lo:hi]
        why = ""
        if _nonzero(tel) and not any(window):
            why = (
                f"at {off:+.0f} ms the real board drove its motors (ml={tel.get('ml')} mr={tel.get('mr')} "
                f"st={tel.get('st')}); every emulator frame within {tol_ms:g} ms was zero"
            )
        elif window and sum(window) > len(window) / 2:
            rlo = bisect.bisect_left(real_offsets, off - tol_ms)
            rhi = bisect.bisect_right(real_offsets, off + tol_ms)
            if not any(_nonzero(t) for _, t in real[rlo:rhi]):
                _, et = _closest(emu, offsets, off)
                why = (
                    f"at {off:+.0f} ms the real board's motors were zero for {2 * tol_ms:g} ms (st={tel.get('st')}); "
                    f"the emulator drove them (ml={et.get('ml')} mr={et.get('mr')} st={et.get('st')})"
                )
        if why:
            return Comparison("motor gating", False, why, "real board:\n" + _tel_window(real, i, ("st", "ml", "mr")))
    n_on = sum(1 for _, t in real if _nonzero(t))
    return Comparison("motor gating", True, f"{len(real)} telemetry lines agree ({n_on} with motors driven)")


def _within(a: Any, b: Any, tol: float) -> bool:
    if tol == 0 or not (isinstance(a, (int, float)) and isinstance(b, (int, float))):
        return bool(a == b)
    return abs(float(a) - float(b)) <= tol


def compare_telemetry(
    real: list[tuple[float, dict[str, Any]]],
    emu: list[tuple[float, dict[str, Any]]],
    tol: dict[str, float],
    tol_ms: float,
) -> Comparison:
    """Every compared field of every real line matched by an emulator line within ``tol_ms``."""
    if not emu:
        return Comparison("telemetry", False, "the emulator sent no telemetry")
    offsets = [o for o, _ in emu]
    fields = [k for k, v in tol.items() if not math.isinf(v)]
    for i, (off, tel) in enumerate(real):
        if off > offsets[-1] + tol_ms:
            break
        near = _near(emu, offsets, off, tol_ms) or [_closest(emu, offsets, off)[1]]
        for key in fields:
            if key not in tel:
                continue
            if not any(_within(tel[key], t.get(key), tol[key]) for t in near):
                _, et = _closest(emu, offsets, off)
                allowed = "equal" if tol[key] == 0 else f"+-{tol[key]:g}"
                why = f"at {off:+.0f} ms {key}: real {tel[key]!r}, emulator {et.get(key)!r} ({allowed})"
                return Comparison(
                    "telemetry",
                    False,
                    why,
                    "real board:\n" + _tel_window(real, i, ("st", key) if key != "st" else ("st",)),
                )
    return Comparison("telemetry", True, f"{len(real)} lines within tolerance ({', '.join(fields)})")


# ====================================================================== reporting
def format_report(res: ReplayResult) -> str:
    s = res.session
    lines = [
        f"replay {s.path}: profile {res.profile}, seed {res.seed}; aligned on the first telemetry "
        f"(real board t={s.board_t0} ms; emulator warm-up {res.warmup_ms} ms); "
        f"{s.end_offset / 1000:.1f} s, {sum(len(p) for _, k, p in s.inputs if k == 'bytes')} Jetson bytes",
    ]
    for c in res.checks:
        lines.append(f"  {c.name:<13}{'PASS' if c.ok else 'FAIL'}  {c.summary}")
        if c.detail:
            lines.extend("    " + d for d in c.detail.splitlines())
    lines.append("AGREE" if res.agree else "DIFFER: " + next(c.name for c in res.checks if not c.ok) + " first")
    return "\n".join(lines)


def write_junit(res: ReplayResult, path: str) -> None:
    """One ``<testcase>`` per comparison."""
    import xml.etree.ElementTree as ET

    suites = ET.Element("testsuites")
    failures = sum(1 for c in res.checks if not c.ok)
    suite = ET.SubElement(suites, "testsuite", name=f"replay.{res.profile}", tests=str(len(res.checks)),
                          failures=str(failures), errors="0", skipped="0")  # fmt: skip
    for c in res.checks:
        case = ET.SubElement(suite, "testcase", classname="replay", name=c.name)
        if not c.ok:
            el = ET.SubElement(case, "failure", message=c.summary, type="Divergence")
            el.text = c.detail
    write_junit_file(suites, path)


def _parse_tols(items: Sequence[str]) -> dict[str, float]:
    tol = dict(DEFAULT_TOLERANCES)
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--tol {item!r}: expected FIELD=VALUE (VALUE a number, or 'skip')")
        if key not in TELEMETRY_KEYS:
            raise ValueError(f"--tol {item!r}: {key!r} is not a telemetry field ({', '.join(TELEMETRY_KEYS)})")
        if value == "skip":
            tol[key] = math.inf
            continue
        try:
            tol[key] = float(value)
        except ValueError:
            raise ValueError(f"--tol {item!r}: {value!r} is not a number (or 'skip')") from None
        if tol[key] < 0:
            raise ValueError(f"--tol {item!r}: must be >= 0")
    return tol


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="esp32emu replay",
        description="Feed a recording's Jetson bytes to a fresh emulator and diff its answers against the board's.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=f"""\
exit status: 0 the emulator agrees, 1 it differs (first divergence shown), 2 bad input

default tolerances (--tol FIELD=VALUE, VALUE 'skip' ignores the field; 0 means equal):
  {", ".join(f"{k}={v:g}" for k, v in DEFAULT_TOLERANCES.items())}

example:
  esp32emu tap --port /dev/esp32 --pty --link /tmp/esp32 --record session.jsonl
  esp32emu replay session.jsonl --junit replay.xml
""",
    )
    p.add_argument("file", help="a recording (.jsonl or .mcap) from 'esp32emu tap' or '--record'")
    p.add_argument(
        "--profile", metavar="NAME|FILE", help="emulator profile (default: the recording's, else esp32s3-balance)"
    )
    p.add_argument("--seed", type=int, metavar="N", help="emulator seed (default: the recording's, else 0)")
    p.add_argument("--time-tol", type=float, default=100.0, metavar="MS", help="allowed time offset (default: 100)")
    p.add_argument("--tol", action="append", default=[], metavar="FIELD=VALUE", help="telemetry field tolerance")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    return p


def main(argv: Sequence[str]) -> int:
    """Entry point of ``esp32emu replay``."""
    p = _parser()
    args = p.parse_args(list(argv))
    try:
        tol = _parse_tols(args.tol)
        if args.time_tol < 0:
            raise ValueError("--time-tol must be >= 0")
    except ValueError as exc:
        p.print_usage(sys.stderr)
        print(f"esp32emu replay: {exc}", file=sys.stderr)
        return 2

    def warn(message: str) -> None:
        print(f"esp32emu replay: warning: {message}", file=sys.stderr)

    try:
        if args.junit:
            check_junit_path(args.junit)  # before the replay, not after it
        session = load_session(args.file, warn=warn)
        if args.profile:
            from esp32emu.profile import load_profile

            load_profile(args.profile)  # a bad profile is a clear error before anything runs
        res = replay(session, profile=args.profile, seed=args.seed, time_tol_ms=args.time_tol, tolerances=tol)
    except (RecordError, ReplayError, EmuError) as exc:
        print(f"esp32emu replay: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"esp32emu replay: {args.file}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    print(format_report(res))
    if args.junit:
        try:
            write_junit(res, args.junit)
        except EmuError as exc:
            print(f"esp32emu replay: {exc}", file=sys.stderr)
            return 2
    return 0 if res.agree else 1
