"""A registration weighed against the wheel odometry by what each knows.

KISS-ICP's result carries no uncertainty, yet a scan of a corridor constrains the pose only across
it, and a sparse scan (Freiburg hospital's 1-degree laser) gives a noisy step that a good wheel
odometry beats. The scan's information (the point-to-line Hessian of its points, from their normals)
and the odometry's step noise are combined as two Gaussian measurements of the pose; a registration
that disagrees with the odometry beyond both noises (wheels that slip) is kept as it is.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from h4lo.geometry import compose, relative, wrap_angle

NEIGHBOURS = 6          # scan points (the map-sampled ones) around each point that give its normal
NORMAL_RADIUS = 0.5     # m: farther neighbours are not used for a normal
MIN_NEIGHBOURS = 3      # fewer neighbours within that radius: no normal, the point is left out
LINEARITY = 0.1         # a normal only where the neighbours' spread across is below this fraction of along
GATE = 16.27            # chi-square, 3 degrees of freedom, 99.9 %: beyond it the two disagree


def scan_information(points: np.ndarray, neighbours: np.ndarray, sigma: float) -> np.ndarray:
    """(3, 3) information of a registration of ``points`` (M, 2, sensor frame) on (x, y, yaw) in
    the sensor frame: the point-to-line Hessian, normals from ``neighbours`` (the denser samples of
    the same scan), each point of standard deviation ``sigma`` (m) along its normal."""
    if len(neighbours) < MIN_NEIGHBOURS or not len(points):
        return np.zeros((3, 3))
    k = min(NEIGHBOURS, len(neighbours))
    distance, index = cKDTree(neighbours).query(points, k=k, distance_upper_bound=NORMAL_RADIUS)
    found = np.isfinite(distance)
    near = neighbours[np.minimum(index, len(neighbours) - 1)]
    count = found.sum(axis=1)
    mean = (near * found[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    d = (near - mean[:, None, :]) * found[..., None]
    cov = np.einsum("nki,nkj->nij", d, d)
    values, vectors = np.linalg.eigh(cov)                       # ascending: normal first
    usable = (count >= MIN_NEIGHBOURS) & (values[:, 0] <= LINEARITY**2 * values[:, 1])
    n, p = vectors[usable, :, 0], points[usable]
    jacobian = np.column_stack([n, n[:, 1] * p[:, 0] - n[:, 0] * p[:, 1]])
    return jacobian.T @ jacobian / sigma**2


def odometry_information(sigma_xy: float, sigma_yaw: float) -> np.ndarray:
    """(3, 3) information of one odometry step of standard deviations ``sigma_xy`` (m, in x and y)
    and ``sigma_yaw`` (rad), uncorrelated (:func:`h4lo.slam.local.step_sigma`)."""
    return np.diag([1 / sigma_xy**2, 1 / sigma_xy**2, 1 / sigma_yaw**2])


def fuse(registered: np.ndarray, predicted: np.ndarray, scan_info: np.ndarray,
         odometry_info: np.ndarray) -> tuple[np.ndarray, bool]:
    """The pose (x, y, yaw) that best explains both the registration ``registered`` (information
    ``scan_info``, sensor frame) and the odometry's ``predicted`` pose (``odometry_info``; isotropic
    in x, y, so the frame does not matter); and whether the two agreed within their noise. When they
    do not (chi-square ``GATE``), the registration is returned unchanged."""
    e = relative(registered, predicted)                        # the odometry's pose seen from the registration's
    e[2] = wrap_angle(e[2])
    total = scan_info + odometry_info
    step = np.linalg.solve(total, odometry_info @ e)
    mismatch = float(e @ odometry_info @ (e - step))           # e' (S_odo + H^-1)^-1 e, without inverting H
    if mismatch > GATE:
        return registered, False
    return compose(registered, step), True
