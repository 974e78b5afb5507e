"""splam_filter: keep monocular SLAM alive while a ground robot navigates.

The core (:mod:`splam_filter.core`) imports numpy only; simulation, SLAM
backends and planners live in their own subpackages.
"""

__version__ = "0.1.0"
