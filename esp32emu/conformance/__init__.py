"""``esp32emu conformance PORT``: the arming Testing Checklist against any serial port.

The ten checklist items are scenario files (``checks/*.toml``, the format of
``esp32emu scenario``) run one after another on one open port — the emulator's pty, a tap's
pty, or a real ``/dev/esp32``. Time 0 of each is its own start, on a board that is already
running: before each check the board is brought to rest (``D``, ``Z``, heartbeats; with a
control socket also every fault cleared, RC off and the robot held upright) and the check waits
for calibrated, disarmed, level telemetry.

Steps the serial line cannot do — the RC transmitter, tilting or pushing the robot, the reset
button — go through the control socket when there is one (``--control``, or discovered: see
:func:`~esp32emu.conformance.port.discover_control`). Without one they are asked of the person
at the terminal: do it, then press Enter (``s`` skips, no answer within ``--prompt-timeout``
skips). A person is slower than a socket, so in that mode the expectations that follow a
prompted step get ``PERSON_SLACK_MS`` more time and an ``expect_not`` right after one (a
timing bound no hand can keep) is left out; steps with no physical equivalent (``imu_uncal``)
skip the check.

Exit status: 0 no check failed (skips allowed unless ``--strict``), 1 a check failed, 2 bad
arguments or the port cannot be opened.
"""

from __future__ import annotations

import argparse
import io
import sys
import time
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, TextIO

from esp32emu.errors import ControlError, EmuError
from esp32emu.junit_file import check_junit_path, write_junit_file
from esp32emu.scenario.model import Scenario, load_scenario
from esp32emu.scenario.runner import RunResult, run_scenario

__all__ = ["CHECK_DIR", "CheckResult", "load_checks", "main", "run_checks"]

CHECK_DIR = Path(__file__).resolve().parent / "checks"
#: Extra window for an expectation that follows a step a person did by hand.
PERSON_SLACK_MS = 10_000.0
#: How long the board may take to settle (calibrated, disarmed, level) before a check.
SETTLE_S = 20.0
_PHYSICAL = ("rc", "fault", "clear", "push", "hold", "release", "reset")


@dataclass
class CheckResult:
    """One checklist item: ``pass``, ``fail`` or ``skipped``, with the evidence."""

    name: str
    item: str
    status: str
    evidence: str
    detail: str = ""
    seconds: float = 0.0


def load_checks(names: Sequence[str] = ()) -> list[Scenario]:
    """The shipped checks in checklist order (``names`` picks some by scenario name)."""
    checks = [load_scenario(p) for p in sorted(CHECK_DIR.glob("*.toml"))]
    if names:
        known = {c.name for c in checks}
        unknown = [n for n in names if n not in known]
        if unknown:
            raise EmuError(f"unknown check {', '.join(unknown)} (checks: {', '.join(sorted(known))})")
        checks = [c for c in checks if c.name in names]
    return checks


def for_person(sc: Scenario) -> Scenario:
    """The check as a person can do it: more time after hand-made steps, no tight expect_not."""
    steps = []
    after_hand = False
    for step in sc.steps:
        if step.action in _PHYSICAL:
            after_hand = True
        elif step.action == "expect" and after_hand:
            step = replace(step, within=step.within + PERSON_SLACK_MS)
        elif step.action == "expect_not" and after_hand:
            continue
        elif step.action not in ("expect", "expect_not"):
            after_hand = False
        steps.append(step)
    return replace(sc, steps=tuple(steps))


# ====================================================================== running
def _settle(link: Any, control: str | None, prompter: Any) -> tuple[str, str] | None:
    """Bring the board to rest: None when calibrated, disarmed and level, else (status, why).

    A board that will not disarm, calibrate or drop its e-stop latch fails. A robot that is not
    upright (it fell after a disarm, nobody holds it) or still hears the RC transmitter needs
    hands: with a control socket the emulator's robot is held and its RC switched off (the
    check waits out the failsafe that follows); at a terminal the person is asked; otherwise
    the check is skipped.
    """
    from esp32emu.conformance.port import CONTROL_TIMEOUT_S
    from esp32emu.control.client import ControlClient

    if control:
        try:
            with ControlClient(control, timeout=CONTROL_TIMEOUT_S) as client:
                # RC off first: clearing rc_loss with the link up would bring the frames back
                client.request("rc", up=False, channels={"5": 988, "6": 1500})
                for name in client.request("state")["state"].get("faults", {}):
                    client.request("clear", name=name)
                client.request("hold", deg=0.0)
        except ControlError as exc:
            return "fail", f"control socket: {exc}"
    deadline = time.monotonic() + SETTLE_S
    asked = False
    n = len(link.telemetry)
    last: dict[str, Any] = {}
    while time.monotonic() < deadline:
        for line in ("D", "Z", "H"):
            link.send(line)
        time.sleep(0.2)
        fresh = link.telemetry[n:]
        n = len(link.telemetry)
        if not fresh:
            continue
        last = fresh[-1]
        ready = last.get("st") == "DISARMED" and last.get("cal") == 1 and not last.get("es")
        # upright, and no RC link (a failsafe still pending would disarm the next check)
        level = abs(float(last.get("p", 99))) < 5 and abs(float(last.get("r", 99))) < 5
        quiet = last.get("rc") != "LIVE"
        if ready and level and quiet:
            return None
        if ready and not control and not asked and time.monotonic() > deadline - SETTLE_S + 2:
            what = f"p={last.get('p')}" if not level else "the RC link is live"
            if prompter is None or not prompter.interactive:
                return "skipped", f"the robot is not at rest ({what}): needs a person or --control"
            asked = True
            if not prompter.ask("Put the robot upright on its stand, RC transmitter off", lambda: link.send("H")):
                return "skipped", "the person did not put the robot at rest"
            deadline = time.monotonic() + SETTLE_S
    return "fail", (
        f"board not at rest after {SETTLE_S:g} s (want DISARMED, cal=1, es=0, |p|,|r| < 5, rc not LIVE); "
        f"last telemetry: {last or 'none'}"
    )


def _evidence(res: RunResult) -> tuple[str, str]:
    """(one-line evidence, detail) from a scenario run."""
    failed = next((r for r in res.steps if r.status == "fail"), None)
    if failed is not None:
        return f"#{failed.step.index} {failed.step.describe()}: {failed.message}", failed.detail
    passed = [r for r in res.steps if r.status == "pass"]
    if not passed:
        return res.reason or "nothing checked", ""
    shown = "; ".join(f"{r.step.describe()} ({r.message})" for r in passed[-2:])
    return f"{len(passed)} expectations held; {shown}", ""


def run_checks(
    port: str,
    *,
    control: str | None = None,
    discover: bool = True,
    checks: Sequence[Scenario] | None = None,
    prompt_timeout_s: float = 60.0,
    stdin: TextIO | None = None,
    out: TextIO | None = None,
    verbose: bool = False,
) -> tuple[list[CheckResult], str | None]:
    """Run the checks on ``port``; returns the results and the control socket used (if any)."""
    from esp32emu.conformance.port import PortDriver, PortLink, Prompter, discover_control

    out = out or sys.stdout
    link = PortLink(port)
    results: list[CheckResult] = []
    try:
        ctl = discover_control(link, control) if (control or discover) else None
        prompter = None if ctl else Prompter(timeout_s=prompt_timeout_s, stdin=stdin, out=out)
        for sc in checks if checks is not None else load_checks():
            item = sc.description or sc.name
            t0 = time.monotonic()
            unsettled = _settle(link, ctl, prompter)
            if unsettled and not link.telemetry:
                raise EmuError(f"no telemetry from {port} in {SETTLE_S:g} s: not a board speaking the json dialect?")
            if unsettled:
                results.append(CheckResult(sc.name, item, *unsettled, seconds=time.monotonic() - t0))
                _print(out, results[-1])
                continue
            driver = PortDriver(link, control=ctl, prompter=prompter)
            log = io.StringIO()
            res = run_scenario(sc if ctl else for_person(sc), driver, out=log)
            evidence, detail = _evidence(res)
            if driver.skipped:
                status, evidence = "skipped", driver.skipped
            else:
                status = "pass" if res.passed else "fail"
            if verbose:
                out.write(log.getvalue())
            results.append(CheckResult(sc.name, item, status, evidence, detail, time.monotonic() - t0))
            _print(out, results[-1])
        _settle(link, ctl, None)  # leave the board at rest
    finally:
        link.close()
    return results, ctl


def _print(out: TextIO, r: CheckResult) -> None:
    tag = {"pass": "PASS", "fail": "FAIL", "skipped": "SKIP"}[r.status]
    out.write(f"  {tag}  {r.item}  [{r.name}, {r.seconds:.1f} s]\n        {r.evidence}\n")
    if r.detail and r.status == "fail":
        out.write("".join(f"        {line}\n" for line in r.detail.splitlines()))
    out.flush()


def write_junit(results: Sequence[CheckResult], path: str, *, port: str) -> None:
    """One ``<testcase>`` per checklist item."""
    suites = ET.Element("testsuites")
    suite = ET.SubElement(
        suites,
        "testsuite",
        name="conformance",
        tests=str(len(results)),
        failures=str(sum(r.status == "fail" for r in results)),
        skipped=str(sum(r.status == "skipped" for r in results)),
        errors="0",
    )
    ET.SubElement(ET.SubElement(suite, "properties"), "property", name="port", value=port)
    for r in results:
        case = ET.SubElement(suite, "testcase", classname="conformance", name=r.item, time=f"{r.seconds:.3f}")
        if r.status == "fail":
            ET.SubElement(case, "failure", message=r.evidence, type="CheckFailed").text = r.detail
        elif r.status == "skipped":
            ET.SubElement(case, "skipped", message=r.evidence)
        else:
            ET.SubElement(case, "system-out").text = r.evidence
    write_junit_file(suites, path)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="esp32emu conformance",
        description="Run the arming Testing Checklist against a serial port (emulator or real board).",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""\
Without a control socket, RC, tilt and reset steps are asked of the person at the terminal.

exit status: 0 no check failed, 1 a check failed (or was skipped, with --strict), 2 bad input

examples:
  esp32emu conformance /tmp/esp32                      # an emulator (its socket is found)
  esp32emu conformance /dev/esp32 --junit conf.xml     # a real board, a person at the keys
""",
    )
    p.add_argument("port", help="the board's serial port (a pty, a --link, /dev/esp32)")
    p.add_argument("--control", metavar="PATH", help="control socket of the emulator behind PORT")
    p.add_argument("--no-discover", action="store_true", help="do not look for an emulator's control socket")
    p.add_argument("--check", action="append", default=[], metavar="NAME", help="run only this check (repeatable)")
    p.add_argument("--prompt-timeout", type=float, default=60.0, metavar="S", help="seconds a prompt waits")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report")
    p.add_argument("--strict", action="store_true", help="a skipped check fails the run")
    p.add_argument("-v", "--verbose", action="store_true", help="print every step of every check")
    return p


def main(argv: Sequence[str]) -> int:
    """Entry point of ``esp32emu conformance``."""
    parser = _parser()
    args = parser.parse_args(list(argv))
    if args.prompt_timeout <= 0:
        parser.print_usage(sys.stderr)
        print("esp32emu conformance: --prompt-timeout must be positive", file=sys.stderr)
        return 2
    out = sys.stdout
    try:
        if args.junit:
            check_junit_path(args.junit)  # before the checks, not after a person has stepped through them
        checks = load_checks(args.check)
        out.write(f"conformance {args.port}: {len(checks)} checks of the Testing Checklist\n")
        out.flush()
        results, ctl = run_checks(
            args.port,
            control=args.control,
            discover=not args.no_discover,
            checks=checks,
            prompt_timeout_s=args.prompt_timeout,
            verbose=args.verbose,
        )
    except EmuError as exc:
        print(f"esp32emu conformance: {exc}", file=sys.stderr)
        return 2
    counts = {s: sum(r.status == s for r in results) for s in ("pass", "fail", "skipped")}
    how = f"control socket {ctl}" if ctl else "no control socket: physical steps asked of a person"
    out.write(
        f"{'PASS' if not counts['fail'] else 'FAIL'}: {counts['pass']} passed, {counts['fail']} failed, "
        f"{counts['skipped']} skipped ({how})\n"
    )
    if args.junit:
        try:
            write_junit(results, args.junit, port=args.port)
        except EmuError as exc:
            print(f"esp32emu conformance: {exc}", file=sys.stderr)
            return 2
    if counts["fail"] or (args.strict and counts["skipped"]):
        return 1
    return 0
