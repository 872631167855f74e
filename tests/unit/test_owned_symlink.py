"""The words of a refused ``--link``: what is there, and whose it probably is."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from esp32emu.owned_paths import OwnedSymlink, PathInUseError


def test_a_link_to_a_live_pty_is_refused_as_probably_another_esp32emus(tmp_path: Path) -> None:
    """A second daemon on a running one's --link was told "esp32emu did not make it"."""
    master, slave = os.openpty()
    try:
        pts = os.ttyname(slave)
        link = tmp_path / "esp32"
        link.symlink_to(pts)
        with pytest.raises(PathInUseError) as exc:
            OwnedSymlink(str(link)).point_at("/dev/pts/elsewhere")
        text = str(exc.value)
        assert f"--link {link}: a symlink to {pts}" in text
        assert "live" in text and "another running esp32emu" in text and "another --link path" in text
        assert "did not make it" not in text
        assert os.readlink(link) == pts  # left untouched
    finally:
        os.close(master)
        os.close(slave)


def test_someone_elses_symlink_keeps_its_wording(tmp_path: Path) -> None:
    (tmp_path / "mine").write_text("")
    link = tmp_path / "esp32"
    link.symlink_to(tmp_path / "mine")
    with pytest.raises(PathInUseError, match="esp32emu did not make it; remove it or choose another path"):
        OwnedSymlink(str(link)).point_at("/dev/pts/elsewhere")
