"""The core never reaches up: no module of it imports an outer layer, anywhere in its source.

The core is what runs a board: the emulator, the serial line, the firmware, the plant, the
boundary types, the fault catalogue and the command catalogue, and everything they import. The
outer layers (the control plane, the CLI, the TUI, the test backend, scenarios, the daemon,
the real-time loop and transports, the recording tools) are built on the core and may import it;
the other way round is refused, whether the import is at the top of a module, inside a
function (where it hides an import cycle) or under ``TYPE_CHECKING``.

The scan reads the source with :mod:`ast`, so it sees every import statement, not only the
ones a particular run executes.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

import esp32emu

PACKAGE = Path(esp32emu.__file__).resolve().parent

#: The modules the core is named by; the scan adds everything they import, transitively.
CORE_ROOTS = (
    "esp32emu.emulator",
    "esp32emu.serial_link",
    "esp32emu.boundary",
    "esp32emu.faults",
    "esp32emu.commands",
    "esp32emu.argspec",
    "esp32emu.firmware",
    "esp32emu.plant",
)

#: The outer layers, by module prefix.
OUTER_LAYERS = (
    "esp32emu.control",
    "esp32emu.cli",
    "esp32emu.__main__",
    "esp32emu.tui",
    "esp32emu.testing",
    "esp32emu.scenario",
    "esp32emu.daemon",
    "esp32emu.runtime",
    "esp32emu.transports",  # the real-time loop (transports.loop) and every transport
    "esp32emu.served_files",
    "esp32emu.docgen",
    "esp32emu.tap",
    "esp32emu.tap_rfc2217",
    "esp32emu.record",
    "esp32emu.replay",
    "esp32emu.conformance",
    "esp32emu.plot",
)


def _module_file(root: Path, module: str) -> Path | None:
    """The source file of ``module`` under ``root`` (the directory holding the package), if any."""
    base = root.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def imports_of(source: str, module: str, root: Path) -> set[str]:
    """Every package module ``source`` (the text of ``module``) imports, wherever the statement is.

    ``from esp32emu import x`` counts as importing ``esp32emu.x`` when that is a module, and
    relative imports are resolved against ``module``.
    """
    path = _module_file(root, module)
    package = module if path is not None and path.name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join([*parts, base] if base else parts)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if _module_file(root, sub) is not None else base)
    return {m for m in found if m == "esp32emu" or m.startswith("esp32emu.")}


def _package_modules(root: Path, package: str) -> list[str]:
    """``package`` and, when it is a package, every module in it."""
    path = _module_file(root, package)
    if path is None or path.name != "__init__.py":
        return [package]
    return sorted(
        ".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__") for p in path.parent.rglob("*.py")
    )


def core_imports(root: Path) -> dict[str, set[str]]:
    """Each core module (the roots and everything they import, transitively) -> what it imports."""
    todo = [m for r in CORE_ROOTS for m in _package_modules(root, r)]
    seen: dict[str, set[str]] = {}
    while todo:
        module = todo.pop()
        if module in seen:
            continue
        path = _module_file(root, module)
        assert path is not None, f"{module}: no source under {root}"
        seen[module] = imports_of(path.read_text(), module, root)
        todo += [m for m in seen[module] if not _is_outer(m)]
    return seen


def _is_outer(module: str) -> bool:
    return any(module == layer or module.startswith(layer + ".") for layer in OUTER_LAYERS)


def outer_imports(root: Path) -> list[str]:
    """``core module -> outer module`` for every import of an outer layer by the core."""
    return sorted(
        f"{module} -> {target}"
        for module, targets in core_imports(root).items()
        for target in targets
        if _is_outer(target)
    )


def test_no_core_module_imports_an_outer_layer() -> None:
    assert outer_imports(PACKAGE.parent) == []


def test_the_core_is_what_runs_a_board() -> None:
    """The scan reaches the modules it should (a broken scan would find nothing to refuse)."""
    core = core_imports(PACKAGE.parent)
    assert {
        "esp32emu.emulator",
        "esp32emu.serial_link",
        "esp32emu.firmware.board",
        "esp32emu.plant.robot",
        "esp32emu.faults",
        "esp32emu.commands",
        "esp32emu.profile",
        "esp32emu.rc_link",
    } <= set(core)
    assert {"esp32emu.commands", "esp32emu.faults", "esp32emu.firmware.board"} <= core["esp32emu.emulator"]
    assert not any(_is_outer(m) for m in core)


@pytest.mark.parametrize(
    "source",
    [
        "from esp32emu.control.actions import ACTIONS\n",
        "def hold(self):\n    from esp32emu.control.actions import ACTIONS\n",
        "if TYPE_CHECKING:\n    from esp32emu.testing.handle import BoardHandle\n",
        "class A:\n    def f(self):\n        import esp32emu.daemon\n",
        "from esp32emu import tui\n",
        "from .transports import loop\n",
    ],
)
def test_an_outer_import_is_found_wherever_it_is_written(source: str) -> None:
    found = imports_of(source, "esp32emu.emulator", PACKAGE.parent)
    assert any(_is_outer(m) for m in found), found


def test_a_lazy_import_of_the_control_plane_in_the_emulator_is_refused(tmp_path: Path) -> None:
    """A copy of the package whose emulator imports the control plane inside a method fails the scan."""
    import shutil

    copy = tmp_path / "esp32emu"
    shutil.copytree(PACKAGE, copy, ignore=shutil.ignore_patterns("__pycache__", "*.so"))
    emulator = copy / "emulator.py"
    emulator.write_text(
        emulator.read_text() + "\n\ndef _limits() -> object:\n    from esp32emu.control.actions import ACTIONS\n\n"
        "    return ACTIONS\n"
    )
    assert outer_imports(tmp_path) == ["esp32emu.emulator -> esp32emu.control.actions"]
