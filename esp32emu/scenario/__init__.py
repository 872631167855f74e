"""``esp32emu scenario FILE.toml [options] [-- CLIENT CMD...]``: timed steps against a fresh board.

The board runs as a real daemon subprocess on a pty in real time — what a client command
needs, and what a user watching the run expects. ``--virtual`` instead steps the same
firmware and plant in this process on a virtual clock (no pty, no client): a scenario that only
scripts the board then runs many times faster than real time, deterministically.

Exit status: 0 pass, 1 failed expectation, 2 bad scenario file (or bad arguments),
3 client command failed, 4 timeout (the scenario's ``timeout_s``, or the board not starting),
128 + N stopped by signal N. Several files (and globs, and ``--matrix``) run as one suite
(:mod:`esp32emu.scenario.suite`).
The file format is documented in ``docs/scenarios.md``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

from esp32emu.scenario.conditions import Condition, parse_condition
from esp32emu.scenario.model import Scenario, ScenarioError, Step, load_scenario, parse_scenario
from esp32emu.scenario.runner import (
    EXIT_BAD_FILE,
    EXIT_CLIENT,
    EXIT_FAILED,
    EXIT_PASS,
    EXIT_TIMEOUT,
    RunResult,
    run_scenario,
)

__all__ = [
    "EXIT_BAD_FILE", "EXIT_CLIENT", "EXIT_FAILED", "EXIT_PASS", "EXIT_TIMEOUT", "Condition", "RunResult",
    "Scenario", "ScenarioError", "Step", "load_scenario", "main", "parse_condition", "parse_scenario", "run",
]  # fmt: skip


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="esp32emu scenario",
        usage="esp32emu scenario FILE.toml [FILE|GLOB ...] [--pty | --link PATH] [--junit FILE] [--record FILE]"
        " [--seed N] [--matrix KEY=V1,V2 ...] [--fail-fast] [--virtual [--invariants] [--inject SPEC ...]]"
        " [-- CLIENT CMD...]",
        description="Run timed scenario files against fresh emulated boards.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""\
The client command after '--' runs alongside the board with ESP32EMU_PORT set to the port
(the --link path if given) and ESP32EMU_CONTROL to the control socket.

Several files (or quoted globs, 'checks/*.toml') run as one suite, each on a fresh board, one
after the other; --matrix runs each file once per combination. Every file is validated before
any board starts. A failed run does not stop the suite unless --fail-fast. One --junit file
holds a testsuite per run (a file that did not load is an error case naming the problem).
--record FILE records a single run to FILE, or each run of a suite to FILE-<run>.<ext>.
--matrix takes seed ranges (seed=1..100) and numeric profile keys (safety.arm_tilt_deg=5..15/3:
3 values from 5 to 15; those need --virtual). --inject lays a fault schedule over the steps,
FAULT[:KEY=VALUE,...]@START_MS[..CLEAR_MS] in scenario ms (docs/scenarios.md); --invariants
fails a run the moment the board breaks a safety invariant (docs/campaigns.md).
SIGTERM, SIGHUP and SIGINT stop the run cleanly: board and client stopped, temp files removed.

exit status: 0 pass, 1 failed expectation, 2 bad scenario file, 3 client failed, 4 timeout,
128+N stopped by signal N; a suite exits with the status of its first run that did not pass

examples:
  esp32emu scenario examples/checklist_arm_hold.toml
  esp32emu scenario examples/autonomous.toml --junit out/junit.xml
  esp32emu scenario 'examples/checklist_*.toml' --matrix seed=1,2,3 --junit out/junit.xml
  esp32emu scenario my.toml --link /tmp/esp32 -- python my_jetson_node.py
""",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario .toml files or globs (format: docs/scenarios.md)")
    p.add_argument("--pty", action="store_true", help="serve the board on a pty (the default)")
    p.add_argument("--link", metavar="PATH", help="keep a symlink PATH to the pty; ESP32EMU_PORT is PATH")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one testsuite per run)")
    p.add_argument("--record", metavar="FILE", help="record each run's streams from boot to end (.jsonl / .mcap)")
    p.add_argument("--seed", type=int, help="override the scenarios' seed")
    p.add_argument(
        "--matrix",
        nargs="+",
        action="extend",
        default=[],
        metavar="KEY=V1,V2",
        help="run each file once per combination; KEY is seed or profile (e.g. seed=1,2,3 profile=a,b)",
    )
    p.add_argument("--fail-fast", action="store_true", help="stop the suite at the first run that does not pass")
    p.add_argument("--virtual", action="store_true", help="run in-process on a virtual clock (no client)")
    p.add_argument(
        "--invariants", action="store_true", help="with --virtual: fail a run that breaks a safety invariant"
    )
    p.add_argument(
        "--inject",
        action="append",
        default=[],
        metavar="SPEC",
        help="with --virtual: set a fault at a scenario time, FAULT[:K=V,...]@START_MS[..CLEAR_MS] (repeatable)",
    )
    return p


def run(
    scenario: Scenario,
    *,
    client_cmd: list[str] | None = None,
    link: str | None = None,
    record: str | None = None,
    virtual: bool = False,
    invariants: bool = False,
    out: object = None,
) -> RunResult:
    """Start the board for ``scenario`` and run it (the library form of the command).

    ``invariants`` (virtual only) ends the run as failed the moment the board breaks one of the
    safety invariants of :mod:`esp32emu.invariants`.
    """
    from esp32emu.scenario.drivers import Driver, RealtimeDriver, VirtualDriver

    driver: Driver
    if virtual:
        driver = VirtualDriver(
            profile=scenario.profile,
            seed=scenario.seed,
            record=record,
            overrides=scenario.overrides,
            invariants=invariants,
        )
    else:
        driver = RealtimeDriver(profile=scenario.profile, seed=scenario.seed, link=link, record=record)
    return run_scenario(scenario, driver, client_cmd=client_cmd, out=out)  # type: ignore[arg-type]


def main(argv: Sequence[str]) -> int:
    """Entry point of ``esp32emu scenario``."""
    from esp32emu.scenario.runner import stop_on_signals

    with stop_on_signals():
        return _main(argv)


def _main(argv: Sequence[str]) -> int:
    from dataclasses import replace

    from esp32emu.errors import FaultError
    from esp32emu.scenario.schedule import parse_injection
    from esp32emu.scenario.suite import MATRIX_KEYS, expand_files, load_suite, parse_matrix

    args_in = list(argv)
    client: list[str] | None = None
    if "--" in args_in:
        cut = args_in.index("--")
        args_in, client = args_in[:cut], args_in[cut + 1 :] or None
    args = _parser().parse_args(args_in)

    def bad(msg: str) -> int:
        print(f"esp32emu scenario: {msg}", file=sys.stderr)
        return EXIT_BAD_FILE

    try:
        matrix = parse_matrix(args.matrix)
        schedule = tuple(parse_injection(spec) for spec in args.inject)
    except (ValueError, FaultError) as exc:
        return bad(str(exc))
    virtual_only = [
        flag
        for flag, given in (
            ("--inject", schedule),
            ("--invariants", args.invariants),
            ("a numeric profile key in --matrix", any(k not in MATRIX_KEYS for v in matrix for k in v)),
        )
        if given
    ]
    if virtual_only and not args.virtual:
        return bad(f"{virtual_only[0]} needs --virtual (the board on the virtual clock)")
    if args.seed is not None and any("seed" in v for v in matrix):
        return bad("give --seed or --matrix seed=..., not both")
    try:
        files = expand_files(args.files)
    except ScenarioError as exc:
        return bad(f"bad scenario file: {exc}")
    entries = load_suite(files, matrix, seed=args.seed)
    if schedule:
        for e in entries:
            e.scenario = replace(e.scenario, schedule=schedule) if e.scenario is not None else None
    broken = [e for e in entries if e.error]
    for e in broken:
        print(f"esp32emu scenario: bad scenario file: {e.error}", file=sys.stderr)
    if not broken and args.virtual and (client or any(e.scenario and e.scenario.client for e in entries)):
        return bad("--virtual cannot run a client command (it has no pty)")
    problem = _output_problem(args, entries)
    if problem is not None:
        return bad(problem)
    if broken:
        for e in entries:
            e.skipped = "not run: another file of the suite is invalid" if not e.error else ""
        return _write_junit(args.junit, entries) or EXIT_BAD_FILE
    return _run_suite(entries, args, client)


def _output_problem(args: argparse.Namespace, entries: list[Any]) -> str | None:
    """Why ``--junit`` or a run's ``--record`` file could not be written, found before any run
    (not after a long suite has passed)."""
    from esp32emu.errors import EmuError
    from esp32emu.junit_file import check_junit_path
    from esp32emu.record import check_record_path
    from esp32emu.scenario.suite import record_path

    try:
        if args.junit:
            check_junit_path(args.junit)
        for entry in entries if args.record else ():
            if not entry.error:
                check_record_path(record_path(args.record, entry, len(entries) > 1))
    except EmuError as exc:
        return str(exc)
    return None


def _run_suite(entries: list[Any], args: argparse.Namespace, client: list[str] | None) -> int:
    from esp32emu.errors import EmuError
    from esp32emu.scenario.runner import stop_requested
    from esp32emu.scenario.suite import record_path
    from esp32emu.testing.handle import StartError

    many = len(entries) > 1
    code = EXIT_PASS
    for i, entry in enumerate(entries):
        signum = stop_requested()
        if signum is not None or (args.fail_fast and code != EXIT_PASS):
            why = "the suite was stopped by a signal" if signum is not None else "--fail-fast after a failed run"
            for rest in entries[i:]:
                rest.skipped = f"not run: {why}"
            if signum is not None and code == EXIT_PASS:
                code = 128 + signum
            break
        record = record_path(args.record, entry, many) if args.record else None
        if many:
            print(f"== {entry.label} ({i + 1}/{len(entries)})", flush=True)
        try:
            entry.result = run(
                entry.scenario,
                client_cmd=client,
                link=args.link,
                record=record,
                virtual=args.virtual,
                invariants=args.invariants,
            )
        except StartError as exc:
            print(f"esp32emu scenario: the board did not start: {exc}", file=sys.stderr)
            entry.error, run_code = f"the board did not start: {exc}", EXIT_TIMEOUT
        except EmuError as exc:
            print(f"esp32emu scenario: {exc}", file=sys.stderr)
            entry.error, run_code = str(exc), EXIT_BAD_FILE
        else:
            run_code = entry.result.exit_code
        if code == EXIT_PASS:
            code = run_code
    if many:
        ran = [e for e in entries if e.result is not None]
        passed = sum(1 for e in ran if e.result.passed)
        print(
            f"suite: {passed}/{len(entries)} runs passed"
            + (f", {len(entries) - len(ran)} not run" if len(ran) < len(entries) else "")
            + f" (exit {code})"
        )
    return _write_junit(args.junit, entries) or code


def _write_junit(path: str | None, entries: list[Any]) -> int:
    """Write the report; 0, or :data:`EXIT_BAD_FILE` (with a message) if it cannot be written."""
    if not path:
        return 0
    from esp32emu.junit_file import JunitPathError
    from esp32emu.scenario.junit import write_suite_junit

    try:
        write_suite_junit(entries, path)
    except JunitPathError as exc:
        print(f"esp32emu scenario: {exc}", file=sys.stderr)
        return EXIT_BAD_FILE
    return 0
