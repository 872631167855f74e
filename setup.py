"""Builds esp32emu; a wheel compiles the board's hot path with mypyc when this machine can.

``ESP32EMU_MYPYC`` chooses the build:

* unset: a wheel (``pip install .``, ``pip wheel .``, ``python -m build``) compiles the modules
  of ``esp32emu.build.HOT_PATH`` (about 8x fewer instructions per control step, outputs
  bit-identical on the virtual clock) when a C compiler and Python's headers are there, and
  otherwise is pure Python and says why in the package, where ``esp32emu --version`` and the
  daemon's start-up note read it (pip shows no build output). An editable install
  (``pip install -e .``) stays pure Python: an edit there takes effect at the next start.
* ``1``: compile, an editable install too (into the source tree); if it cannot, the build fails.
* ``0``: pure Python.

mypy, which holds mypyc, is a build requirement in pyproject.toml. Metadata lives in
pyproject.toml; this file only adds the extensions.
"""

from __future__ import annotations

import importlib.util
import os
import runpy
import shutil
import sys
import sysconfig
import tempfile
from pathlib import Path
from typing import Any

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.dist import Distribution

# The list lives in the package (esp32emu.build), which `esp32emu --version` reads back.
_BUILD = runpy.run_path(os.path.join("esp32emu", "build.py"))
HOT_PATH: tuple[str, ...] = _BUILD["HOT_PATH"]

#: Commands that write only metadata or a source archive: nothing to compile for them.
_NO_BUILD = {"egg_info", "dist_info", "sdist", "check", "clean"}
#: Commands that install the source tree itself (an editable install).
_IN_TREE = {"editable_wheel", "develop"}


def _requested() -> str:
    """``ESP32EMU_MYPYC``: "1" (compile), "0" (pure Python) or "" (compile a wheel if possible)."""
    value = os.environ.get("ESP32EMU_MYPYC", "")
    if value not in ("", "0", "1"):
        sys.exit(
            f"esp32emu: ESP32EMU_MYPYC={value!r}: allowed 1 (compile the hot path), 0 (pure Python), "
            "or unset (compile a wheel when a C compiler is there)"
        )
    return value


def _why_no_compiler() -> str | None:
    """Why this machine cannot compile a C extension for this Python, or None when it can."""
    from distutils.ccompiler import new_compiler
    from distutils.sysconfig import customize_compiler

    compiler: Any = new_compiler()
    customize_compiler(compiler)
    command = getattr(compiler, "compiler_so", None) or ["cc"]
    if shutil.which(command[0]) is None:
        return "no C compiler at install time"
    with tempfile.TemporaryDirectory() as tmp:
        probe = Path(tmp, "probe.c")
        probe.write_text("#include <Python.h>\nint esp32emu_probe;\n")
        try:
            compiler.compile([str(probe)], output_dir=tmp, include_dirs=[sysconfig.get_paths()["include"]])
        except Exception:
            return "the C compiler could not build against Python.h at install time"
    return None


def _mypycify() -> list[Any]:
    """The hot path's extensions, each shim carrying the digest of the source it is built from
    (``esp32emu.build.compiled_from``)."""
    from mypyc.build import mypycify

    sources = {module: module.replace(".", "/") + ".py" for module in HOT_PATH}
    digests = {module: _BUILD["source_digest"](Path(path)) for module, path in sources.items()}
    extensions = mypycify(list(sources.values()), opt_level="3")
    marks = Path("build", "esp32emu-compiled-from")
    marks.mkdir(parents=True, exist_ok=True)
    for ext in extensions:
        if ext.name in digests:
            mark = marks / f"{ext.name}.c"
            text = _BUILD["compiled_from_c"](digests[ext.name])
            if not mark.is_file() or mark.read_text() != text:  # an unchanged file keeps a rebuild incremental
                mark.write_text(text)
            ext.sources.append(str(mark))
    return extensions


def compile_plan(commands: list[str], *, inplace: bool, requested: str) -> str:
    """What a setup.py run builds: "compile", "compile or fail" (asked for) or "pure"."""
    if set(commands) <= _NO_BUILD or requested == "0":
        return "pure"
    if requested == "1":
        return "compile or fail"
    in_tree = inplace or bool(_IN_TREE & set(commands))
    return "pure" if in_tree else "compile"


class _Distribution(Distribution):
    """Decides what to compile once the command line is parsed: only a build needs mypyc, and an
    editable install compiles only on request."""

    not_compiled_because: str | None = None

    def run_commands(self) -> None:
        inplace = "inplace" in self.get_option_dict("build_ext")
        plan = compile_plan(self.commands, inplace=inplace, requested=_requested())
        if plan != "pure":
            self.ext_modules = self._hot_path(required=plan == "compile or fail")
        super().run_commands()

    def _hot_path(self, *, required: bool) -> list[Any]:
        """The compiled extensions; none (and the reason kept) when this machine cannot build them."""
        why = _why_no_compiler()
        if why is None and importlib.util.find_spec("mypyc") is None:
            why = "mypy (mypyc) not installed at install time"
        if why is None:
            try:
                return _mypycify()
            except SystemExit:  # how mypyc reports a type error
                if required:
                    raise
                why = "mypyc reported errors at install time"
            except Exception as exc:
                if required:
                    raise
                why = f"mypyc failed at install time: {type(exc).__name__}: {exc}"
        if required:
            sys.exit(f"esp32emu: ESP32EMU_MYPYC=1, but the hot path cannot be compiled here: {why}")
        self.not_compiled_because = why
        print(f"esp32emu: installing pure Python ({why}); esp32emu --version says so", file=sys.stderr)
        return []


class _BuildPy(build_py):
    """Puts in the package why a wheel is pure Python when it meant to compile (and removes that
    file when it did not: the build directory outlives a build)."""

    def run(self) -> None:
        super().run()
        if self.editable_mode:
            return
        note = Path(self.build_lib, "esp32emu", _BUILD["NOT_COMPILED_FILE"])
        why = getattr(self.distribution, "not_compiled_because", None)
        if why:
            note.write_text(why + "\n")
        elif note.exists():
            note.unlink()


if __name__ == "__main__":  # how setuptools and pip run this file; a test imports it
    setup(distclass=_Distribution, cmdclass={"build_py": _BuildPy})
