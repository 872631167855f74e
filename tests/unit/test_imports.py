"""Every module of the package imports, and every Python file of the project compiles, here.

``.ci/run`` runs the unit tests on the oldest and newest supported Pythons (and on the compiled
build) but only a few end-to-end sessions there. A module that only the daemon, the TUI or a
script loads would otherwise meet an interpreter's syntax or standard library (``tomllib`` on
3.10, a name added to ``typing`` or ``datetime`` later) only in a session nobody ran on it.
"""

from __future__ import annotations

import importlib
import pkgutil
from pathlib import Path

import pytest

import esp32emu

ROOT = Path(__file__).resolve().parents[2]
#: The project's own Python outside the package: scripts and examples a user runs as they are.
SCRIPT_DIRS = ("bench", "stress", "examples", "tests")


def _modules() -> list[str]:
    names = [m.name for m in pkgutil.walk_packages(esp32emu.__path__, "esp32emu.")]
    return sorted(n for n in names if not n.endswith(".__main__"))  # __main__ runs the CLI


@pytest.mark.parametrize("name", _modules())
def test_module_imports(name: str) -> None:
    assert importlib.import_module(name).__name__ == name


def test_the_walk_finds_the_whole_package() -> None:
    on_disk = {
        ".".join(p.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")
        for p in (ROOT / "esp32emu").rglob("*.py")
    }
    assert on_disk - {"esp32emu.__main__"} == set(_modules()) | {"esp32emu"}


def test_every_script_compiles() -> None:
    files = [p for d in SCRIPT_DIRS for p in sorted((ROOT / d).rglob("*.py"))]
    assert len(files) > 100, files[:3]
    for path in files:
        compile(path.read_text(encoding="utf-8"), str(path), "exec", dont_inherit=True)
