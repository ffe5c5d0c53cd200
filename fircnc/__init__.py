"""fircnc: FIR corner smoothing of 5-axis linear tool-paths (see README).

The library entry point is :func:`fircnc.interpolate`; heavy writers are imported lazily.
"""

from __future__ import annotations

__version__ = "0.1.0"

from fircnc.errors import FircncError  # noqa: E402
from fircnc.pipeline import interpolate  # noqa: E402

__all__ = ["FircncError", "interpolate", "__version__"]
