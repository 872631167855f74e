"""stress/client_table.py reads the client x check table off a JUnit file."""

from __future__ import annotations

from pathlib import Path

from stress.client_table import main, parse_junit, table

JUNIT = """<?xml version="1.0" encoding="utf-8"?>
<testsuites><testsuite name="pytest">
<testcase classname="tests.e2e.test_clients" name="test_session[c]" time="1"/>
<testcase classname="tests.e2e.test_clients" name="test_wrong_baud[c]" time="1"><failure message="x"/></testcase>
<testcase classname="tests.e2e.test_terminal_clients" name="test_session[picocom]" time="1"/>
<testcase classname="tests.e2e.test_terminal_clients" name="test_reopen_no_stale_line[picocom]" time="1">
<skipped message="no"/></testcase>
<testcase classname="tests.e2e.test_clients" name="test_session[socket]" time="1"/>
<testcase classname="tests.e2e.test_clients" name="test_slow_reader_loses_whole_lines_counted_exactly[True]"/>
</testsuite></testsuites>
"""


def test_cells_are_read_off_the_test_ids(tmp_path: Path) -> None:
    path = tmp_path / "r.xml"
    path.write_text(JUNIT)
    results = parse_junit(str(path))
    assert results == {
        ("test_session", "c"): "works",
        ("test_wrong_baud", "c"): "fails",
        ("test_session", "picocom"): "works",
        ("test_reopen_no_stale_line", "picocom"): "skipped",
        ("test_session", "socket"): "works",
    }
    rows = table(results).splitlines()
    assert rows[0].startswith("| client | session")
    assert rows[2] == "| C termios program | works | n/a | n/a | fails |"
    assert rows[3] == "| picocom | works | skipped | n/a | n/a |"
    assert rows[4] == "| pyserial socket:// | works | n/a | n/a | n/a |"
    assert main(["--from-junit", str(path)]) == 1, "a failing cell fails the run"


def test_a_missing_or_empty_file_is_a_clean_error(tmp_path: Path) -> None:
    assert main(["--from-junit", str(tmp_path / "nope.xml")]) == 2
    empty = tmp_path / "e.xml"
    empty.write_text("<testsuites/>")
    assert main(["--from-junit", str(empty)]) == 2
