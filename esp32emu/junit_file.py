"""A JUnit XML report written where the user asked (``--junit FILE`` of ``scenario``,
``replay`` and ``conformance``), by the rule of :mod:`esp32emu.owned_paths`.

A report replaces only an earlier esp32emu report (its root is marked ``name="esp32emu"``) or
an empty file; a user's file, a directory or a symlink at the path is refused, untouched.
The path is checked before a run as well as at the end, so that a long run does not finish
only to find it cannot write its report. Missing parent directories are created, as CI
report paths such as ``out/junit.xml`` expect.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

from esp32emu.errors import EmuError
from esp32emu.owned_paths import PathInUseError, open_output_file, output_file_refusal

__all__ = ["JunitPathError", "check_junit_path", "write_junit_file"]

#: The root's ``name``: what marks a report as one esp32emu wrote (and may replace).
MARK = "esp32emu"


class JunitPathError(EmuError):
    """The ``--junit`` path holds something esp32emu may not replace, or cannot be written."""


def _is_our_report(head: bytes) -> bool:
    start = head.find(b"<testsuites")
    if start < 0:
        return False
    tag = head[start : head.find(b">", start)]
    return f'name="{MARK}"'.encode() in tag


def check_junit_path(path: str) -> None:
    """Raise :class:`JunitPathError` now if the report could not be written at ``path``."""
    problem = output_file_refusal(path, what="--junit", ours=_is_our_report, missing_dirs_ok=True)
    if problem is not None:
        raise JunitPathError(problem)


def write_junit_file(root: ET.Element, path: str) -> None:
    """Write ``root`` (a ``<testsuites>`` element) to ``path`` as an indented JUnit file."""
    root.set("name", MARK)
    ET.indent(root)
    data = ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"
    parent = os.path.dirname(path)
    try:
        if parent:
            os.makedirs(parent, exist_ok=True)
        fd = open_output_file(path, what="--junit", ours=_is_our_report)
    except PathInUseError as exc:
        raise JunitPathError(str(exc)) from None
    except OSError as exc:
        raise JunitPathError(f"--junit {path}: cannot create the directory {parent}: {exc.strerror}") from None
    with os.fdopen(fd, "wb") as f:
        f.write(data)
