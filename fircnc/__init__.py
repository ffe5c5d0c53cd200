"""fircnc: FIR corner smoothing of 5-axis linear tool-paths (see README).

The library entry points are :func:`fircnc.interpolate` (in memory) and :func:`fircnc.stream`
(blocks of samples, memory bounded by the planning window); heavy writers are imported lazily.
"""

from __future__ import annotations

__version__ = "0.1.0"

from fircnc.errors import FircncError  # noqa: E402
from fircnc.pipeline import interpolate, stream  # noqa: E402

__all__ = ["FircncError", "interpolate", "stream", "__version__"]
