"""Which build runs (pure Python or compiled with mypyc) is known, and a stale build is caught.

The suite runs on both builds (``.ci/run`` compiles the hot path for one of its Pythons).
``ESP32EMU_EXPECT_COMPILED=1`` says the run is meant to test the compiled build: without it
the hot path must be pure Python, so a compiled module left in a source tree cannot be tested
by mistake in place of the code beside it, and with it every hot-path module must be compiled,
so a failed build cannot pass as a compiled run.
"""

from __future__ import annotations

import importlib
import importlib.machinery
import os
import subprocess
import sys
from pathlib import Path

import pytest

from esp32emu import build

EXPECT_COMPILED = os.environ.get("ESP32EMU_EXPECT_COMPILED") == "1"


def test_the_hot_path_runs_the_build_this_run_expects() -> None:
    expected = list(build.HOT_PATH) if EXPECT_COMPILED else []
    assert build.compiled_modules() == expected, build.describe()
    assert build.stale_modules() == []
    for name in build.HOT_PATH:
        loaded = importlib.import_module(name).__file__
        assert loaded is not None
        is_extension = loaded.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))
        assert is_extension == EXPECT_COMPILED, f"{name} loaded from {loaded}"


def test_version_names_the_build() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "esp32emu", "--version"], capture_output=True, text=True, check=True
    ).stdout
    n = len(build.HOT_PATH)
    want = f"hot path compiled with mypyc ({n} of {n} modules)" if EXPECT_COMPILED else "pure Python"
    assert out.strip() == f"esp32emu 0.1.0 ({want})"


def _fake_tree(root: Path) -> None:
    for name in build.HOT_PATH:
        build.source_file(name, root).parent.mkdir(parents=True, exist_ok=True)
        build.source_file(name, root).write_text("")


def test_a_compiled_file_beside_the_source_is_what_runs(tmp_path: Path) -> None:
    _fake_tree(tmp_path)
    assert build.compiled_modules(tmp_path) == []
    assert build.describe(tmp_path) == "pure Python"
    board = build.source_file("esp32emu.firmware.board", tmp_path)
    so = board.with_suffix(importlib.machinery.EXTENSION_SUFFIXES[0])
    so.write_bytes(b"")
    assert build.compiled_modules(tmp_path) == ["esp32emu.firmware.board"]
    assert build.describe(tmp_path) == f"hot path compiled with mypyc (1 of {len(build.HOT_PATH)} modules)"


def test_a_source_edited_after_its_build_is_stale(tmp_path: Path) -> None:
    _fake_tree(tmp_path)
    robot = build.source_file("esp32emu.plant.robot", tmp_path)
    so = robot.with_suffix(importlib.machinery.EXTENSION_SUFFIXES[0])
    so.write_bytes(b"")
    os.utime(so, (1_000_000, 1_000_000))
    os.utime(robot, (1_000_000, 1_000_000))
    assert build.stale_modules(tmp_path) == []  # built from this source
    os.utime(robot, (1_000_100, 1_000_100))  # edited 100 s after the build
    assert build.stale_modules(tmp_path) == ["esp32emu.plant.robot"]
    assert build.describe(tmp_path).endswith("; STALE, edited since the build: esp32emu.plant.robot")


def test_a_rebuild_that_keeps_the_shim_is_not_stale(tmp_path: Path) -> None:
    """``build_ext --inplace`` reusing ``build/`` replaces only the group library: the module's
    own file (a shim naming that library) keeps its old time, the code behind it is new."""
    _fake_tree(tmp_path)
    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    robot = build.source_file("esp32emu.plant.robot", tmp_path)
    shim = robot.with_suffix(suffix)
    shim.write_bytes(b"\x7fELF...0123456789abcdef0123__mypyc\x00...init_esp32emu___plant___robot\x00")
    library = tmp_path / f"0123456789abcdef0123__mypyc{suffix}"
    library.write_bytes(b"")
    os.utime(shim, (1_000_000, 1_000_000))
    os.utime(robot, (1_000_100, 1_000_100))  # edited after the first build
    os.utime(library, (1_000_200, 1_000_200))  # and rebuilt since
    assert build.stale_modules(tmp_path) == []
    os.utime(robot, (1_000_300, 1_000_300))  # edited again, not rebuilt
    assert build.stale_modules(tmp_path) == ["esp32emu.plant.robot"]
    library.unlink()  # a shim whose library is gone: its own time is all there is
    os.utime(robot, (1_000_100, 1_000_100))
    assert build.stale_modules(tmp_path) == ["esp32emu.plant.robot"]


def test_setup_compiles_exactly_the_hot_path() -> None:
    import runpy

    root = Path(build.__file__).resolve().parent.parent
    text = (root / "setup.py").read_text()
    assert 'runpy.run_path(os.path.join("esp32emu", "build.py"))["HOT_PATH"]' in text
    assert runpy.run_path(str(root / "esp32emu" / "build.py"))["HOT_PATH"] == build.HOT_PATH


def test_the_daemon_warns_of_a_stale_build_before_serving(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from esp32emu import cli

    _fake_tree(tmp_path)
    board = build.source_file("esp32emu.firmware.board", tmp_path)
    so = board.with_suffix(importlib.machinery.EXTENSION_SUFFIXES[0])
    so.write_bytes(b"")
    os.utime(so, (1_000_000, 1_000_000))
    monkeypatch.setattr(build, "_PACKAGE_ROOT", tmp_path)
    cli._warn_if_stale_build()
    err = capsys.readouterr().err
    assert err.startswith("esp32emu: warning: esp32emu.firmware.board changed since they were compiled")
    assert str(so) in err
    os.utime(board, (1_000_000, 1_000_000))
    cli._warn_if_stale_build()
    assert capsys.readouterr().err == ""
