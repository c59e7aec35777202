"""swf_gtsam: an observability-constrained sliding-window filter for planar SLAM on GTSAM."""

from swf_gtsam.errors import SwfError
from swf_gtsam.window import Linearization, OldLandmarkRule, SlidingWindowSmoother, UpdateResult

__all__ = ["SwfError", "SlidingWindowSmoother", "UpdateResult", "Linearization", "OldLandmarkRule"]
__version__ = "0.1.0"
