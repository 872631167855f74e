"""The container files hold together without a Docker daemon: what can be checked as text.

(``docker compose config`` and ``hadolint`` are not in the test dependencies; see the README.)
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def _services(text: str) -> dict[str, str]:
    """Top-level ``services:`` entries of a compose file -> their indented block."""
    body = text.split("\nservices:\n", 1)[1]
    body = re.split(r"\n(?=\S)", body, maxsplit=1)[0]  # up to the next top-level key
    out: dict[str, str] = {}
    for m in re.finditer(r"^  (\w+):\n((?:    .*\n|\s*\n)*)", body + "\n", re.M):
        out[m[1]] = m[2]
    return out


def test_every_service_can_be_built_here() -> None:
    services = _services((ROOT / "docker-compose.yml").read_text())
    assert set(services) == {"board", "jetson"}
    for name, block in services.items():
        assert re.search(r"^    build: \.", block, re.M), f"{name} has no build: (compose would try to pull it)"
        assert re.search(r"^    image: esp32emu$", block, re.M), name


def test_the_recording_goes_where_uid_10001_can_write() -> None:
    compose = (ROOT / "docker-compose.yml").read_text()
    board = _services(compose)["board"]
    record = re.search(r'"--record", "(/[^"]+)/[^"/]+"', board)
    assert record, board
    mounts = re.findall(r"^      - ([^:\s]+):(\S+)$", board, re.M)
    target = [src for src, dst in mounts if dst == record[1]]
    assert target == ["recordings"], f"{record[1]} must be the named volume, not a host path: {mounts}"
    assert re.search(r"^volumes:\n  recordings:", compose, re.M)
    docker = (ROOT / "Dockerfile").read_text()
    assert "USER 10001:10001" in docker
    # the directory exists in the image, owned by the board's user, so the volume starts writable
    assert re.search(r"install -d -o esp32emu -g esp32emu [^\n]*/work/out", docker)
    assert 'VOLUME ["/work/out"]' in docker
