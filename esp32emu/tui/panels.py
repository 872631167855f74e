"""Drawing the dashboard: pure functions from a :class:`~esp32emu.tui.model.Snapshot` to rich
renderables, sized to the terminal.

Nothing here touches a socket or the clock: a frame is a function of the snapshot and the
terminal size, which is what makes the layout testable at 80×24 without a terminal. The layout
is fixed-height rows (header, board | motors+RC, trace, events, legend, status) whose trace and
event rows absorb whatever height the terminal has beyond the 80×24 minimum.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from rich.console import Group, RenderableType
from rich.layout import Layout
from rich.panel import Panel
from rich.table import Table
from rich.text import Text

from esp32emu.fields import field
from esp32emu.rc_link import RC_MAX_US, RC_MIN_US
from esp32emu.tui.keys import BINDINGS, WORLD_GROUP, Binding
from esp32emu.tui.model import Snapshot
from esp32emu.tui.trace import LABEL_WIDTH, MIN_TRACE_ROWS, TRACE_DECIMATE, trace_lines

__all__ = ["fill_bar", "legend_lines", "render", "signed_bar", "trace_rows"]

_TOP_ROWS = 9
#: Most rows of the pitch trace (a tall terminal gives the rest to the event log).
_MAX_TRACE_ROWS = 13
#: Estimate and truth further apart than this (degrees) are shown as a disagreement.
DISAGREE_DEG = 5.0
_STATE_STYLE = {
    "CAL": "bold yellow",
    "DISARMED": "bold white",
    "ARMING": "bold yellow",
    "ARMED": "bold green",
}
_KEY_NAMES = {" ": "␣", "arrows": "←↑↓→", "tab": "Tab"}


# ---------------------------------------------------------------------- small pieces
def fill_bar(frac: float, width: int, style: str = "green") -> Text:
    """``frac`` (0..1) of ``width`` cells filled."""
    frac = max(0.0, min(1.0, frac))
    n = round(frac * width)
    return Text.assemble(("█" * n, style), ("░" * (width - n), "grey37"))


def signed_bar(value: float, vmax: float, width: int) -> Text:
    """A bar growing left (negative) or right (positive) from a centre mark."""
    half = max(1, (width - 1) // 2)
    n = min(half, round(abs(value) / vmax * half)) if vmax else 0
    style = "green" if value >= 0 else "red"
    left = "─" * (half - n) + ("█" * n if value < 0 else "─" * n)
    right = ("█" * n if value > 0 else "─" * n) + "─" * (half - n)
    return Text.assemble(
        (left[: half - n], "grey37"),
        (left[half - n :], style if value < 0 else "grey37"),
        ("│", "bold"),
        (right[:n], style if value > 0 else "grey37"),
        (right[n:], "grey37"),
    )


def _fmt(x: Any, spec: str = "+.2f", unit: str = "") -> str:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return "—"
    return f"{x:{spec}}{unit}"


def _spec(key: str, sign: str = "+", width: str = "") -> str:
    """A format spec that shows a telemetry reading with the decimals the board sends (:mod:`esp32emu.fields`)."""
    return f"{sign}{width}.{field(key).digits}f"


def _age(ms: float | None, limit: float) -> Text:
    if ms is None:
        return Text("never", "grey50")
    style = "green" if ms < limit else "bold red"
    return Text(f"{ms / 1000:.1f}s" if ms >= 10_000 else f"{ms:.0f}ms", style)


def _flag(name: str, on: Any, bad_when_on: bool = True) -> Text:
    on = bool(on)
    style = ("bold red" if bad_when_on else "green") if on else "grey50"
    return Text(f"{name} {int(on)}", style)


# ---------------------------------------------------------------------- panels
def baud_warning(serial: Any) -> str:
    """``client 9600 baud != board 115200`` while the (last) client's baud garbles the line."""
    if not isinstance(serial, Mapping) or not serial.get("baud_mismatch"):
        return ""
    client = serial.get("client_baud") or serial.get("last_client_baud")
    return f"client {client} baud != board {serial.get('board_baud')}"


def _header(s: Snapshot) -> Text:
    st = s.value("st", "?")
    t = Text(no_wrap=True, overflow="ellipsis")
    t.append(" esp32emu ", "bold white on blue")
    t.append(f" {s.state.get('profile', '?')} ", "bold")
    ports = s.state.get("ports") or []
    port = s.endpoint or (str(ports[0]) if ports else "")
    if port:
        t.append(f" {port} ", "bold cyan")
    if s.connected:
        t.append(f" {st} ", _STATE_STYLE.get(str(st), "bold") + " reverse")
        if s.faults:
            t.append(" " + " ".join(_fault_summary(n, p) for n, p in s.faults.items()) + " ", "bold white on red")
        baud = baud_warning(s.state.get("serial"))
        if baud:
            t.append(f" {baud} ", "bold white on red")
        up = s.state.get("uptime_ms")
        if isinstance(up, (int, float)):
            t.append(f" {(up / 1000 + s.state_age_s):.1f}s", "grey70")
    else:
        t.append(" DISCONNECTED ", "bold white on red")
        if s.error:
            t.append(f" {s.error}", "red")
    t.append(f" {s.fps:.0f}fps", "grey50")
    if s.dropped:
        t.append(f" dropped {s.dropped}", "yellow")
    return t


def _fault_summary(name: str, params: Mapping[str, Any]) -> str:
    if not params:
        return name
    return f"{name}({','.join(str(v) for v in params.values())})"


def _board(s: Snapshot) -> Panel:
    st = str(s.value("st", "?"))
    g = Table.grid(padding=(0, 1))
    g.add_column(no_wrap=True)
    src = s.state.get("arm_src")
    line1 = Text.assemble(
        (f"{st:<8}", _STATE_STYLE.get(st, "bold")),
        (f" {src or '':6}", "grey70"),
        (" ", "grey50"),
        (f"{s.value('mode', '?'):6}", "bold cyan"),
        (" ", "grey50"),
        (
            _fmt(s.value("bat"), _spec("bat", sign=""), "V"),
            "bold" if s.faults.get("battery_sag") is None else "bold red",
        ),
    )
    rc = str(s.value("rc", "?"))
    rc_style = {"LIVE": "green", "LOST": "bold red"}.get(rc, "grey50")
    line2 = Text(" ").join(
        [
            _flag("es", s.value("es")),
            _flag("kill", s.value("kill")),
            _flag("cal", s.value("cal"), bad_when_on=False),
            _flag("jet", s.value("jet"), bad_when_on=False),
            Text.assemble(("rc ", "grey50"), (rc, rc_style)),
        ]
    )
    hold = s.state.get("hold") or 0.0
    cal = s.state.get("cal_progress")
    if s.state.get("imu_fault"):
        # The calibrator may say 100 %, but the firmware cannot use the IMU: say what it sees.
        line3 = Text("IMU FAULT: NaN or stuck samples", "bold white on red")
    elif "imu_uncal" in s.faults:
        line3 = Text("gyro calibration lost (imu_uncal)", "bold yellow")
    elif st == "CAL" and isinstance(cal, (int, float)):
        line3 = Text.assemble(("cal  ", "grey50"), fill_bar(cal, 18, "yellow"), f" {cal * 100:3.0f}%")
    else:
        line3 = Text.assemble(
            ("arm hold ", "grey50"), fill_bar(float(hold), 14, "yellow"), f" {float(hold) * 100:3.0f}%"
        )
    line4 = Text.assemble(
        ("heartbeat ", "grey50"),
        _age(s.age_ms("heartbeat_age_ms"), 500),
        ("  rc age ", "grey50"),
        _age(s.age_ms("rc_age_ms"), 500),
    )
    robot = s.state.get("robot") or {}
    pitch_spec = _spec("p", width="6")
    line5 = _estimate_vs_truth("pitch", s.value("p"), robot.get("pitch"), pitch_spec, "+6.1f", "°", DISAGREE_DEG)
    line6 = _estimate_vs_truth("v    ", s.value("v"), robot.get("v"), _spec("v", width="6"), "+6.2f", "", 0.5)
    line6.append(" m/s", "grey50")
    line7 = Text.assemble(
        ("roll ", "grey50"),
        _fmt(s.value("r"), "+.1f", "°"),
        (" gz ", "grey50"),
        _fmt(s.value("gz"), _spec("gz")),
        ("  robot ", "grey50"),
        _robot_support(robot),
    )
    for line in (line1, line2, line3, line4, line5, line6, line7):
        g.add_row(line)
    return Panel(g, title="board", title_align="left", border_style="blue", padding=(0, 1))


def _estimate_vs_truth(
    name: str, est: Any, true: Any, est_spec: str, true_spec: str, unit: str, tolerance: float
) -> Text:
    """The firmware's estimate beside the physical truth; red when they disagree."""
    known = isinstance(est, (int, float)) and not isinstance(est, bool)
    apart = isinstance(true, (int, float)) and (not known or abs(float(est) - float(true)) > tolerance)
    return Text.assemble(
        (f"{name} ", "grey50"),
        ("est ", "grey50"),
        (_fmt(est, est_spec, unit) if known else "  null", "bold"),
        (" true ", "grey50"),
        (_fmt(true, true_spec, unit), "bold white on red" if apart else "bold"),
    )


def _robot_support(robot: Mapping[str, Any]) -> Text:
    """Where the robot physically is: held (stand or hand), fallen over, or free."""
    pitch = robot.get("pitch")
    if robot.get("held"):
        return Text("held", "bold yellow")
    if isinstance(pitch, (int, float)) and abs(pitch) > 60:
        return Text("FALLEN", "bold white on red")
    return Text("free", "green") if robot else Text("?", "grey50")


def _motors_rc(s: Snapshot, width: int) -> Panel:
    inner = max(20, width - 4)
    ml, mr = s.motor if s.motor_hz else (s.value("ml", 0) or 0, s.value("mr", 0) or 0)
    bar_w = max(9, inner - 8)
    rows: list[RenderableType] = [
        Text.assemble(("L ", "bold"), signed_bar(ml, 1000, bar_w), f"{ml:+6d}"),
        Text.assemble(("R ", "bold"), signed_bar(mr, 1000, bar_w), f"{mr:+6d}"),
    ]
    drive = Text.assemble(("drive ", "grey50"), (f"{_fmt(s.value('spd'), '+d')},{_fmt(s.value('str'), '+d')}", "bold"))
    last_c = Text.assemble(("last C ", "grey50"), (_last_c(s.state.get("jetson_last_c")), "grey70"))
    gap = "  " if drive.cell_len + 2 + last_c.cell_len <= inner else " "  # +1000,-1000 twice fits 80 columns
    rows.append(Text.assemble(drive, gap, last_c))
    tx: Sequence[int] = s.state.get("rc_tx_channels") or [1500] * 16
    cell = max(6, (inner - 2) // 2 - 9)
    for i in range(0, 8, 2):
        parts: list[Text] = []
        for ch in (i, i + 1):
            us = int(tx[ch]) if ch < len(tx) else 1500
            frac = (us - RC_MIN_US) / (RC_MAX_US - RC_MIN_US)
            parts.append(Text.assemble((f"{ch + 1} ", "grey50"), fill_bar(frac, cell, "cyan"), f" {us:4d}"))
        rows.append(Text("  ").join(parts))
    up = s.state.get("rc_up")
    title = Text.assemble(
        "motors ",
        (f"{s.motor_hz:.0f}Hz", "grey50"),
        " · rc tx ",
        ("UP", "bold green") if up else ("DOWN", "grey50"),
    )
    return Panel(Group(*rows), title=title, title_align="left", border_style="blue", padding=(0, 1))


def _last_c(last: Any) -> str:
    """The Jetson's last ``C`` (kept when its link is lost), or ``none`` before the first."""
    if not isinstance(last, Sequence) or len(last) != 2:
        return "none"
    return f"{last[0]:+d},{last[1]:+d}"


def _title(*parts: str | tuple[str, str] | Text, width: int) -> Text:
    t = Text.assemble(("─ ", "blue"), *parts, " ", no_wrap=True, overflow="ellipsis")
    t.append("─" * max(0, width - t.cell_len), "blue")
    return t


def _trace(s: Snapshot, width: int, height: int) -> Group:
    cols = max(10, width - LABEL_WIDTH - 1)
    rows = max(1, height - 1)
    p, r = s.value("p"), s.value("r")
    title = _title(
        "pitch ",
        ("●", "bold cyan"),
        f" {_fmt(p, _spec('p'), '°')}  roll ",
        ("·", "magenta"),
        f" {_fmt(r, _spec('r'), '°')}",
        (f"  last {cols * TRACE_DECIMATE / 50:.0f}s", "grey50"),
        width=width,
    )
    return Group(title, *trace_lines(s, cols, rows))


def _log(s: Snapshot, width: int, height: int) -> Group:
    rows = max(1, height - 1)
    lines = [_title("events", width=width)]
    for entry in s.log[-rows:]:
        stamp = f"{entry.t / 1000:9.3f}" if isinstance(entry.t, (int, float)) else "        ·"
        lines.append(
            Text.assemble((stamp + " ", "grey50"), (entry.text, entry.style), no_wrap=True, overflow="ellipsis")
        )
    return Group(*lines)


def _console(s: Snapshot) -> Text:
    """The serial console line: what is being typed to the board, or how to start."""
    t = Text(no_wrap=True, overflow="ellipsis")
    if s.console_active:
        t.append(" jetson> ", "bold black on green")
        t.append(" " + s.console_text, "bold")
        t.append("█", "green")
        t.append("   Enter sends · Esc leaves", "grey50")
        return t
    t.append(" jetson> ", "grey50 reverse")
    t.append(" Tab: type a line to the board (A D E Z H C200,0)", "grey50")
    if s.console_sent:
        t.append("  sent: " + " · ".join(s.console_sent[-4:]), "grey70")
    return t


def _active(b: Binding, faults: Mapping[str, Mapping[str, Any]]) -> bool:
    if b.fault is None or b.fault not in faults:
        return False
    active = faults[b.fault]
    return all(active.get(k) == v for k, v in b.params if k in ("direction", "side"))


def _legend_groups() -> list[tuple[str, str, tuple[Binding, ...]]]:
    """Bindings merged per fault (``d/D serial_drop``), in catalogue order."""
    groups: list[tuple[str, str, tuple[Binding, ...]]] = []
    for b in BINDINGS:
        if b.fault is not None and groups and groups[-1][2][0].fault == b.fault:
            key, _, members = groups[-1]
            groups[-1] = (f"{key}/{b.key}", b.fault, (*members, b))
        elif b.group == WORLD_GROUP and groups and groups[-1][2][0].group == WORLD_GROUP:
            key, _, members = groups[-1]
            groups[-1] = (f"{key}/{b.key}", WORLD_GROUP, (*members, b))
        elif b.group == WORLD_GROUP:
            groups.append((b.key, WORLD_GROUP, (b,)))
        else:
            groups.append((_KEY_NAMES.get(b.key, b.key), b.fault or b.label, (b,)))
    return groups


def legend_lines(s: Snapshot, width: int) -> list[Text]:
    """The key legend, wrapped to ``width``; active faults in reverse red.

    The realistic world's keys (one entry, ``f/j/e/L world``) are left out where they would cost
    the legend a line of its own (80 columns): the event log needs that row more, and the keys
    work all the same (docs/tui.md lists them). An active world fault always shows.
    """
    tokens: list[tuple[Text, bool]] = []
    world_hot = False
    for key, label, members in _legend_groups():
        is_fault = members[0].fault is not None
        hot = any(_active(b, s.faults) for b in members)
        style = "bold white on red" if hot else ("" if is_fault else "grey70")
        side = (s.faults.get(label) or {}).get("side") if is_fault else None
        if side is not None:
            label = f"{label}={side}"  # m cycles the dead side: show which one
        is_world = members[0].group == WORLD_GROUP
        world_hot = world_hot or (is_world and hot)
        tokens.append((Text.assemble((key, "bold cyan"), " ", (label, style)), is_world))
    every = _wrap([tok for tok, _ in tokens], width)
    if world_hot:
        return every
    without = _wrap([tok for tok, is_world in tokens if not is_world], width)
    return without if len(without) < len(every) else every


def _wrap(tokens: list[Text], width: int) -> list[Text]:
    lines: list[Text] = []
    current = Text()
    for tok in tokens:
        if current.cell_len and current.cell_len + 1 + tok.cell_len > width:
            lines.append(current)
            current = Text()
        if current.cell_len:
            current.append(" ")
        current.append_text(tok)
    if current.cell_len:
        lines.append(current)
    return lines


# ---------------------------------------------------------------------- the frame
def trace_rows(spare: int) -> int:
    """Rows of the pitch trace when trace and event log share ``spare`` rows (titles included).

    Odd, so that 0° has a row of its own; the fewest a scale fits in while the terminal is
    small (events first), up to half of the space on a tall one.
    """
    rows = min(_MAX_TRACE_ROWS, spare // 2 - 1) if spare > 10 else MIN_TRACE_ROWS
    return max(MIN_TRACE_ROWS, rows if rows % 2 else rows - 1)


def render(s: Snapshot, width: int, height: int) -> RenderableType:
    """One frame for a ``width``×``height`` terminal (80×24 is the designed minimum)."""
    legend = legend_lines(s, width)
    # (an empty Text is falsy, and Layout would draw its placeholder instead)
    status = Text(s.status or " ", "grey70", no_wrap=True, overflow="ellipsis")
    fixed = 1 + _TOP_ROWS + len(legend) + 1 + 1
    spare = max(4, height - fixed)
    trace_h = 1 + trace_rows(spare)  # its title line, then the trace
    log_h = max(2, spare - trace_h)
    layout = Layout()
    top = Layout(size=_TOP_ROWS)
    half = width // 2
    top.split_row(Layout(_board(s), size=half), Layout(_motors_rc(s, width - half)))
    layout.split_column(
        Layout(_header(s), size=1),
        top,
        Layout(_trace(s, width, trace_h), size=trace_h),
        Layout(_log(s, width, log_h), size=log_h),
        Layout(_console(s), size=1),
        Layout(Group(*legend), size=len(legend)),
        Layout(status, size=1),
    )
    return layout
