"""The CRSF channel range, shared by the firmware, the RC link, profiles and every control surface.

ELRS receivers report 16 channels in microseconds, 988 to 2012 around a 1500 centre. These are
facts of the radio protocol, not of a profile, so they live here once.
"""

from __future__ import annotations

__all__ = ["RC_CENTRE_US", "RC_CHANNELS", "RC_HALF_SPAN_US", "RC_MAX_US", "RC_MIN_US"]

RC_CHANNELS = 16
RC_MIN_US = 988
RC_MAX_US = 2012
RC_CENTRE_US = 1500
RC_HALF_SPAN_US = (RC_MAX_US - RC_MIN_US) // 2
