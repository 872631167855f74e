"""A campaign's results: the JSONL file, the JUnit file, the summary table and reproduce commands.

The JSONL file starts with a header line (``{"esp32emu": "campaign", ...}``, what marks it as a
file esp32emu may replace) followed by one line per run as runs complete: its cell, seed, fault
schedule, outcome, board time, first failing step, the invariant broken, and for a failure the
``esp32emu scenario ...`` command that reproduces it. The JUnit file holds one test case per run,
named with its cell, its failure message the scenario's reason and its text the command.
"""

from __future__ import annotations

import json
import os
import shlex
import xml.etree.ElementTree as ET
from collections import defaultdict
from collections.abc import Sequence
from typing import IO, Any

from esp32emu.campaign.plan import RunSpec
from esp32emu.errors import EmuError
from esp32emu.owned_paths import PathInUseError, open_output_file, output_file_refusal

__all__ = ["ResultsFile", "check_results_path", "junit_xml", "reproduce_command", "summary_rows"]

_MARK = b'{"esp32emu": "campaign"'


class ResultsPathError(EmuError):
    """The ``--results`` path holds something esp32emu may not replace."""


def _ours(head: bytes) -> bool:
    return head.startswith(_MARK)


def check_results_path(path: str) -> None:
    """Raise :class:`ResultsPathError` now if the results could not be written at ``path``."""
    problem = output_file_refusal(path, what="--results", ours=_ours)
    if problem is not None:
        raise ResultsPathError(problem)


def reproduce_command(spec: RunSpec) -> str:
    """The one-line ``esp32emu scenario`` command that runs ``spec`` bit-identically, alone."""
    words = ["esp32emu", "scenario", spec.path, "--virtual", "--invariants", "--seed", str(spec.seed)]
    matrix = [f"{k}={v}" for k, v in spec.variant if k != "seed"]
    if matrix:
        words += ["--matrix", *matrix]
    for fault in spec.schedule:
        words += ["--inject", str(fault)]
    return shlex.join(words)


class ResultsFile:
    """The ``--results`` JSONL file, a line written (and flushed) as each run completes."""

    def __init__(self, path: str, header: dict[str, Any]) -> None:
        try:
            fd = open_output_file(path, what="--results", ours=_ours)
        except PathInUseError as exc:
            raise ResultsPathError(str(exc)) from None
        self._f: IO[str] = os.fdopen(fd, "w", encoding="utf-8")
        self._f.write(json.dumps({"esp32emu": "campaign", **header}) + "\n")
        self._f.flush()

    def write(self, records: Sequence[dict[str, Any]]) -> None:
        for r in records:
            self._f.write(json.dumps(r) + "\n")
        self._f.flush()

    def close(self) -> None:
        self._f.close()


def summary_rows(records: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per cell: runs, passed, failed, invariants broken, board seconds run."""
    cells: dict[str, dict[str, Any]] = defaultdict(
        lambda: {"runs": 0, "passed": 0, "failed": 0, "invariant": 0, "board_s": 0.0}
    )
    for r in records:
        c = cells[r["cell"]]
        c["runs"] += 1
        c["passed" if r["outcome"] == "pass" else "failed"] += 1
        c["invariant"] += 1 if r["invariant"] else 0
        c["board_s"] += r["board_ms"] / 1000
    return [{"cell": name, **c} for name, c in cells.items()]


def junit_xml(records: Sequence[dict[str, Any]], wall_s: float) -> ET.Element:
    """``<testsuites>`` with one ``<testsuite>`` (the campaign) of one ``<testcase>`` per run."""
    suites = ET.Element("testsuites")
    suite = ET.SubElement(suites, "testsuite", name="campaign", hostname="esp32emu")
    failures = errors = 0
    for r in records:
        case = ET.SubElement(
            suite, "testcase", classname=f"campaign.{r['cell']}", name=r["name"], time=f"{r['wall_s']:.3f}"
        )
        case.set("file", r["file"])
        if r["outcome"] == "pass":
            continue
        tag = "failure" if r["outcome"] == "fail" else "error"
        failures += tag == "failure"
        errors += tag == "error"
        el = ET.SubElement(case, tag, message=r["reason"], type=r["invariant"] or r["outcome"])
        el.text = r.get("reproduce", "")
    for el in (suite, suites):
        el.set("tests", str(len(records)))
        el.set("failures", str(failures))
        el.set("errors", str(errors))
        el.set("time", f"{wall_s:.3f}")
    return suites
