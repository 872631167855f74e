"""The serial-client table: every real client x every check, as measured by the e2e tests.

    python -m stress.client_table [-n WORKERS] [--junit FILE] [--from-junit FILE]

Runs ``tests/e2e/test_clients.py`` and ``tests/e2e/test_terminal_clients.py`` with pytest
(``--junitxml``) and prints a markdown table: one row per client, one column per check, each
cell ``works`` (the test passed), ``fails`` (it failed or errored), ``skipped`` (never counted
as working) or ``n/a`` (no such test: the check does not apply to that client, e.g. a baud on
``socket://``). The tests are named ``test_CHECK[CLIENT]``, so the table is read straight off
their results; ``--from-junit`` prints the table of an earlier run without running anything.
Exit status 0 when no cell fails.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

__all__ = ["CHECKS", "CLIENTS", "main", "parse_junit", "table"]

MODULES = ("tests/e2e/test_clients.py", "tests/e2e/test_terminal_clients.py")

#: test function -> column heading, in column order.
CHECKS = {
    "test_session": "session (H, A -> armed ~500 ms, C, E, Z, D)",
    "test_reopen_no_stale_line": "reopen without flush: no stale line",
    "test_stall_then_read_whole_lines": "stall then read: whole lines only",
    "test_wrong_baud": "wrong baud: garbage, board safe, stderr names it",
}
#: Row order (clients found in the results but not listed here follow, sorted).
CLIENTS = ("c", "socat", "picocom", "screen", "minicom", "pyserial", "pyserial-asyncio", "socket", "rfc2217")
_CLIENT_NAMES = {"c": "C termios program", "socket": "pyserial socket://", "rfc2217": "pyserial rfc2217://"}

_NAME = re.compile(r"^(test_[a-z_]+)\[([^\]]+)\]$")


def parse_junit(path: str) -> dict[tuple[str, str], str]:
    """``(check, client) -> works|fails|skipped`` from a pytest JUnit file."""
    results: dict[tuple[str, str], str] = {}
    for case in ET.parse(path).getroot().iter("testcase"):
        m = _NAME.match(case.get("name", ""))
        if not m or m.group(1) not in CHECKS:
            continue
        if case.find("failure") is not None or case.find("error") is not None:
            outcome = "fails"
        elif case.find("skipped") is not None:
            outcome = "skipped"
        else:
            outcome = "works"
        key = (m.group(1), m.group(2))
        if results.get(key) != "fails":  # a failure anywhere (call or teardown) wins
            results[key] = outcome
    return results


def table(results: dict[tuple[str, str], str]) -> str:
    """The markdown table."""
    seen = {client for _, client in results}
    rows = [c for c in CLIENTS if c in seen] + sorted(seen - set(CLIENTS))
    lines = ["| client | " + " | ".join(CHECKS.values()) + " |", "|---" * (len(CHECKS) + 1) + "|"]
    for client in rows:
        cells = [results.get((check, client), "n/a") for check in CHECKS]
        lines.append(f"| {_CLIENT_NAMES.get(client, client)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _run(workers: int, junit: str) -> int:
    cmd = [sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", f"--junitxml={junit}", *MODULES]
    if workers > 0:
        cmd += ["-n", str(workers)]
    print("$ " + " ".join(cmd), file=sys.stderr, flush=True)
    return subprocess.run(cmd, stdout=sys.stderr).returncode


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m stress.client_table", description=__doc__.split("\n\n")[0])
    p.add_argument("-n", "--workers", type=int, default=2, metavar="N", help="pytest-xdist workers (0: none)")
    p.add_argument("--junit", metavar="FILE", help="keep the JUnit file of the run here")
    p.add_argument("--from-junit", metavar="FILE", help="print the table of an earlier run's JUnit file")
    args = p.parse_args(argv)
    if args.workers < 0:
        p.error("-n must be 0 or more")
    if args.from_junit:
        junit = args.from_junit
    else:
        junit = args.junit or os.path.join(tempfile.mkdtemp(prefix="esp32emu-clients-"), "clients.xml")
        _run(args.workers, junit)
    try:
        results = parse_junit(junit)
    except (OSError, ET.ParseError) as exc:
        print(f"client_table: cannot read {junit}: {exc}", file=sys.stderr)
        return 2
    if not results:
        print(f"client_table: no client checks in {junit}", file=sys.stderr)
        return 2
    print(table(results))
    return 1 if "fails" in results.values() else 0


if __name__ == "__main__":
    sys.exit(main())
