"""Reading a user's TOML file (profile or scenario) without tripping over what is in it.

``tomllib`` is recursive and trusts its input to be text: a byte that is not UTF-8 raises
``UnicodeDecodeError``, a few thousand nested brackets raise ``RecursionError``, and a decimal
integer longer than Python's int-to-text limit (4300 digits) raises a bare ``ValueError``; code
walking the parsed document recursively (merging ``extends``, printing a value) would fail the
same way later, and a hex integer that parsed cannot even be printed in a range message. These
helpers turn all of them into a :class:`TomlFileError` carrying the line and the dotted key,
refuse documents nested deeper than :data:`MAX_NESTING` up front, and refuse integers outside
the 64 bits the TOML specification gives them, so every consumer after them walks a small tree
of printable values.
"""

from __future__ import annotations

import re
from typing import Any

from esp32emu._toml import tomllib

__all__ = ["INT_RANGE", "MAX_NESTING", "TomlFileError", "decode_text", "parse_text"]

#: Deepest nesting of tables and arrays a profile or scenario may use (the formats need 3).
MAX_NESTING = 32
#: The integers TOML has: 64-bit signed ("an integer that cannot be represented losslessly
#: must be an error", says the specification); no profile or scenario value comes near.
INT_RANGE = (-(2**63), 2**63 - 1)
_INT_RANGE_TEXT = f"a TOML integer is 64-bit: {INT_RANGE[0]} to {INT_RANGE[1]}"
#: An integer literal as TOML writes one (decimal, hex, octal, binary; ``_`` between digits).
_INT_LITERAL = re.compile(r"(?<![\w.:+-])([+-]?)(0x[0-9A-Fa-f_]+|0o[0-7_]+|0b[01_]+|[0-9][0-9_]*)(?![\w.:-])")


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
    except tomllib.TOMLDecodeError:
        raise
    except ValueError:  # int("1" * 5000): longer than Python turns into a number
        line, key = _huge_integer_spot(text)
        raise _out_of_range(key, line) from None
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
    huge = _first_huge_integer(doc)
    if huge is not None:
        raise _out_of_range(huge, _huge_integer_spot(text)[0])
    return doc


def _out_of_range(key: str, line: int | None) -> TomlFileError:
    """The error for an integer beyond 64 bits; the number itself is not shown (it may not print)."""
    where = f"key {key}: " if key else ""
    return TomlFileError(f"{where}integer out of range ({_INT_RANGE_TEXT})", line=line, key=key)


def _first_huge_integer(doc: dict[str, Any]) -> str | None:
    """Dotted key (``step[2].rc.ch5``) of the first integer outside :data:`INT_RANGE`, or None."""
    lo, hi = INT_RANGE
    stack: list[tuple[Any, str]] = [(doc, "")]
    while stack:
        value, key = stack.pop()
        if isinstance(value, int) and not lo <= value <= hi:
            return key
        if isinstance(value, dict):
            stack.extend((v, f"{key}.{k}" if key else str(k)) for k, v in reversed(value.items()))
        elif isinstance(value, list):
            stack.extend((v, f"{key}[{i}]") for i, v in reversed(list(enumerate(value))))
    return None


def _huge_integer_spot(text: str) -> tuple[int | None, str]:
    """Line and key of the first integer literal outside :data:`INT_RANGE` (a rough scan for the message).

    Strings and comments are skipped line by line, as in :func:`_deep_spot`; the value is
    judged by its digits before any conversion, since a long decimal one cannot be converted.
    """
    table = ""
    for number, line in enumerate(text.splitlines(), 1):
        code = _code_of(line)
        if code.lstrip().startswith("["):
            table = code.strip().strip("[]").strip()
            continue
        for literal in _INT_LITERAL.finditer(code):
            if _beyond_int_range(literal.group(1), literal.group(2).replace("_", "")):
                key = line.split("=", 1)[0].strip() if "=" in line else ""
                return number, (f"{table}.{key}" if table and key else key)[:60]
    return None, ""


def _beyond_int_range(sign: str, digits: str) -> bool:
    if digits[:2] in ("0x", "0o", "0b"):
        value = int(digits, 0)  # powers of two: no text-length limit applies
    elif len(digits) > 20:
        return True
    else:
        value = int(digits)
    value = -value if sign == "-" else value
    return not INT_RANGE[0] <= value <= INT_RANGE[1]


def _code_of(line: str) -> str:
    """``line`` with its strings blanked and its comment cut (single-line strings only)."""
    out: list[str] = []
    quote = ""
    for ch in line:
        if quote:
            if ch == quote:
                quote = ""
            out.append(" ")
        elif ch in "\"'":
            quote = ch
            out.append(" ")
        elif ch == "#":
            break
        else:
            out.append(ch)
    return "".join(out)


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
    for number, line in enumerate(text.splitlines(), 1):
        for ch in _code_of(line):
            if ch in "[{":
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
