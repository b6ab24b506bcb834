"""The built-in 2D LiDAR SLAM: probability grids, scan matching, submaps, loop closure, pose graph.

The names below are this package's public API: other packages (the kiss-icp plugin closes loops
and builds maps with them) import them from ``h4lo.slam``; everything else in its modules may
change without notice.
"""

from h4lo.slam.backend import BackendParams, BackendResult, close_loops_and_optimise
from h4lo.slam.climbs import floors_by_scans
from h4lo.slam.local import step_sigma
from h4lo.slam.mapping import ProbabilityMap, build_map, floor_map_files
from h4lo.slam.plugin import sensor_mount
from h4lo.slam.submaps import SubmapParams

__all__ = ["BackendParams", "BackendResult", "ProbabilityMap", "SubmapParams", "build_map",
           "close_loops_and_optimise", "floor_map_files", "floors_by_scans", "sensor_mount",
           "step_sigma"]
