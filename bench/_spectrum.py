"""The dominant frequency of a sampled signal, as the realistic-world benches report it."""

from __future__ import annotations

import numpy as np


def dominant_hz(values: list[float], rate_hz: float) -> float:
    """The largest peak of the Hann-windowed spectrum above 0.2 Hz (below it: drift, not a wobble)."""
    x = np.asarray(values) - np.mean(values)
    spectrum = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    freqs = np.fft.rfftfreq(len(x), 1.0 / rate_hz)
    band = freqs > 0.2
    return float(freqs[band][np.argmax(spectrum[band])])
