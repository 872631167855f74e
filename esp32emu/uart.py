"""What a UART receiver makes of bytes sent at another baud rate.

Rather than inventing garbage, this replays the wire: the sender's bytes become 8N1 frames
(start bit low, 8 data bits LSB first, stop bit high, idle high) at the sender's baud, and a
receiver at its own baud hunts for start edges and samples mid-bit, as real UART hardware
does. Equal rates give back the input; a mismatch gives the same kind of junk a scope shows.

A receiver starts a frame on a *falling edge* (idle or stop level to low), as UART start-bit
detectors do: after a frame whose stop bit sampled low (a framing error) it waits for the line
to go high again. So a receiver far faster than the sender decodes at most one byte per
falling edge of the sender's bits — at most five per sent byte — and the work per sent byte is
bounded whatever the two rates are (a client at 4 Mbaud or 50 baud costs the same per byte).
"""

from __future__ import annotations

__all__ = ["MAX_CLIENT_BAUD", "MIN_CLIENT_BAUD", "resample"]

#: Rates a client may ask for (the CH343 bridge's range): RFC 2217 requests outside it are refused.
MIN_CLIENT_BAUD = 50
MAX_CLIENT_BAUD = 6_000_000


def _bits(data: bytes) -> list[int]:
    bits: list[int] = []
    for byte in data:
        bits.append(0)
        bits.extend((byte >> k) & 1 for k in range(8))
        bits.append(1)
    return bits


def resample(data: bytes, tx_baud: int, rx_baud: int) -> bytes:
    """Bytes a receiver at ``rx_baud`` decodes from ``data`` sent back to back at ``tx_baud``."""
    if tx_baud == rx_baud or not data:
        return data
    bits = _bits(data)
    n = len(bits)
    ratio = tx_baud / rx_baud  # sender bits per receiver bit

    def level(pos: float) -> int:
        i = int(pos)
        return bits[i] if i < n else 1

    out = bytearray()
    i = 0  # sender bit where the receiver resumes hunting; the line was idle (high) before it
    while True:
        while i < n and bits[i] == 1:
            i += 1
        if i >= n:
            break
        start = float(i)
        if level(start + 0.5 * ratio) == 0:  # else a glitch, not a start bit
            value = 0
            for k in range(8):
                value |= level(start + (1.5 + k) * ratio) << k
            out.append(value)
            i = max(i + 1, int(start + 9.5 * ratio))  # hunt again after the stop sample
        else:
            i = max(i + 1, int(start + 0.5 * ratio))
        # a new start bit needs a falling edge: if the line is still low, wait for it to rise
        while i < n and bits[i] == 0:
            i += 1
    return bytes(out)
