"""Reading a user's TOML file (profile or scenario) without tripping over what is in it.

``tomllib`` is recursive and trusts its input to be text: a byte that is not UTF-8 raises
``UnicodeDecodeError`` and a few thousand nested brackets raise ``RecursionError``, and code
walking the parsed document recursively (merging ``extends``, printing a value) would fail the
same way later. These helpers turn both into a :class:`TomlFileError` carrying the line and the
dotted key, and refuse documents nested deeper than :data:`MAX_NESTING` up front, so every
consumer after them walks a small tree.
"""

from __future__ import annotations

from typing import Any

from esp32emu._toml import tomllib

__all__ = ["MAX_NESTING", "TomlFileError", "decode_text", "parse_text"]

#: Deepest nesting of tables and arrays a profile or scenario may use (the formats need 3).
MAX_NESTING = 32


class TomlFileError(ValueError):
    """A file is not usable TOML; ``line`` (1-based) and ``key`` say where, when known."""

    def __init__(self, message: str, *, line: int | None = None, key: str = "") -> None:
        super().__init__(message)
        self.line = line
        self.key = key


def decode_text(data: bytes) -> str:
    """UTF-8 text of a file, or a TomlFileError naming the line and byte that is not."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        bad = data[exc.start : exc.start + 1].hex()
        raise TomlFileError(
            f"byte 0x{bad} at offset {exc.start} is not UTF-8 (a TOML file is UTF-8 text)", line=line
        ) from None


def parse_text(text: str) -> dict[str, Any]:
    """``tomllib.loads`` with nesting bounded; raises tomllib.TOMLDecodeError or TomlFileError."""
    _check_dotted_keys(text)  # tomllib takes quadratic time over a key of thousands of parts
    try:
        doc: dict[str, Any] = tomllib.loads(text)
    except RecursionError:
        line, key = _deep_spot(text)
        raise TomlFileError(
            f"{'key ' + key + ': ' if key else ''}nested too deeply to read "
            f"(allowed: {MAX_NESTING} levels of tables and arrays)",
            line=line,
            key=key,
        ) from None
    too_deep = _first_too_deep(doc)
    if too_deep is not None:
        raise TomlFileError(f"key {too_deep}: nested more than {MAX_NESTING} levels of tables and arrays", key=too_deep)
    return doc


def _check_dotted_keys(text: str) -> None:
    """Refuse a key or table header with more than MAX_NESTING dotted parts, before parsing."""
    if text.count(".") <= MAX_NESTING:
        return
    for number, line in enumerate(text.splitlines(), 1):
        key = line.split("=", 1)[0] if "=" in line else (line if line.lstrip().startswith("[") else "")
        if key.count(".") > MAX_NESTING:
            shown = key.strip()[:40] + "..."
            raise TomlFileError(
                f"key {shown}: more than {MAX_NESTING} dotted parts (allowed: {MAX_NESTING} levels)",
                line=number,
                key=shown,
            )


def _deep_spot(text: str) -> tuple[int | None, str]:
    """Line and key where inline brackets first nest beyond MAX_NESTING (a rough scan for the message)."""
    depth = 0
    quote = ""
    for number, line in enumerate(text.splitlines(), 1):
        for ch in line:
            if quote:
                if ch == quote:
                    quote = ""
            elif ch in "\"'":
                quote = ch
            elif ch == "#":
                break
            elif ch in "[{":
                depth += 1
                if depth > MAX_NESTING:
                    key = line.split("=", 1)[0].strip() if "=" in line else ""
                    return number, key[:60]
            elif ch in "]}":
                depth = max(0, depth - 1)
    return None, ""


def _first_too_deep(doc: dict[str, Any]) -> str | None:
    """Dotted path (shortened) of the first value nested beyond MAX_NESTING, walked iteratively."""
    stack: list[tuple[Any, tuple[str, ...]]] = [(doc, ())]
    while stack:
        value, path = stack.pop()
        if len(path) > MAX_NESTING:
            shown = ".".join(path[:3]) + "..." if len(path) > 3 else ".".join(path)
            return shown
        if isinstance(value, dict):
            stack.extend((v, (*path, str(k))) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((v, (*path, f"[{i}]")) for i, v in enumerate(value))
    return None
