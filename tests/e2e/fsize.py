"""Programs started under a file size limit: the portable way to make their writes fail.

``RLIMIT_FSIZE`` makes a write past the limit fail with ``EFBIG`` on any filesystem and for any
user (no root, no full disk needed); ``SIGXFSZ`` is ignored, as it is for a program run under
``ulimit -f`` by a shell that traps it, so the write returns the error instead of killing.
"""

from __future__ import annotations

import sys
from pathlib import Path

#: How a write past the limit is reported (``ctl state``, the control stream, stderr).
EFBIG = "File too large (EFBIG)"


def limited_python(tmp_path: Path, max_file_bytes: int) -> str:
    """An interpreter whose processes may write files of at most ``max_file_bytes`` (set before
    the exec, so the program starts under it like any program a user runs under a limit)."""
    wrapper = tmp_path / "python-fsize"
    wrapper.write_text(
        f"#!{sys.executable}\n"
        "import os, resource, signal, sys\n"
        "signal.signal(signal.SIGXFSZ, signal.SIG_IGN)\n"
        f"resource.setrlimit(resource.RLIMIT_FSIZE, ({max_file_bytes}, {max_file_bytes}))\n"
        "os.execv(sys.executable, [sys.executable, *sys.argv[1:]])\n"
    )
    wrapper.chmod(0o755)
    return str(wrapper)
