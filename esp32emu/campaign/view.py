"""What a campaign shows while it runs and at the end: a progress bar with ETA, a table by cell.

The bar goes to stderr (rich draws it only on a terminal), the summary to stdout: the cells with
their runs, passes and failures, then the failures' reproduce commands, the shrunk ones first.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from esp32emu.campaign.report import summary_rows

__all__ = ["print_summary", "progress_bar"]


class _Bar:
    def __init__(self, progress: Progress, total: int) -> None:
        self._p = progress
        self._task = progress.add_task("runs", total=total, failed=0)

    def advance(self, n: int, failed: int) -> None:
        self._p.update(self._task, advance=n, failed=failed)


@contextlib.contextmanager
def progress_bar(total: int) -> Iterator[_Bar]:
    """A live bar of runs done, failures so far, elapsed time and the estimate of what is left."""
    progress = Progress(
        TextColumn("[bold]campaign"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
    )
    with progress:
        yield _Bar(progress, total)


def print_summary(out: Console, records: Sequence[dict[str, Any]], wall_s: float, rate: float, *, shown: int) -> None:
    """The table by cell, the totals, and the reproduce commands of the failures."""
    table = Table(title="campaign results by cell")
    table.add_column("cell", overflow="fold")  # a long cell wraps: cut short, two cells could read the same
    for col in ("runs", "passed", "failed", "invariant broken", "board s"):
        table.add_column(col, justify="right")
    for row in summary_rows(records):
        table.add_row(
            escape(row["cell"]),  # "name[profile=a]" is no markup
            str(row["runs"]),
            str(row["passed"]),
            str(row["failed"]),
            str(row["invariant"]),
            f"{row['board_s']:.1f}",
        )
    out.print(table)
    failed = [r for r in records if r["outcome"] != "pass"]
    out.print(
        f"campaign: {len(records) - len(failed)}/{len(records)} runs passed in {wall_s:.1f} s ({rate:.1f} runs/s)"
    )
    shrunk = [r for r in failed if "shrunk" in r]
    for r in shrunk:
        out.print(f"FAIL {r['name']}: {r['reason']}", markup=False)
        out.print(f"  faults {len(r['faults'])} -> {len(r['shrunk']['faults'])} after shrinking; reproduce:")
        out.print(f"  {r['shrunk']['reproduce']}", markup=False)
    rest = [r for r in failed if "shrunk" not in r]
    for r in rest[:shown]:
        out.print(f"FAIL {r['name']}: {r['reason']}", markup=False)
        out.print(f"  {r['reproduce']}", markup=False)
    if len(rest) > shown:
        out.print(f"... and {len(rest) - shown} more failures (each with its command in the --results file)")
