"""Rules the suite keeps about itself, checked by reading its source.

A test that asserts a wall-clock duration (``assert time.monotonic() - t0 < 5.0``) passes on a
quiet machine and fails on a loaded one: the daemon it measures shares two cores with the rest
of the suite. Tests assert board time, counts and order; wall-clock figures live in ``bench/``.
Waiting with a deadline (``assert time.monotonic() < deadline``) is a timeout, not a
measurement, and stays allowed.

The scan follows clock readings through assignments within one function (``t0 =
time.monotonic()``, ``elapsed = time.monotonic() - t0``, ``stamps.append(perf_counter())``), so
it finds the direct forms; a helper that returns a duration from another function is beyond it.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1]
CLOCKS = frozenset({"monotonic", "monotonic_ns", "perf_counter", "perf_counter_ns", "time", "time_ns"})


def is_clock_call(node: ast.AST) -> bool:
    """``time.monotonic()``, ``perf_counter()``, ...: a reading of the host's clock."""
    if not isinstance(node, ast.Call):
        return False
    func = node.func
    if isinstance(func, ast.Attribute):
        return func.attr in CLOCKS and isinstance(func.value, ast.Name) and func.value.id == "time"
    return isinstance(func, ast.Name) and func.id in CLOCKS - {"time", "time_ns"}


class ClockTaint:
    """Which names in one function hold clock readings, and which hold durations or rates.

    A duration is a difference of two readings (``time.monotonic() - t0``); a rate divides by
    one (``count / elapsed``). ``t0 + 30`` or ``wall - 0.001`` is still a reading: a deadline.
    """

    def __init__(self, function: ast.AST, timers: frozenset[str] = frozenset()) -> None:
        self.readings: set[str] = set()
        self.durations: set[str] = set(timers)  # a call of a function that returns a duration
        self.rates: set[str] = set()
        for _ in range(3):  # a name may be assigned before the name it reads is known
            for node in ast.walk(function):
                for targets, value in assignments(node):
                    names = {n.id for t in targets for n in ast.walk(t) if isinstance(n, ast.Name)}
                    kind = self.kind(value)
                    if kind == "rate":
                        self.rates |= names
                    elif kind == "duration":
                        self.durations |= names
                    elif self.reads_clock(value):
                        self.readings |= names

    def reads_clock(self, node: ast.AST) -> bool:
        return any(is_clock_call(n) or (isinstance(n, ast.Name) and n.id in self.readings) for n in ast.walk(node))

    def kind(self, node: ast.AST) -> str | None:
        """``"rate"``, ``"duration"`` or None (no wall-clock measurement in ``node``)."""
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and n.id in self.rates:
                return "rate"
            if isinstance(n, ast.BinOp) and isinstance(n.op, (ast.Div, ast.FloorDiv)) and self.kind(n.right):
                return "rate"
        for n in ast.walk(node):
            if isinstance(n, ast.Name) and n.id in self.durations:
                return "duration"
            if isinstance(n, ast.Call) and isinstance(n.func, ast.Name) and n.func.id in self.durations:
                return "duration"
            if (
                isinstance(n, ast.BinOp)
                and isinstance(n.op, ast.Sub)
                and self.reads_clock(n.left)
                and self.reads_clock(n.right)
            ):
                return "duration"
        return None

    def measured(self, node: ast.AST) -> bool:
        return self.kind(node) is not None or self.reads_clock(node)


def assignments(node: ast.AST) -> Iterator[tuple[list[ast.expr], ast.expr]]:
    """(targets, value) of each binding ``node`` makes: ``=``, ``+=``, ``.append(v)``, ``for``."""
    if isinstance(node, ast.Assign):
        yield node.targets, node.value
    elif isinstance(node, (ast.AnnAssign, ast.AugAssign)) and node.value is not None:
        yield [node.target], node.value
    elif isinstance(node, (ast.For, ast.AsyncFor, ast.comprehension)):
        yield [node.target], node.iter
    elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and node.args:
        owner, method = node.func.value, node.func.attr
        if isinstance(owner, ast.Name) and method in ("append", "extend", "add"):  # stamps.append(monotonic())
            yield [owner], node.args[0]


def bounds_a_measurement(taint: ClockTaint, compare: ast.Compare) -> bool:
    """An upper bound on a duration, a lower bound on a rate, or an equality, against a figure.

    A loaded machine only lengthens what the wall clock measures: ``elapsed >= 2.0`` (it waited
    out the 2 s) holds at any load, ``elapsed < 5.0`` does not. A bound by another reading of
    the same clock (a bracket: ``before <= stamp <= after``) holds at any load too.
    """
    sides = [compare.left, *compare.comparators]
    for op, left, right in zip(compare.ops, sides, sides[1:], strict=False):
        if isinstance(op, (ast.Gt, ast.GtE)):
            op, left, right = (ast.Lt() if isinstance(op, ast.Gt) else ast.LtE()), right, left
        for small, large, kind_at_risk in ((left, right, "duration"), (right, left, "rate")):
            if isinstance(op, (ast.Lt, ast.LtE)) and taint.kind(small) == kind_at_risk and not taint.measured(large):
                return True
        if isinstance(op, (ast.Eq, ast.NotEq)) and (taint.kind(left) or taint.kind(right)):
            return True
    return False


def returns_a_duration(function: ast.FunctionDef | ast.AsyncFunctionDef) -> bool:
    """A helper such as ``def ping_s(d): t0 = monotonic(); d.ping(); return monotonic() - t0``."""
    if not any(is_clock_call(n) for n in ast.walk(function)):
        return False
    taint = ClockTaint(function)
    return any(
        isinstance(n, ast.Return) and n.value is not None and taint.kind(n.value) == "duration"
        for n in ast.walk(function)
    )


def wall_clock_asserts(source: str, filename: str = "<test>") -> Iterator[tuple[int, str]]:
    """(line, text) of each ``assert`` bounding a wall-clock duration or rate, in every function."""
    tree = ast.parse(source, filename)
    functions = [f for f in ast.walk(tree) if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef))]
    timers = frozenset(f.name for f in functions if returns_a_duration(f))
    for function in functions:
        if not any(is_clock_call(n) or (isinstance(n, ast.Name) and n.id in timers) for n in ast.walk(function)):
            continue  # most tests read no clock: nothing to follow
        taint = ClockTaint(function, timers)
        for node in ast.walk(function):
            if isinstance(node, ast.Assert):
                compares = [c for c in ast.walk(node.test) if isinstance(c, ast.Compare)]
                if any(bounds_a_measurement(taint, c) for c in compares):
                    yield node.lineno, ast.unparse(node.test)


def test_the_scan_finds_a_duration_and_leaves_a_deadline() -> None:
    source = """
def test_timed():
    t0 = time.monotonic()
    run()
    elapsed = time.monotonic() - t0
    assert elapsed < 5.0
    assert 2.0 > time.perf_counter() - t0
    stamps = []
    stamps.append(time.monotonic())
    assert all(b - a < 0.1 for a, b in zip(stamps, stamps[1:]))
    rate = count / elapsed
    assert rate > 2000
    assert time.monotonic() - t0 >= 2.0  # it waited: holds at any load
    assert t0 - 0.001 <= stamp <= time.time()
    assert ping_s(board) < 2.0

def ping_s(board):
    t0 = time.perf_counter()
    board.ping()
    return time.perf_counter() - t0

def test_waits():
    deadline = time.monotonic() + 30
    while not ready():
        assert time.monotonic() < deadline, "never ready"
    t = board.state()["t"]
    assert board.state()["t"] - t >= 500
"""
    found = [line for line, _ in wall_clock_asserts(source)]
    assert found == [6, 7, 10, 12, 15], found


def test_no_test_asserts_a_wall_clock_duration() -> None:
    found = [
        f"{path.relative_to(TESTS.parent)}:{line}: assert {text}"
        for path in sorted(TESTS.rglob("*.py"))
        if path.resolve() != Path(__file__).resolve()
        for line, text in wall_clock_asserts(path.read_text(), str(path))
    ]
    assert not found, "assert board time, counts or order instead:\n" + "\n".join(found)
