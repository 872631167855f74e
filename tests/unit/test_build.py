"""Which build runs (pure Python or compiled with mypyc) is told truthfully, a compiled module
not built from the ``.py`` beside it is caught, and setup.py builds what each install should.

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
import re
import runpy
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from esp32emu import build

EXPECT_COMPILED = os.environ.get("ESP32EMU_EXPECT_COMPILED") == "1"
ROOT = Path(__file__).resolve().parents[2]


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


def _compiled_from(source: Path, digest: str | None = None) -> Path:
    """A fake compiled module beside ``source`` that says it was built from ``digest`` (by
    default the source's own), as setup.py links it in."""
    so = source.with_suffix(importlib.machinery.EXTENSION_SUFFIXES[0])
    mark = b"" if digest == "" else build.COMPILED_FROM_TAG + (digest or build.source_digest(source)).encode()
    so.write_bytes(b"\x7fELF...code..." + mark + b"\x00...more code")
    return so


def test_a_compiled_file_beside_the_source_is_what_runs(tmp_path: Path) -> None:
    _fake_tree(tmp_path)
    assert build.compiled_modules(tmp_path) == []
    assert build.describe(tmp_path) == "pure Python"
    _compiled_from(build.source_file("esp32emu.firmware.board", tmp_path))
    assert build.compiled_modules(tmp_path) == ["esp32emu.firmware.board"]
    assert build.describe(tmp_path) == f"hot path compiled with mypyc (1 of {len(build.HOT_PATH)} modules)"


def test_a_source_edited_after_its_build_is_stale_whatever_the_file_times(tmp_path: Path) -> None:
    _fake_tree(tmp_path)
    robot = build.source_file("esp32emu.plant.robot", tmp_path)
    robot.write_text("x = 1\n")
    so = _compiled_from(robot)
    os.utime(so, (1_000_000, 1_000_000))
    os.utime(robot, (1_000_100, 1_000_100))  # an installer wrote the .py after the .so
    assert build.stale_modules(tmp_path) == []
    assert build.describe(tmp_path) == f"hot path compiled with mypyc (1 of {len(build.HOT_PATH)} modules)"
    robot.write_text("x = 2\n")  # edited since the build
    os.utime(robot, (999_000, 999_000))  # even with an older time than the build's
    assert build.stale_modules(tmp_path) == ["esp32emu.plant.robot"]
    assert build.describe(tmp_path).endswith("; STALE, not compiled from the .py beside it: esp32emu.plant.robot")
    robot.write_text("x = 1\n")  # the edit undone: the compiled code is that source's again
    assert build.stale_modules(tmp_path) == []


def test_a_compiled_module_that_does_not_say_its_source_is_stale(tmp_path: Path) -> None:
    """One built without this setup.py (or by an older one) cannot be vouched for."""
    _fake_tree(tmp_path)
    imu = build.source_file("esp32emu.plant.imu", tmp_path)
    _compiled_from(imu, digest="")
    assert build.compiled_from(imu.with_suffix(importlib.machinery.EXTENSION_SUFFIXES[0])) is None
    assert build.stale_modules(tmp_path) == ["esp32emu.plant.imu"]


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_the_digest_setup_links_in_is_found_in_the_built_library(tmp_path: Path) -> None:
    """setup.py adds :func:`build.compiled_from_c` to each module's sources; compiled with the
    flags mypyc uses (optimised, symbols hidden), the digest is still in the file."""
    digest = build.source_digest(Path(build.__file__))
    c = tmp_path / "mark.c"
    c.write_text(build.compiled_from_c(digest))
    so = tmp_path / ("mark" + importlib.machinery.EXTENSION_SUFFIXES[0])
    subprocess.run(["cc", "-shared", "-fPIC", "-O3", "-fvisibility=hidden", "-o", str(so), str(c)], check=True)
    assert build.compiled_from(so) == digest


def test_a_wheel_that_could_not_compile_says_why(tmp_path: Path) -> None:
    _fake_tree(tmp_path)
    assert build.not_compiled_because(tmp_path) is None
    (tmp_path / "esp32emu" / build.NOT_COMPILED_FILE).write_text("no C compiler at install time\n")
    assert build.not_compiled_because(tmp_path) == "no C compiler at install time"
    assert build.describe(tmp_path) == "pure Python (no C compiler at install time)"


def _setup_py() -> dict[str, Any]:
    """setup.py's functions, without running setup()."""
    return runpy.run_path(str(ROOT / "setup.py"), run_name="esp32emu_setup")


def test_setup_compiles_exactly_the_hot_path() -> None:
    assert _setup_py()["HOT_PATH"] == build.HOT_PATH


@pytest.mark.parametrize(
    ("commands", "inplace", "requested", "plan"),
    [
        (["bdist_wheel"], False, "", "compile"),  # pip install ., pip wheel ., python -m build
        (["editable_wheel"], False, "", "pure"),  # pip install -e .
        (["editable_wheel"], False, "1", "compile or fail"),
        (["build_ext"], True, "", "pure"),  # setup.py build_ext --inplace
        (["build_ext"], True, "1", "compile or fail"),
        (["bdist_wheel"], False, "0", "pure"),
        (["bdist_wheel"], False, "1", "compile or fail"),
        (["egg_info"], False, "", "pure"),  # metadata only: mypyc need not run
        (["dist_info"], False, "1", "pure"),
        (["sdist"], False, "", "pure"),
    ],
)
def test_a_wheel_compiles_and_an_editable_install_only_when_asked(
    commands: list[str], inplace: bool, requested: str, plan: str
) -> None:
    assert _setup_py()["compile_plan"](commands, inplace=inplace, requested=requested) == plan


def test_setup_refuses_an_unknown_esp32emu_mypyc(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ESP32EMU_MYPYC", "yes")
    with pytest.raises(SystemExit, match="ESP32EMU_MYPYC='yes': allowed 1"):
        _setup_py()["_requested"]()


def test_setup_finds_no_compiler_where_there_is_none(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "/nonexistent/cc")
    assert _setup_py()["_why_no_compiler"]() == "no C compiler at install time"


@pytest.mark.skipif(shutil.which("cc") is None, reason="needs a C compiler")
def test_setup_finds_a_compiler_that_cannot_build_against_python_h(monkeypatch: pytest.MonkeyPatch) -> None:
    """As on a system Python without its headers package: here the C library's headers are hidden."""
    monkeypatch.setenv("CC", "cc -nostdinc")
    assert _setup_py()["_why_no_compiler"]() == "the C compiler could not build against Python.h at install time"


def test_a_wheel_that_meant_to_compile_and_could_not_says_why_in_the_package(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    setup_py = _setup_py()
    monkeypatch.setenv("CC", "/nonexistent/cc")
    dist = setup_py["_Distribution"]({"packages": []})
    assert dist._hot_path(required=False) == []
    assert "esp32emu: installing pure Python (no C compiler at install time)" in capsys.readouterr().err
    (tmp_path / "esp32emu").mkdir()
    build_py = setup_py["_BuildPy"](dist)
    build_py.build_lib = str(tmp_path)
    build_py.ensure_finalized()
    build_py.run()
    assert build.not_compiled_because(tmp_path) == "no C compiler at install time"
    dist.not_compiled_because = None  # the next build in the same build directory compiled
    build_py.run()
    assert not (tmp_path / "esp32emu" / build.NOT_COMPILED_FILE).exists()


def test_esp32emu_mypyc_1_fails_the_build_where_it_cannot_compile(monkeypatch: pytest.MonkeyPatch) -> None:
    setup_py = _setup_py()
    monkeypatch.setenv("CC", "/nonexistent/cc")
    dist = setup_py["_Distribution"]({"packages": []})
    with pytest.raises(SystemExit, match="ESP32EMU_MYPYC=1, but the hot path cannot be compiled here: no C compiler"):
        dist._hot_path(required=True)


def test_the_container_image_builds_the_compiled_wheel() -> None:
    """The Dockerfile's build stage has what setup.py needs to compile the hot path (setup.py
    itself, the readme the metadata names, a C compiler) and fails rather than build it pure."""
    docker = (ROOT / "Dockerfile").read_text()
    stages = docker.split("\nFROM ")[1:]
    build_stage = next(stage for stage in stages if stage.split("\n", 1)[0].endswith(" AS build"))
    copied = [name for sources in re.findall(r"^COPY (.+) \S+$", build_stage, re.M) for name in sources.split()]
    readme = re.search(r'^readme = "([^"]+)"', (ROOT / "pyproject.toml").read_text(), re.M)
    assert readme is not None
    for needed in ("pyproject.toml", "setup.py", readme[1], "esp32emu"):
        assert needed in copied, f"the build stage does not copy {needed}: {copied}"
    assert re.search(r"^RUN apt-get update && apt-get install [^\n]*\bgcc\b", build_stage, re.M)
    assert re.search(r"^RUN ESP32EMU_MYPYC=1 pip wheel ", build_stage, re.M)


def test_the_daemon_warns_of_a_stale_build_before_serving(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from esp32emu import cli

    _fake_tree(tmp_path)
    board = build.source_file("esp32emu.firmware.board", tmp_path)
    so = _compiled_from(board, digest="deadbeef")
    monkeypatch.setattr(build, "_PACKAGE_ROOT", tmp_path)
    cli._warn_about_the_build()
    err = capsys.readouterr().err
    assert err.startswith("esp32emu: warning: esp32emu.firmware.board changed since they were compiled")
    assert str(so) in err
    assert err.count("\n") == 1
    _compiled_from(board)
    cli._warn_about_the_build()
    assert capsys.readouterr().err == ""


def test_the_daemon_notes_a_pure_build_that_meant_to_compile(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from esp32emu import cli

    _fake_tree(tmp_path)
    monkeypatch.setattr(build, "_PACKAGE_ROOT", tmp_path)
    cli._warn_about_the_build()
    assert capsys.readouterr().err == ""  # pure by choice (an editable install): nothing to say
    (tmp_path / "esp32emu" / build.NOT_COMPILED_FILE).write_text("no C compiler at install time\n")
    cli._warn_about_the_build()
    err = capsys.readouterr().err
    assert err.startswith("esp32emu: note: pure Python build (no C compiler at install time)")
    assert err.count("\n") == 1
