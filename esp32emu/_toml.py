"""``tomllib`` on every supported Python: the standard library's from 3.11, ``tomli`` on 3.10.

ROS 2 Humble and JetPack 6 ship Python 3.10, where the pytest plugin and the profiles must
load too; ``tomli`` is the same parser (``tomllib`` was taken from it) and is a dependency
only there (``tomli; python_version<'3.11'``).
"""

from __future__ import annotations

import sys

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised by the 3.10 run of .ci/run
    import tomli as tomllib

__all__ = ["tomllib"]
