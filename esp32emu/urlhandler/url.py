"""``esp32emu://[PROFILE][?key=value&...]``: what a board behind a pyserial URL is made of.

The part before ``?`` names the profile as ``--profile`` does (a shipped name or a path to a
``.toml`` file; empty: the default profile); the query takes the daemon's options that make
sense in a process of the user's own. Each key appears once, every value is checked, and a
bad one is refused with the key, the value and what is allowed, before any board exists.
"""

from __future__ import annotations

import urllib.parse
from dataclasses import dataclass

from serial import SerialException

from esp32emu.errors import ProfileError, did_you_mean
from esp32emu.profile import Profile, load_profile
from esp32emu.profile_files import DEFAULT_PROFILE

__all__ = ["DEFAULT_PROFILE", "SCHEME", "URL_KEYS", "BoardUrl", "UrlError", "parse_url"]

SCHEME = "esp32emu"

#: The query keys, what each one sets (the daemon's flag of the same name), for messages and docs.
URL_KEYS: dict[str, str] = {
    "profile": "board profile, a shipped name or a .toml path (as --profile; or before the '?')",
    "seed": "seed for every random source, a whole number (as --seed; default 0)",
    "telemetry_hz": "telemetry lines a second: 0 (events only) or a divisor of firmware.control_hz (as --telemetry-hz)",
    "record": "record every stream to this .jsonl or .mcap file (as --record)",
}


class UrlError(SerialException, ValueError):  # type: ignore[misc]  # pyserial is untyped
    """A bad ``esp32emu://`` URL: a ``SerialException`` as pyserial's own handlers raise, and
    a ``ValueError`` as ``serial_for_url`` raises for a URL it cannot use at all."""


@dataclass(frozen=True, slots=True)
class BoardUrl:
    """A parsed ``esp32emu://`` URL: the board it asks for."""

    url: str
    profile: str = DEFAULT_PROFILE
    seed: int = 0
    telemetry_hz: int | None = None
    record: str | None = None

    def load_profile(self) -> Profile:
        """The profile, with ``telemetry_hz`` applied (UrlError naming the profile when it is bad)."""
        try:
            profile = load_profile(self.profile)
        except ProfileError as exc:
            text = str(exc)
            where = "" if self.profile in text else f" {self.profile!r}"
            raise UrlError(f"{self.url}: bad profile{where}: {text}") from None
        if self.telemetry_hz is None:
            return profile
        try:
            return profile.with_telemetry_hz(self.telemetry_hz)
        except ValueError as exc:
            raise UrlError(f"{self.url}: telemetry_hz={exc}") from None


def _whole_number(url: str, key: str, text: str) -> int:
    try:
        return int(text, 10)
    except ValueError:
        raise UrlError(f"{url}: {key}={text!r} is not a whole number") from None


def parse_url(url: str) -> BoardUrl:
    """Check ``url`` completely and return the board it names (raises :class:`UrlError`)."""
    scheme, sep, rest = url.partition("://")
    if not sep or scheme.lower() != SCHEME:
        raise UrlError(f"{url!r}: not an {SCHEME}:// URL (expected {SCHEME}://[PROFILE][?key=value&...])")
    location, _, query = rest.partition("?")
    location = urllib.parse.unquote(location)
    allowed = ", ".join(URL_KEYS)
    values: dict[str, str] = {}
    for pair in query.split("&") if query else ():
        key, eq, value = (urllib.parse.unquote_plus(part) for part in pair.partition("="))
        if key not in URL_KEYS:
            raise UrlError(f"{url}: unknown key {key!r}{did_you_mean(key, URL_KEYS)} (allowed: {allowed})")
        if key in values:
            raise UrlError(f"{url}: {key} given twice")
        if not eq or not value:
            raise UrlError(f"{url}: {key} needs a value ({key}=...: {URL_KEYS[key]})")
        values[key] = value
    if location and "profile" in values:
        raise UrlError(f"{url}: two profiles, {location!r} before the '?' and profile={values['profile']!r}: give one")
    hz = values.get("telemetry_hz")
    return BoardUrl(
        url=url,
        profile=location or values.get("profile", DEFAULT_PROFILE),
        seed=_whole_number(url, "seed", values["seed"]) if "seed" in values else 0,
        telemetry_hz=None if hz is None else _whole_number(url, "telemetry_hz", hz),
        record=values.get("record"),
    )
