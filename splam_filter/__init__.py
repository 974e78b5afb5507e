"""splam_filter: keep monocular SLAM alive while a ground robot navigates.

The core (:mod:`splam_filter.core`) imports numpy only; simulation, SLAM
backends and planners live in their own subpackages.
"""

__version__ = "0.1.0"

from splam_filter.core import (  # noqa: E402  (the product's surface, numpy-only)
    FilterConfig,
    N3DScorer,
    QTable,
    QTableScorer,
    SlamSafetyFilter,
    slam_safety_filter,
)

__all__ = ["FilterConfig", "N3DScorer", "QTable", "QTableScorer", "SlamSafetyFilter", "slam_safety_filter", "__version__"]
