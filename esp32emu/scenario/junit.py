"""JUnit XML for a scenario run, the format CI systems (GitLab, Jenkins, GitHub reporters) read.

One ``<testsuite>`` per scenario run; one ``<testcase>`` per ``expect``/``expect_not`` step (action
steps are not tests), one for the client command when there is one, and one ``<error>`` case
for a run that ended on a timeout or a signal. Skipped expectations (after an earlier failure)
are ``<skipped/>`` so the report shows what was not checked. A suite (several files, a matrix)
writes one file with a ``<testsuite>`` per run; a file that did not load is a suite with one
``<error>`` case carrying the loader's message, so CI shows why nothing ran.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path
from typing import TYPE_CHECKING

from esp32emu.scenario.runner import EXIT_CLIENT, EXIT_TIMEOUT, RunResult

if TYPE_CHECKING:
    from esp32emu.scenario.suite import SuiteEntry

__all__ = ["junit_xml", "suite_junit_xml", "write_junit", "write_suite_junit"]


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def junit_xml(res: RunResult) -> ET.Element:
    """The ``<testsuites>`` element for one run."""
    suites = ET.Element("testsuites")
    _run_suite(suites, res, res.scenario.name)
    _total(suites)
    return suites


def suite_junit_xml(entries: Sequence[SuiteEntry]) -> ET.Element:
    """The ``<testsuites>`` element for a suite: one ``<testsuite>`` per entry."""
    suites = ET.Element("testsuites")
    for entry in entries:
        if entry.result is not None:
            _run_suite(suites, entry.result, entry.label)
            continue
        suite = ET.SubElement(suites, "testsuite", name=entry.label, hostname="esp32emu", timestamp=_now())
        props = ET.SubElement(suite, "properties")
        ET.SubElement(props, "property", name="file", value=entry.path)
        for key, value in entry.variant.items():
            ET.SubElement(props, "property", name=key, value=value)
        case = ET.SubElement(suite, "testcase", classname=f"scenario.{entry.label}", name="load", time="0")
        case.set("file", entry.path)
        errors = skipped = 0
        if entry.error:
            el = ET.SubElement(case, "error", message=entry.error, type="BadScenarioFile")
            el.text = entry.error
            errors = 1
        else:
            ET.SubElement(case, "skipped", message=entry.skipped or "not run")
            skipped = 1
        for key, count in (("tests", 1), ("failures", 0), ("errors", errors), ("skipped", skipped)):
            suite.set(key, str(count))
        suite.set("time", "0.000")
    _total(suites)
    return suites


def _total(suites: ET.Element) -> None:
    for key in ("tests", "failures", "errors"):
        suites.set(key, str(sum(int(s.get(key, "0")) for s in suites)))
    suites.set("time", f"{sum(float(s.get('time', '0')) for s in suites):.3f}")


def _run_suite(suites: ET.Element, res: RunResult, name: str) -> None:
    sc = res.scenario
    suite = ET.SubElement(suites, "testsuite", name=name, hostname="esp32emu", timestamp=_now())
    props = ET.SubElement(suite, "properties")
    for key, value in (
        ("file", sc.path),
        ("profile", sc.profile),
        ("seed", str(sc.seed)),
        ("mode", res.mode),
    ):
        ET.SubElement(props, "property", name=key, value=value)
    tests = failures = errors = skipped = 0
    classname = f"scenario.{sc.name}"
    for r in res.steps:
        if r.step.action not in ("expect", "expect_not"):
            continue
        tests += 1
        case = ET.SubElement(
            suite,
            "testcase",
            classname=classname,
            name=f"#{r.step.index} {r.step.describe()}",
            time=f"{r.elapsed_ms / 1000:.3f}",
            line=str(r.step.line),
            file=sc.path,
        )
        if r.status == "fail":
            failures += 1
            el = ET.SubElement(case, "failure", message=r.message, type="ExpectationFailed")
            el.text = r.detail
        elif r.status == "skipped":
            skipped += 1
            ET.SubElement(case, "skipped", message="not reached: the run stopped earlier")
    if res.client_cmd:
        tests += 1
        case = ET.SubElement(
            suite,
            "testcase",
            classname=classname,
            name="client " + " ".join(res.client_cmd),
            time=f"{res.duration_s:.3f}",
        )
        if res.exit_code == EXIT_CLIENT:
            failures += 1
            ET.SubElement(case, "failure", message=res.reason, type="ClientFailed")
        out = ET.SubElement(case, "system-out")
        out.text = res.client_output
    if res.exit_code == EXIT_TIMEOUT or res.stopped_by_signal:
        tests += 1
        errors += 1
        what = "scenario timeout" if res.exit_code == EXIT_TIMEOUT else "scenario stopped"
        case = ET.SubElement(suite, "testcase", classname=classname, name=what, time="0")
        ET.SubElement(case, "error", message=res.reason, type="Timeout" if res.exit_code == EXIT_TIMEOUT else "Signal")
    suite.set("tests", str(tests))
    suite.set("failures", str(failures))
    suite.set("errors", str(errors))
    suite.set("time", f"{res.duration_s:.3f}")
    suite.set("skipped", str(skipped))


def write_junit(res: RunResult, path: str | Path) -> None:
    """Write the JUnit file of one run (parent directories created)."""
    _write(junit_xml(res), path)


def write_suite_junit(entries: Sequence[SuiteEntry], path: str | Path) -> None:
    """Write the JUnit file of a suite (parent directories created)."""
    _write(suite_junit_xml(entries), path)


def _write(root: ET.Element, path: str | Path) -> None:
    from esp32emu.junit_file import write_junit_file

    write_junit_file(root, os.fspath(path))
