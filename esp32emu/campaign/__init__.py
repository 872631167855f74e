"""``esp32emu campaign FILE.toml [FILE ...] --matrix KEY=SPEC ...``: thousands of virtual-clock runs.

A scenario answers "does this sequence pass once"; a campaign runs the same files under every
seed, profile, profile value and random fault schedule asked for, each run on the virtual clock
with the firmware's safety invariants checked on every output (:mod:`esp32emu.invariants`),
spread over local worker processes (``--workers N``) or a Dask cluster (``--dask``). Each
failure gets a one-line ``esp32emu scenario`` command that reproduces it bit-identically; with
``--faults random:N`` its schedule is first shrunk to a smaller one that still fails.

Exit status: 0 every run passed, 1 a run failed (an expectation, an invariant, a timeout),
2 bad input, 130 stopped by Ctrl-C. The user's guide is ``docs/campaigns.md``.
"""

from __future__ import annotations

import argparse
import re
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from esp32emu.scenario.runner import EXIT_BAD_FILE, EXIT_FAILED, EXIT_PASS

__all__ = ["main"]

#: Reproduce commands printed at the end beyond the shrunk ones (all are in the results file).
SHOWN_FAILURES = 10


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="esp32emu campaign",
        usage="esp32emu campaign FILE.toml [FILE|GLOB ...] [--matrix KEY=SPEC ...] [--faults random:N]"
        " [--workers N | --dask tcp://HOST:PORT] [--junit FILE] [--results FILE] [--seed S] [--shrink N]",
        description="Run scenario files many times on the virtual clock, across cores or a Dask cluster.",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="""\
--matrix KEY=SPEC: seed=1..10000 (ranges and lists), profile=a,b, or a numeric profile key
SECTION.KEY=A..B/N (N values from A to B) or a list; every combination runs.
--faults random:N: N random fault schedules per combination, drawn from the fault catalogue,
reproducible from --seed. Every run checks the firmware's safety invariants on every output.
A failure prints an 'esp32emu scenario ...' command that reproduces it; a failing fault
schedule is shrunk first (the first --shrink failures, default 10).

exit status: 0 all runs passed, 1 a run failed, 2 bad input, 130 stopped by Ctrl-C

examples:
  esp32emu campaign examples/checklist_arm_hold.toml --matrix seed=1..200 --faults random:5
  esp32emu campaign 'examples/checklist_*.toml' --matrix seed=1..50 profile=esp32s3-balance,legacy-rc-only \\
      --workers 2 --junit out/campaign.xml --results out/campaign.jsonl
  esp32emu campaign my.toml --matrix seed=1..10000 --faults random:1 --dask tcp://10.0.0.5:8786
""",
    )
    p.add_argument("files", nargs="+", metavar="FILE", help="scenario .toml files or globs (docs/scenarios.md)")
    p.add_argument("--matrix", nargs="+", action="extend", default=[], metavar="KEY=SPEC", help="what to vary")
    p.add_argument("--faults", metavar="random:N", help="N random fault schedules per matrix combination")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=_positive, metavar="N", help="local worker processes (default: cores)")
    where.add_argument("--dask", metavar="tcp://HOST:PORT", help="run on the Dask scheduler at this address")
    p.add_argument("--junit", metavar="FILE", help="write a JUnit XML report (one test case per run)")
    p.add_argument("--results", metavar="FILE", help="write a JSONL line per run")
    p.add_argument("--seed", type=int, default=0, help="seed of the random fault schedules (default 0)")
    p.add_argument("--shrink", type=int, default=10, metavar="N", help="shrink the first N failures (default 10)")
    return p


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number ≥ 1, got {text!r}")
    return n


def _faults_per_cell(text: str | None) -> int:
    if text is None:
        return 0
    m = re.fullmatch(r"random:(\d+)", text)
    if m is None or int(m[1]) < 1:
        raise ValueError(f"--faults {text!r}: expected random:N with N ≥ 1")
    return int(m[1])


def main(argv: Sequence[str]) -> int:
    """Entry point of ``esp32emu campaign``."""
    from esp32emu.campaign.plan import plan_runs
    from esp32emu.errors import EmuError
    from esp32emu.junit_file import check_junit_path
    from esp32emu.scenario.model import ScenarioError
    from esp32emu.scenario.suite import expand_files, load_suite, parse_matrix

    args = _parser().parse_args(list(argv))

    def bad(msg: str) -> int:
        print(f"esp32emu campaign: {msg}", file=sys.stderr)
        return EXIT_BAD_FILE

    try:
        matrix = parse_matrix(args.matrix)
        faults = _faults_per_cell(args.faults)
        files = expand_files(args.files)
    except (ValueError, ScenarioError) as exc:
        return bad(str(exc))
    entries = load_suite(files, matrix)
    broken = [e for e in entries if e.error]
    if broken:
        for msg in dict.fromkeys(e.error for e in broken):
            print(f"esp32emu campaign: bad scenario file: {msg}", file=sys.stderr)
        return EXIT_BAD_FILE
    with_client = sorted({e.path for e in entries if e.scenario is not None and e.scenario.client})
    if with_client:
        return bad(f"{with_client[0]}: a campaign runs on the virtual clock and cannot run a [client] command")
    try:
        if args.junit:
            check_junit_path(args.junit)
        if args.results:
            from esp32emu.campaign.report import check_results_path

            check_results_path(args.results)
    except EmuError as exc:
        return bad(str(exc))
    specs = plan_runs(entries, faults=faults, seed=args.seed)
    texts = {path: Path(path).read_text(encoding="utf-8") for path in dict.fromkeys(s.path for s in specs)}
    try:
        executor = _executor(args)
    except EmuError as exc:
        return bad(str(exc))
    try:
        return _run(args, executor, texts, specs)
    except KeyboardInterrupt:  # Ctrl-C: the workers are let go below; what completed is in --results
        print("esp32emu campaign: stopped by SIGINT", file=sys.stderr)
        return 128 + 2
    finally:
        executor.close()


def _executor(args: argparse.Namespace) -> Any:
    from esp32emu.campaign.executors import DaskExecutor, LocalExecutor

    return DaskExecutor(args.dask) if args.dask else LocalExecutor(args.workers)


def _run(args: argparse.Namespace, executor: Any, texts: dict[str, str], specs: list[Any]) -> int:
    from rich.console import Console

    from esp32emu.campaign.report import ResultsFile, reproduce_command
    from esp32emu.campaign.shrink import shrink_failures
    from esp32emu.campaign.view import print_summary, progress_bar

    out = Console(highlight=False, soft_wrap=True)
    out.print(f"campaign: {len(specs)} runs of {len(texts)} file(s) on {executor.where}, seed {args.seed}")
    results = (
        ResultsFile(args.results, {"seed": args.seed, "runs": len(specs), "argv": sys.argv[1:]})
        if args.results
        else None
    )
    wall0 = time.monotonic()
    failed = 0
    with progress_bar(len(specs)) as bar:

        def done(records: list[dict[str, Any]]) -> None:
            nonlocal failed
            for r in records:
                if r["outcome"] != "pass":
                    failed += 1
                    r["reproduce"] = reproduce_command(specs[r["run"]])
            bar.advance(len(records), failed)
            if results is not None:
                results.write(records)

        records = executor.run(texts, specs, done)
    wall = time.monotonic() - wall0
    failures = [(specs[r["run"]], r) for r in records if r["outcome"] != "pass"]
    shrunk: dict[int, Any] = {}
    to_shrink = [f for f in failures if f[0].schedule][: max(0, args.shrink)]
    if to_shrink:
        out.print(f"shrinking {len(to_shrink)} failing fault schedule(s)...")
        shrunk = shrink_failures(executor, texts, to_shrink, lambda _records: None)
        for run, (spec, record) in shrunk.items():
            records[run]["shrunk"] = {
                "faults": record["faults"],
                "reason": record["reason"],
                "board_ms": record["board_ms"],
                "reproduce": reproduce_command(spec),
            }
            if results is not None:
                results.write([{"run": run, "shrunk": records[run]["shrunk"]}])
    if results is not None:
        results.close()
    print_summary(out, records, wall, len(specs) / wall if wall > 0 else 0.0, shown=SHOWN_FAILURES)
    if args.junit:
        from esp32emu.campaign.report import junit_xml
        from esp32emu.junit_file import JunitPathError, write_junit_file

        try:
            write_junit_file(junit_xml(records, wall), args.junit)
        except JunitPathError as exc:
            print(f"esp32emu campaign: {exc}", file=sys.stderr)
            return EXIT_BAD_FILE
    return EXIT_FAILED if failures else EXIT_PASS
