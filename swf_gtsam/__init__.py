"""swf_gtsam: an observability-constrained sliding-window filter for planar SLAM on GTSAM."""

from swf_gtsam.errors import SwfError

__all__ = ["SwfError"]
__version__ = "0.1.0"
