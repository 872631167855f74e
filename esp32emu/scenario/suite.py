"""Several scenario runs as one suite: files and globs, a ``--matrix`` of seeds and profiles.

``esp32emu scenario a.toml 'checks/*.toml' --matrix seed=1,2,3 profile=a,b`` is one CI step:
every file is loaded and validated first (a bad file stops the suite before any board starts,
exit 2, and the JUnit file still says which file and why), then each file runs once per
matrix combination, in order, each on a fresh board. A failed run does not stop the others
unless ``--fail-fast``; the suite's exit status is that of the first run that did not pass.
One JUnit file holds a ``<testsuite>`` per run.
"""

from __future__ import annotations

import glob
import itertools
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

from esp32emu.profile_overrides import numeric_key_type
from esp32emu.scenario.model import Scenario, ScenarioError, load_scenario
from esp32emu.scenario.runner import EXIT_BAD_FILE, EXIT_PASS, RunResult

__all__ = ["MATRIX_KEYS", "SuiteEntry", "expand_files", "load_suite", "parse_matrix", "record_path"]

#: What ``--matrix`` can vary, besides any numeric profile key ``SECTION.KEY``.
MATRIX_KEYS = ("seed", "profile")
_GLOB_CHARS = frozenset("*?[")


@dataclass
class SuiteEntry:
    """One run of the suite: a file with one matrix combination, and what became of it."""

    path: str
    variant: dict[str, str] = field(default_factory=dict)
    scenario: Scenario | None = None
    error: str = ""  # why the file did not load
    result: RunResult | None = None
    skipped: str = ""  # why it was not run (an earlier failure with --fail-fast, a signal)

    @property
    def label(self) -> str:
        """``checklist-arm-hold[seed=2,profile=legacy-rc-only]``: the run's name in reports."""
        base = self.scenario.name if self.scenario is not None else self.path
        if not self.variant:
            return base
        return base + "[" + ",".join(f"{k}={v}" for k, v in self.variant.items()) + "]"

    @property
    def exit_code(self) -> int:
        if self.error:
            return EXIT_BAD_FILE
        return self.result.exit_code if self.result is not None else EXIT_PASS


def expand_files(patterns: list[str]) -> list[str]:
    """Files named or matched by globs, in the given order (a glob's matches sorted), no repeats.

    Raises ScenarioError for a glob that matches nothing (a typo must not make an empty suite
    that passes). A plain name that does not exist is left for the loader to report.
    """
    out: list[str] = []
    for pattern in patterns:
        if _GLOB_CHARS & set(pattern):
            matches = sorted(glob.glob(pattern, recursive=True))
            if not matches:
                raise ScenarioError(f"no scenario file matches {pattern!r}", path=pattern)
        else:
            matches = [pattern]
        out += [m for m in matches if m not in out]
    return out


def parse_matrix(items: list[str]) -> list[dict[str, str]]:
    """``["seed=1..2", "profile=a,b"]`` -> the four combinations (raises ValueError when bad).

    ``seed`` takes whole numbers and ranges (``1..100,200``); ``profile`` profile names; a
    numeric profile key (``safety.arm_tilt_deg``) numbers, or ``A..B/N`` for N values evenly
    spaced from A to B.
    """
    axes: dict[str, list[str]] = {}
    for item in items:
        key, sep, values = item.partition("=")
        if not sep or (key not in MATRIX_KEYS and numeric_key_type(key) is None):
            raise ValueError(
                f"--matrix {item!r}: expected KEY=V1,V2,... with KEY one of {', '.join(MATRIX_KEYS)}"
                " or a numeric profile key SECTION.KEY"
            )
        if key in axes:
            raise ValueError(f"--matrix: {key} given twice")
        vals = [v.strip() for v in values.split(",")]
        if not all(vals):
            raise ValueError(f"--matrix {item!r}: an empty value")
        if key == "seed":
            vals = [s for v in vals for s in _seeds(v)]
        elif key == "profile":
            _check_profile(v for v in vals)
        else:
            vals = [n for v in vals for n in _numbers(key, v)]
        axes[key] = vals
    if not axes:
        return [{}]
    keys = list(axes)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*(axes[k] for k in keys))]


def _seeds(word: str) -> list[str]:
    """``7`` -> ["7"]; ``1..3`` -> ["1", "2", "3"]."""
    lo, sep, hi = word.partition("..")
    try:
        first, last = int(lo), int(hi if sep else lo)
    except ValueError:
        raise ValueError(f"--matrix seed={word!r}: expected whole numbers or a range A..B") from None
    if last < first:
        raise ValueError(f"--matrix seed={word!r}: the range ends before it starts")
    return [str(n) for n in range(first, last + 1)]


def _numbers(key: str, word: str) -> list[str]:
    """``2.5`` -> ["2.5"]; ``5..15/3`` -> ["5", "10", "15"] (N values from A to B, both ends in)."""
    is_int = numeric_key_type(key) is int
    span, sep, count = word.partition("/")
    lo, dots, hi = span.partition("..")
    try:
        if not dots:
            if sep:
                raise ValueError
            values = [float(word)]
        else:
            n, a, b = int(count), float(lo), float(hi)
            if n < 1 or (n == 1 and a != b):
                raise ValueError
            values = [a + (b - a) * i / (n - 1) for i in range(n)] if n > 1 else [a]
    except ValueError:
        raise ValueError(f"--matrix {key}={word!r}: expected a number or A..B/N (N values from A to B)") from None
    if is_int and not all(v.is_integer() for v in values):
        raise ValueError(f"--matrix {key}={word!r}: {key} takes whole numbers")
    return [f"{v:g}" if is_int or v.is_integer() else repr(v) for v in values]


def _check_profile(names: object) -> None:
    from esp32emu.errors import ProfileError
    from esp32emu.profile import load_profile

    for name in names:  # type: ignore[attr-defined]
        try:
            load_profile(name)
        except ProfileError as exc:
            raise ValueError(f"--matrix profile={name}: {exc}") from None


def load_suite(files: list[str], matrix: list[dict[str, str]], *, seed: int | None = None) -> list[SuiteEntry]:
    """Every (file, combination) entry, loaded; a file that does not load is one entry with its error.

    A combination whose profile keys the profile refuses (``arm_tilt_deg`` above
    ``tilt_fault_deg``) is an entry with that error, found here before any board starts.
    """
    entries: list[SuiteEntry] = []
    refused: dict[tuple[str, tuple[tuple[str, float], ...]], str] = {}
    for path in files:
        try:
            sc = load_scenario(path)
        except ScenarioError as exc:
            entries.append(SuiteEntry(path, error=str(exc)))
            continue
        if seed is not None:
            sc = replace(sc, seed=seed)
        for variant in matrix:
            changes: dict[str, object] = {}
            if "seed" in variant:
                changes["seed"] = int(variant["seed"])
            if "profile" in variant:
                changes["profile"] = variant["profile"]
            overrides = tuple((k, float(v)) for k, v in variant.items() if k not in MATRIX_KEYS)
            if overrides:
                changes["overrides"] = overrides
            run = replace(sc, **changes)  # type: ignore[arg-type]
            why = refused.get((run.profile, overrides)) if overrides else ""
            if why is None:
                why = refused[(run.profile, overrides)] = _refusal(run.profile, overrides)
            entries.append(SuiteEntry(path, dict(variant), run, error=f"{path}: {why}" if why else ""))
    return entries


def _refusal(profile: str, overrides: tuple[tuple[str, float], ...]) -> str:
    """Why ``profile`` cannot take these profile keys ("" when it can)."""
    from esp32emu.errors import ProfileError
    from esp32emu.profile import load_profile
    from esp32emu.profile_overrides import apply_overrides

    try:
        apply_overrides(load_profile(profile), overrides)
    except ProfileError as exc:
        return f"profile {profile}: {exc}"
    return ""


def record_path(record: str, entry: SuiteEntry, many: bool) -> str:
    """Where ``--record FILE`` puts one run: FILE itself for a single run, else ``FILE-<run>.ext``."""
    if not many:
        return record
    stem, ext = os.path.splitext(record)
    safe = "".join(c if c.isalnum() or c in "-_.=," else "_" for c in entry.label)
    return f"{stem}-{safe}{ext}"


def describe_path(path: str) -> str:
    """The path as given, or relative to the working directory when that is shorter."""
    try:
        rel = os.path.relpath(path)
    except ValueError:
        return path
    return rel if len(rel) < len(path) else str(Path(path))
