"""Fuzz profile and scenario files: every input is accepted, or exit 2 with a message; never a traceback.

Hypothesis builds TOML documents over the real structure — every section and key of the
profile format (and unknown ones), ``extends`` chains, ``[dialect]`` templates with widths
and precisions, scenario ``[scenario]``/``[client]``/``[[step]]`` tables with every action —
with values of the right and the wrong types and edge values (NaN, inf, 10^30, huge widths,
deep nesting), and a share of them is then mutated byte-wise (0xFF, NUL, truncation). Each
file goes through the real command (``esp32emu profile show FILE``, and the scenario loader
behind ``esp32emu scenario``) in-process, under a wall-clock bound. The oracle: exit 0, or
exit 2 with a message naming the file; no exception escapes; nothing takes longer than
``--bound`` seconds.

    python -m stress.file_fuzz --examples 20000 --seed 1
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import io
import json
import os
import re
import signal
import tempfile
import time
import traceback
from typing import Any

from hypothesis import HealthCheck, given, seed, settings
from hypothesis import strategies as st

from esp32emu import config as cfg
from esp32emu.cli import main as cli_main
from esp32emu.scenario.model import ACTIONS, ScenarioError, load_scenario
from stress._common import print_table

_BARE = re.compile(r"[A-Za-z0-9_-]+")


def _key(k: str) -> str:
    return k if _BARE.fullmatch(k) else json.dumps(k)


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if v != v:
            return "nan"
        if v in (float("inf"), float("-inf")):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict[str, Any]) -> str:
    """A minimal TOML writer: top-level scalars, then [tables] and [[arrays of tables]]."""
    head, tail = [], []
    for k, v in doc.items():
        if isinstance(v, dict):
            tail.append(f"[{_key(k)}]")
            tail.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items())
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for item in v:
                tail.append(f"[[{_key(k)}]]")
                tail.extend(f"{_key(kk)} = {_value(vv)}" for kk, vv in item.items())
        else:
            head.append(f"{_key(k)} = {_value(v)}")
    return "\n".join(head + tail) + "\n"


_scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, 1, -1, 50, 115200, 4_000_000, 2**63 - 1]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from(["json", "template", "ch343", "usb_cdc", "{t}", "{t:>100000000}", "{p:.500000000f}", "{p:.2f}"]),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(st.text(max_size=5), inner, max_size=3)),
    max_leaves=6,
)


def _section_strategy(name: str, cls: type) -> st.SearchStrategy[dict[str, Any]]:
    keys = [f.name for f in dataclasses.fields(cls)]
    return st.dictionaries(st.one_of(st.sampled_from(keys), st.text(max_size=6)), _values, max_size=4)


_dialect = st.fixed_dictionaries(
    {},
    optional={
        "telemetry": st.one_of(
            st.sampled_from(["{t},{p:.2f}", "{t:>100000000}", "{p:.500000000f}", "{p:,.40f}", "{x}", "{t!a}", "{"]),
            st.text(max_size=30),
        ),
        "eol": st.sampled_from(["\n", "\r\n", "x"]),
        "unlisted": st.sampled_from(["drop", "json", 1]),
        "events": st.dictionaries(st.sampled_from(["armed", "err", "boot", "nope"]), st.text(max_size=20), max_size=2),
        "commands": st.dictionaries(st.text(max_size=5), st.sampled_from(["A", "C", "Q", 1]), max_size=2),
    },
)

profiles = st.fixed_dictionaries(
    {},
    optional={
        "extends": st.sampled_from(["esp32s3-balance", "esp32s3-balance-cdc", "nope", "self"]),
        "name": _values,
        "version": st.sampled_from([1, 2, "1"]),
        "dialect": _dialect,
        **{name: _section_strategy(name, cls) for name, cls in cfg.SECTIONS.items()},
        "junk": _values,
    },
)

_step = st.fixed_dictionaries(
    {},
    optional={
        "at": _values,
        "after": st.one_of(st.integers(-5, 10**12), _values),
        "within": _values,
        "every": _values,
        "for": _values,
        "name": _values,
        "params": _values,
        **{a: _values for a in ACTIONS},
        "expect": st.one_of(
            _values, st.fixed_dictionaries({"event": st.sampled_from(["armed", "nope", 1])}, optional={"src": _values})
        ),
    },
)
scenarios = st.fixed_dictionaries(
    {},
    optional={
        "scenario": st.fixed_dictionaries(
            {},
            optional={
                "name": _values,
                "profile": st.sampled_from(["esp32s3-balance", "nope", "/dev/null", 1]),
                "seed": _values,
                "timeout_s": _values,
                "heartbeat_ms": _values,
            },
        ),
        "client": st.fixed_dictionaries({}, optional={"cmd": _values, "cwd": _values, "env": _values}),
        "step": st.lists(_step, max_size=4),
        "junk": _values,
    },
)


def _mutate(data: bytes, ops: list[tuple[int, int]]) -> bytes:
    out = bytearray(data)
    for pos, byte in ops:
        if not out:
            break
        i = pos % len(out)
        if byte < 64:
            del out[i:]  # truncate
        elif byte < 128:
            out.insert(i, 0xFF)
        else:
            out[i] = byte
    return bytes(out)


_mutations = st.one_of(st.just([]), st.lists(st.tuples(st.integers(0, 10**6), st.integers(0, 255)), max_size=3))


class _Bound(Exception):
    pass


def _alarm(*_: Any) -> None:
    raise _Bound


def _deep_text(kind: str, depth: int) -> str:
    if kind == "array":
        return "x = " + "[" * depth + "]" * depth + "\n"
    if kind == "table":
        return "x = " + "{a=" * depth + "1" + "}" * depth + "\n"
    return "[serial]\n" + "a." * depth + "b = 1\n"


def run(examples: int, seed_value: int, bound: float, *, deep: bool = True) -> dict[str, Any]:
    tmp = tempfile.mkdtemp(prefix="esp32emu-filefuzz-")
    stats = {"profiles": 0, "scenarios": 0, "accepted": 0, "exit 2": 0, "tracebacks": 0, "hangs": 0, "unnamed": 0}
    slowest = [0.0]
    old = signal.signal(signal.SIGALRM, _alarm)

    def check_profile(text: bytes) -> None:
        path = os.path.join(tmp, "p.toml")
        with open(path, "wb") as fh:
            fh.write(text.replace(b'"self"', json.dumps(path).encode()))
        stats["profiles"] += 1
        out, err = io.StringIO(), io.StringIO()
        t0 = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, bound)
        try:
            with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
                rc = cli_main(["profile", "show", path])
        except _Bound:
            stats["hangs"] += 1
            print(f"  profile over the bound: {text[:160]!r} ({len(text)} bytes)")
            return
        except BaseException:
            stats["tracebacks"] += 1
            if stats["tracebacks"] <= 3:
                print(f"  traceback for {text[:200]!r}:\n{traceback.format_exc()[-800:]}")
            return
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            slowest[0] = max(slowest[0], time.monotonic() - t0)
        if rc == 0:
            stats["accepted"] += 1
        elif rc == 2 and err.getvalue().strip():
            stats["exit 2"] += 1
            if path not in err.getvalue():
                stats["unnamed"] += 1
        else:
            stats["tracebacks"] += 1

    def check_scenario(text: bytes) -> None:
        path = os.path.join(tmp, "s.toml")
        with open(path, "wb") as fh:
            fh.write(text)
        stats["scenarios"] += 1
        t0 = time.monotonic()
        signal.setitimer(signal.ITIMER_REAL, bound)
        try:
            load_scenario(path)
            stats["accepted"] += 1
        except ScenarioError as exc:
            stats["exit 2"] += 1  # what `esp32emu scenario FILE` exits with
            if path not in str(exc):
                stats["unnamed"] += 1
        except _Bound:
            stats["hangs"] += 1
            print(f"  scenario over the bound: {text[:160]!r} ({len(text)} bytes)")
        except BaseException:
            stats["tracebacks"] += 1
            if stats["tracebacks"] <= 3:
                print(f"  traceback for {text[:200]!r}:\n{traceback.format_exc()[-800:]}")
        finally:
            signal.setitimer(signal.ITIMER_REAL, 0)
            slowest[0] = max(slowest[0], time.monotonic() - t0)

    half = max(1, examples // 2)
    common = settings(
        max_examples=half, deadline=None, database=None, suppress_health_check=list(HealthCheck), derandomize=False
    )

    @seed(seed_value)
    @common
    @given(profiles, _mutations)
    def fuzz_profiles(doc: dict[str, Any], muts: list[tuple[int, int]]) -> None:
        check_profile(_mutate(to_toml(doc).encode(), muts))

    @seed(seed_value)
    @common
    @given(scenarios, _mutations)
    def fuzz_scenarios(doc: dict[str, Any], muts: list[tuple[int, int]]) -> None:
        check_scenario(_mutate(to_toml(doc).encode(), muts))

    t0 = time.monotonic()
    try:
        fuzz_profiles()
        fuzz_scenarios()
        for depth in (40, 1000, 5000, 100_000) if deep else (40, 5000):  # what hypothesis rarely builds
            for kind in ("array", "table", "dotted"):
                check_profile(_deep_text(kind, depth).encode())
                check_scenario(("[scenario]\n" + _deep_text(kind, depth).replace("[serial]\n", "")).encode())
        chain_dir = os.path.join(tmp, "chain")
        os.makedirs(chain_dir)
        with open(os.path.join(chain_dir, "p0.toml"), "w") as fh:
            fh.write('extends = "esp32s3-balance"\n')
        for i in range(1, 1200 if deep else 60):
            with open(os.path.join(chain_dir, f"p{i}.toml"), "w") as fh:
                fh.write(f'extends = "p{i - 1}.toml"\n')
        check_profile(f'extends = "{chain_dir}/p{1199 if deep else 59}.toml"\n'.encode())
    finally:
        signal.signal(signal.SIGALRM, old)
    took = time.monotonic() - t0
    return {
        "inputs tried (profiles / scenarios)": f"{stats['profiles'] + stats['scenarios']} "
        f"({stats['profiles']} / {stats['scenarios']})",
        "accepted / exit 2 with a message": f"{stats['accepted']} / {stats['exit 2']}",
        "exit-2 messages not naming the file": stats["unnamed"],
        "tracebacks (crashes)": stats["tracebacks"],
        f"hangs (> {bound} s)": stats["hangs"],
        "slowest input s": round(slowest[0], 3),
        "inputs/s": round((stats["profiles"] + stats["scenarios"]) / took),
        "_stats": stats,
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--examples", type=int, default=20_000, help="hypothesis examples (half profiles, half scenarios)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--bound", type=float, default=5.0, help="seconds an input may take")
    args = p.parse_args(argv)
    res = run(args.examples, args.seed, args.bound)
    print_table(f"profile and scenario fuzz: {args.examples} examples, seed {args.seed}", res)
    return 0 if res["tracebacks (crashes)"] == 0 and res[f"hangs (> {args.bound} s)"] == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
