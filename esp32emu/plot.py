"""``esp32emu plot FILE -o out.png``: a recording on one time axis, for a CI artifact or a bug report.

Five stacked panels sharing the emulator-time axis (seconds since the emulator started, so
board resets do not fold the axis back): the firmware's pitch and roll estimate beside the
true pitch, motor frames left/right, the blended drive setpoint (speed, steer), measured
speed ``v`` beside the true speed, and the arming state as coloured bands with e-stop/kill
marks. Fault set/clear and other control actions are vertical markers across every panel,
labelled on the top one.

matplotlib (the ``plot`` extra) is imported only when a plot is drawn, with the Agg backend
so it works on a headless CI runner.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from esp32emu.record import Record, RecordError, Warn, read_recording
from esp32emu.streams import Stream

__all__ = ["Series", "collect", "main", "plot_recording"]

#: Events worth a mark on the state timeline (the rest is visible as state changes).
_MARKED_EVENTS = ("estop", "estop_cleared", "disarmed", "arm_refused", "arm_aborted", "boot")
_STATE_COLOURS = {"CAL": "#c7c7c7", "DISARMED": "#9ecae1", "ARMING": "#fdd49e", "ARMED": "#a1d99b"}


@dataclass
class Series:
    """The columns the plot needs, pulled out of a recording."""

    tel_t: list[float] = field(default_factory=list)
    pitch: list[float] = field(default_factory=list)
    speed: list[float] = field(default_factory=list)  # measured wheel speed v, m/s
    roll: list[float] = field(default_factory=list)
    spd: list[float] = field(default_factory=list)
    steer: list[float] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    estop: list[int] = field(default_factory=list)
    kill: list[int] = field(default_factory=list)
    motor_t: list[float] = field(default_factory=list)
    left: list[int] = field(default_factory=list)
    right: list[int] = field(default_factory=list)
    truth_t: list[float] = field(default_factory=list)
    true_pitch: list[float] = field(default_factory=list)
    true_speed: list[float] = field(default_factory=list)
    markers: list[tuple[float, str, bool]] = field(default_factory=list)  # (s, label, is_fault_set)
    events: list[tuple[float, str]] = field(default_factory=list)
    profile: str = ""


def _nan(x: Any) -> float:
    return float("nan") if x is None else float(x)


#: Control records drawn as no marker (RC moves constantly; a tap's client/modem/summary records).
_UNMARKED = ("rc", "client", "modem", "tap")


def _control_label(data: dict[str, Any]) -> tuple[str, bool]:
    action = data.get("action", "?")
    if action == "port":  # a tap's board port vanished or came back
        return f"port {data.get('state')}", data.get("state") == "lost"
    if action == "fault":
        params = " ".join(f"{k}={v}" for k, v in (data.get("params") or {}).items())
        if data.get("set"):
            return f"fault {data.get('fault')} {params}".rstrip(), True
        return f"clear {data.get('fault')}", False
    if action == "rc":
        return ("rc " + ("up" if data.get("up") else "down") if not data.get("channels") else "rc ch"), False
    if action in ("push", "hold"):
        return f"{action} {data.get('ns', data.get('deg'))}", False
    return str(action), False


def collect(records: Iterable[Record]) -> Series:
    """Sort a recording's records into plot columns (times in seconds)."""
    s = Series()
    tel_motor: list[tuple[float, int, int]] = []
    for rec in records:
        ts = rec.ts / 1000
        if rec.stream == Stream.TELEMETRY:
            d = rec.data
            if "ml" in d and "mr" in d:
                tel_motor.append((ts, int(d["ml"]), int(d["mr"])))
            s.tel_t.append(ts)
            s.pitch.append(_nan(d.get("p")))
            s.roll.append(_nan(d.get("r")))
            s.speed.append(_nan(d.get("v")))
            s.spd.append(_nan(d.get("spd")))
            s.steer.append(_nan(d.get("str")))
            s.state.append(str(d.get("st", "?")))
            s.estop.append(int(d.get("es") or 0))
            s.kill.append(int(d.get("kill") or 0))
        elif rec.stream == Stream.TRUTH and isinstance(rec.data, dict):
            s.truth_t.append(ts)
            s.true_pitch.append(_nan(rec.data.get("pitch")))
            s.true_speed.append(_nan(rec.data.get("v")))
        elif rec.stream == Stream.MOTOR:
            s.motor_t.append(ts)
            s.left.append(int(rec.data["l"]))
            s.right.append(int(rec.data["r"]))
        elif rec.stream == Stream.CONTROL and isinstance(rec.data, dict) and rec.data.get("action") not in _UNMARKED:
            label, is_set = _control_label(rec.data)
            s.markers.append((ts, label, is_set))
        elif rec.stream == Stream.EVENT:
            s.events.append((ts, str(rec.data.get("ev"))))
        elif rec.stream == Stream.META:
            s.profile = str(rec.data.get("profile", ""))
    if not s.motor_t:  # a tap recording: frames never cross the serial line, telemetry's ml/mr do
        for ts, left, right in tel_motor:
            s.motor_t.append(ts)
            s.left.append(left)
            s.right.append(right)
    return s


def _state_spans(t: Sequence[float], states: Sequence[str]) -> list[tuple[float, float, str]]:
    spans: list[tuple[float, float, str]] = []
    for i, (ti, st) in enumerate(zip(t, states, strict=True)):
        end = t[i + 1] if i + 1 < len(t) else ti
        if spans and spans[-1][2] == st:
            spans[-1] = (spans[-1][0], end, st)
        else:
            spans.append((ti, end, st))
    return spans


def plot_recording(
    path: str | Path,
    out: str | Path,
    *,
    width: int = 1600,
    height: int = 1000,
    dpi: int = 100,
    title: str | None = None,
    warn: Warn | None = None,
) -> Path:
    """Draw ``path`` (a ``.jsonl``/``.mcap`` recording) to the PNG ``out``, ``width``×``height`` px.

    A recording without telemetry raises :class:`RecordError` and writes nothing: five empty
    panels would pass for a plot in a CI artifact while saying nothing. ``warn`` is told when
    the recording was read only in part (see :func:`read_recording`).
    """
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        raise RecordError("esp32emu plot needs matplotlib: pip install 'esp32emu[plot]'") from None
    s = collect(read_recording(path, warn=warn))
    if not s.tel_t:
        raise RecordError(f"{path}: no telemetry to plot (is it a recording of a board in the json dialect?)")
    fig, axes = plt.subplots(
        5,
        1,
        sharex=True,
        figsize=(width / dpi, height / dpi),
        dpi=dpi,
        gridspec_kw={"height_ratios": [3, 3, 2, 2, 1]},
    )
    ax_p, ax_m, ax_d, ax_v, ax_s = axes
    ax_p.plot(s.tel_t, s.pitch, label="pitch estimate p (firmware)", color="tab:blue", lw=1)
    if s.truth_t:
        ax_p.plot(s.truth_t, s.true_pitch, label="true pitch (physics)", color="black", lw=0.9, ls=":")
    ax_p.plot(s.tel_t, s.roll, label="roll estimate r", color="tab:gray", lw=0.8, alpha=0.7)
    ax_p.set_ylabel("angle (deg)")
    ax_m.step(s.motor_t, s.left, where="post", label="left ml", color="tab:red", lw=1)
    ax_m.step(s.motor_t, s.right, where="post", label="right mr", color="tab:green", lw=1, alpha=0.8)
    ax_m.set_ylabel("motor command\n(±1000 = full duty)")
    ax_d.step(s.tel_t, s.spd, where="post", label="speed setpoint spd", color="tab:purple", lw=1)
    ax_d.step(s.tel_t, s.steer, where="post", label="steer setpoint str", color="tab:orange", lw=1)
    ax_d.set_ylabel("drive setpoint\n(±1000)")
    ax_v.plot(s.tel_t, s.speed, label="measured speed v (wheel odometry)", color="tab:cyan", lw=1)
    if s.truth_t:
        ax_v.plot(s.truth_t, s.true_speed, label="true speed (physics)", color="black", lw=0.9, ls=":")
    ax_v.set_ylabel("speed (m/s)")
    for start, end, st in _state_spans(s.tel_t, s.state):
        ax_s.axvspan(start, end, color=_STATE_COLOURS.get(st, "#eeeeee"), lw=0)
        if end - start > 0:
            ax_s.text((start + end) / 2, 0.5, st, ha="center", va="center", fontsize=8, clip_on=True)
    for series, y, colour, name in ((s.estop, 0.15, "black", "e-stop"), (s.kill, 0.85, "tab:red", "kill")):
        xs = [t for t, v in zip(s.tel_t, series, strict=True) if v]
        if xs:
            ax_s.plot(xs, [y] * len(xs), "|", color=colour, label=name, ms=6)
    for ts, name in s.events:
        if name in _MARKED_EVENTS:
            ax_s.annotate(
                name,
                (ts, 1.0),
                xycoords=("data", "axes fraction"),
                fontsize=7,
                rotation=30,
                va="bottom",
                ha="left",
                color="dimgray",
            )
            ax_s.plot([ts], [0.97], "v", color="dimgray", ms=4)
    ax_s.set_yticks([])
    ax_s.set_ylim(0, 1)
    ax_s.set_ylabel("state")
    ax_s.set_xlabel("emulator time (s)")
    for i, (ts, label, is_set) in enumerate(s.markers):
        colour = "tab:red" if is_set else "tab:olive"
        for ax in axes:
            ax.axvline(ts, color=colour, ls="--", lw=0.9, alpha=0.8)
        # Horizontal labels on a white box, staggered so neighbours do not overprint.
        ax_p.annotate(
            label,
            (ts, 0.97 - 0.11 * (i % 4)),
            xycoords=("data", "axes fraction"),
            fontsize=9,
            fontweight="bold" if is_set else "normal",
            va="top",
            ha="left",
            color=colour,
            bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": colour, "alpha": 0.85},
        )
    for ax in axes[:4]:
        ax.grid(True, alpha=0.3)
        ax.legend(loc="upper left", fontsize=7)
    if any(s.estop) or any(s.kill):
        ax_s.legend(loc="upper right", fontsize=7)
    fig.suptitle(title or f"{Path(path).name}" + (f" ({s.profile})" if s.profile else ""), fontsize=10)
    fig.tight_layout()
    out_path = Path(out)
    fig.savefig(out_path, dpi=dpi, format="png")
    plt.close(fig)
    return out_path


def _size(text: str) -> tuple[int, int]:
    w, sep, h = text.lower().partition("x")
    if not sep or not w.isdigit() or not h.isdigit() or int(w) < 200 or int(h) < 200:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, each ≥ 200, got {text!r}")
    return int(w), int(h)


def main(argv: Sequence[str]) -> int:
    """Entry point of ``esp32emu plot``."""
    p = argparse.ArgumentParser(prog="esp32emu plot", description="Draw a recording (.jsonl or .mcap) to a PNG.")
    p.add_argument("file", help="recording made with --record")
    p.add_argument("-o", "--output", help="PNG to write (default: FILE with .png)")
    p.add_argument("--size", type=_size, default=(1600, 1000), metavar="WxH", help="pixels (default 1600x1000)")
    p.add_argument("--title", help="figure title")
    args = p.parse_args(argv)
    out = args.output or str(Path(args.file).with_suffix(".png"))

    def warn(message: str) -> None:
        print(f"esp32emu plot: warning: {message}", file=sys.stderr)

    try:
        written = plot_recording(args.file, out, width=args.size[0], height=args.size[1], title=args.title, warn=warn)
    except (RecordError, OSError) as exc:  # a bad file or a missing extra: exit 2, like the other commands
        print(f"esp32emu plot: {exc}", file=sys.stderr)
        return 2
    print(written)
    return 0
