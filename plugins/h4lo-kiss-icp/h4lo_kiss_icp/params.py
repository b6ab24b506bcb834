"""Parameters of the kiss-icp poses plugin, chosen for indoor 2D LiDAR ranges."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from h4lo.floors import FloorParams
from h4lo.params import group, param
from h4lo.slam import BackendParams, SubmapParams


@dataclass
class KissBackendParams(BackendParams):
    """The shared back end with kiss-icp's defaults where they differ from grid's."""

    loop_every: int = param(5, "search loop closures for every n-th scan", ge=1)
    loop_min_score: float = param(0.65, "minimum match score of a loop (above grid's 0.6 against false "
                                        "loops of the wider window)", gt=0, lt=1)
    loop_linear_window: float = param(8.0, "half-size of the loop search window (m; KISS-ICP drifts more "
                                           "than grid between revisits: twice grid's 4 m)", gt=0)
    loop_angular_window_deg: float = param(60.0, "half-size of the angular loop search window (deg; twice "
                                                 "grid's: KISS-ICP's yaw drifts more)", gt=0)
    loop_max_distance: float = param(8.0, "only submaps built along a path this close to the scan's estimate "
                                          "are searched (m; grid's is 3)", gt=0)
    prune_after: float = param(20.0, "drop a loop only once the path has grown this much past it (m; KISS-ICP's "
                                     "motion can break by 40 deg where wheel odometry stalls, and the loops that "
                                     "repair it need time to outnumber it; the final optimisation judges all)", ge=0)
    drift_through_loops: bool = param(True, "a loop's allowed correction grows with the path since its submap, "
                                            "or since a kept loop that already ties it (ACES: 0.32 -> 0.05 m)")
    window_from_drift: bool = param(True, "search loops only as far as that drift allows (within the window)")
    correction_distance: float = param(1.0, "a loop that moves its scan this far is optimised at once (m) ...", ge=0)
    correction_angle_deg: float = param(5.0, "... or one that turns it this much (deg; grid: 0.3 m, 3 deg)", ge=0)


@dataclass
class Params:
    """Every field has a default; a bad value raises ValueError("expected ...").

    KISS-ICP's own defaults are tuned for 100 m car LiDARs (voxel = max_range / 100, a 2 m initial
    threshold, rotation turned into metres with max_range); these are for rooms and corridors.
    """

    scans: str = param("lidar", "scans stream to run on")
    max_range: float = param(20.0, "m: farther returns dropped; local-map radius; lever arm of the")
                                        # adaptive threshold (rotation error x max_range = metres)
    min_range: float = param(0.1, "m: nearer returns dropped (helmet, hands)")
    voxel_size: float = param(0.1, "m: map voxel; scans are sampled at 0.5x for the map")
    max_points_per_voxel: int = param(5, "map points kept per voxel")
    source_voxel: float = param(0.1, "m: sampling of the scan points ICP aligns; 0 = 1.5 x voxel_size")
                                        # (KISS-ICP's choice, made for 100k-point 3D clouds)
    second_guess_deg: float = param(3.0, "deg: a result this far (or 0.1 m) from the constant-velocity")
                                        # guess is registered from that guess too, the better fit kept
                                        # (only with a prior: odometry, IMU yaw); 0 = off
    initial_threshold: float = param(0.5, "m: ICP correspondence scale before any motion is seen")
    min_motion: float = param(0.02, "m: smaller model deviations do not update the threshold")
    fixed_threshold: float = param(0.0, "m: > 0 replaces the adaptive threshold by this value")
    max_iterations: int = param(500, "ICP iterations per scan at most")
    convergence: float = param(5e-4, "ICP stops when the update is smaller than this")
    deskew: bool = param(True, "undo the motion during each revolution")
    recompensate: bool = param(True, "a scan measured before its stamp is deskewed again by its matched motion")
                                        # and registered again (2 Hz Sweep on a turning robot)
    scan_duration: float = param(0.0, "s: time one scan takes when point_dt is absent; 0 = the")
                                        # interval to the next scan for full-turn scans (a spinning
                                        # LiDAR), no deskew for partial scans (a 180-degree SICK)
    imu_yaw: bool = param(True, "use the imu stream's orientation yaw as the initial guess")
    imu: str = param("imu", "table with qw qx qy qz (BNO055 fused orientation)")
    use_odometry: bool = param(True, "use the odometry trajectory's motion as the initial guess")
    odometry: str = param("odometry", "trajectory stream of a wheel odometry (imported datasets)")
    fuse_odometry: bool = param(True, "weigh each registration against the odometry's step by the scan's "
                                      "information (a corridor constrains only across it)")
    registration_sigma: float = param(0.02, "m: noise of one scan point along its normal in that weighing")
    prior_sigma_xy: float = param(0.03, "m: noise of the odometry's step ...")
    prior_sigma_step: float = param(0.1, "... plus this fraction of the step length")
    prior_sigma_yaw_deg: float = param(1.0, "deg: noise of the odometry's turn ...")
    prior_sigma_turn: float = param(0.1, "... plus this fraction of the turn")
    command_sigma_step: float = param(0.2, "commanded odometry: the step's noise as a fraction of the step")
    command_sigma_turn: float = param(0.3, "commanded odometry: the turn's noise as a fraction of the turn")
    threads: int = param(1, "kiss-icp worker threads (0 = all cores)")
    submaps: SubmapParams = group(SubmapParams, "how loop-closure submaps are cut")
    backend: KissBackendParams = group(KissBackendParams, "loop closure and pose graph (h4lo's back end)")
    floors: FloorParams = group(FloorParams, "floor changes from the IMU (one map per floor)")

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.type in ("float", float) and not (isinstance(value, (int, float)) and math.isfinite(value)):
                raise ValueError(f"expected {f.name} to be a finite number, got {value!r}")
        positive = ("max_range", "voxel_size", "initial_threshold", "convergence", "registration_sigma",
                    "prior_sigma_xy", "prior_sigma_yaw_deg")
        for name in positive:
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"expected {name} > 0, got {getattr(self, name)!r}")
        for name in ("min_range", "min_motion", "fixed_threshold", "scan_duration", "source_voxel",
                     "second_guess_deg", "prior_sigma_step", "prior_sigma_turn", "command_sigma_step",
                     "command_sigma_turn"):
            if not float(getattr(self, name)) >= 0:
                raise ValueError(f"expected {name} >= 0, got {getattr(self, name)!r}")
        if self.min_range >= self.max_range:
            raise ValueError(f"expected min_range < max_range, got {self.min_range} >= {self.max_range}")
        for name in ("max_points_per_voxel", "max_iterations"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"expected {name} >= 1, got {getattr(self, name)!r}")
        if int(self.threads) < 0:
            raise ValueError(f"expected threads >= 0, got {self.threads!r}")
        if not self.scans or not self.imu or not self.odometry:
            raise ValueError("expected non-empty stream names for scans, imu and odometry")
