"""Occupancy maps in the ROS map_server convention (``map.yaml`` + an 8-bit binary PGM): written by
``map_files``, read and validated by ``read_map`` (every problem raises ``H4loError`` naming the
file and the line or byte)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from h4lo.errors import H4loError

OCCUPIED, FREE, UNKNOWN = 0, 254, 205  # pixel values
OCCUPIED_THRESH = 0.65  # probabilities above are drawn occupied ...
FREE_THRESH = 0.196     # ... below free


@dataclass
class OccupancyMap:
    """An occupancy grid in the ROS map_server convention (row 0 is the top, max y)."""

    image: np.ndarray  # (H, W) uint8; 0 occupied, 254 free, 205 unknown
    resolution: float  # m per cell
    origin: tuple[float, float]  # world position of the lower-left corner (m)

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """``(xmin, xmax, ymin, ymax)`` for matplotlib's ``imshow``."""
        h, w = self.image.shape
        x0, y0 = self.origin
        return (x0, x0 + w * self.resolution, y0, y0 + h * self.resolution)


    @classmethod
    def from_probabilities(cls, probability: np.ndarray, known: np.ndarray, resolution: float,
                           origin: np.ndarray) -> "OccupancyMap":
        """The map of occupancy probabilities (rows = +y) with their observed mask."""
        img = np.full(probability.shape, UNKNOWN, np.uint8)
        img[known & (probability > OCCUPIED_THRESH)] = OCCUPIED
        img[known & (probability < FREE_THRESH)] = FREE
        return cls(img[::-1].copy(), float(resolution), (float(origin[0]), float(origin[1])))


def map_files(occupancy: OccupancyMap, stem: str = "map") -> dict[str, bytes | str]:
    """``<stem>.pgm`` (P5) and ``<stem>.yaml`` as map_server reads them (what ``read_map`` reads)."""
    h, w = occupancy.image.shape
    pgm = f"P5\n# h4lo occupancy map\n{w} {h}\n255\n".encode() + occupancy.image.astype(np.uint8).tobytes()
    ox, oy = occupancy.origin
    yaml = (
        f"image: {stem}.pgm\n"
        f"resolution: {occupancy.resolution:g}\n"
        f"origin: [{ox:.6f}, {oy:.6f}, 0.0]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
    )
    return {f"{stem}.pgm": pgm, f"{stem}.yaml": yaml}


def in_frame(occ: OccupancyMap, pose: np.ndarray) -> OccupancyMap:
    """The map in another frame, ``pose = (x, y, yaw)`` placing its frame in that one: resampled
    (nearest cell, same resolution) onto the axis-aligned grid covering the placed map; cells
    outside it are unknown."""
    x, y, yaw = (float(v) for v in pose)
    if yaw == 0.0:
        return OccupancyMap(occ.image, occ.resolution, (occ.origin[0] + x, occ.origin[1] + y))
    from scipy.ndimage import affine_transform

    h, w = occ.image.shape
    res = occ.resolution
    c, s = np.cos(yaw), np.sin(yaw)
    x0, x1, y0, y1 = occ.extent
    corners = np.array([[x0, y0], [x1, y0], [x0, y1], [x1, y1]]) @ np.array([[c, s], [-s, c]]) + [x, y]
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    w2, h2 = (int(np.ceil((b - a) / res)) for a, b in zip(lo, hi))
    # output cell (row r', col c') has its centre at X = lo_x + (c' + .5) res, Y = lo_y + (h2 - r' - .5) res;
    # back in the map's frame, p = R^T (X - t), at input row h - .5 - (p_y - y0) / res, col (p_x - x0) / res - .5
    centre = np.array([lo[0] + 0.5 * res - x, lo[1] + (h2 - 0.5) * res - y])
    p = np.array([c * centre[0] + s * centre[1], -s * centre[0] + c * centre[1]])
    offset = np.array([h - 0.5 - (p[1] - occ.origin[1]) / res, (p[0] - occ.origin[0]) / res - 0.5])
    image = affine_transform(occ.image, np.array([[c, s], [-s, c]]), offset=offset, output_shape=(h2, w2),
                             order=0, mode="constant", cval=UNKNOWN)
    return OccupancyMap(image, res, (float(lo[0]), float(lo[1])))


def read_map(yaml_path: Path) -> OccupancyMap:
    """Read a ``map.yaml`` and the PGM image it names."""
    yaml_path = Path(yaml_path)
    meta = _read_map_yaml(yaml_path)
    image = read_pgm(yaml_path.parent / meta["image"])
    if meta.get("negate") == "1":
        image = 255 - image
    return OccupancyMap(image, meta["resolution"], meta["origin"])


def _read_map_yaml(path: Path) -> dict:
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise H4loError(f"{path}: cannot read map metadata ({exc})") from None
    meta: dict = {}
    for number, line in enumerate(text.splitlines(), start=1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        key, sep, value = line.partition(":")
        if not sep:
            raise H4loError(f"{path}:{number}: expected 'key: value', got {line[:40]!r}")
        meta[key.strip()] = (value.strip(), number)
    for key in ("image", "resolution", "origin"):
        if key not in meta:
            raise H4loError(f"{path}: missing key {key!r} (ROS map_server format)")
    out = {"image": meta["image"][0].strip("'\""), "negate": meta.get("negate", ("0", 0))[0]}
    value, number = meta["resolution"]
    try:
        out["resolution"] = float(value)
    except ValueError:
        raise H4loError(f"{path}:{number}: resolution expected a number, got {value!r}") from None
    if not out["resolution"] > 0:
        raise H4loError(f"{path}:{number}: resolution expected > 0, got {value}")
    value, number = meta["origin"]
    try:
        parts = [float(p) for p in value.strip("[]").split(",")]
    except ValueError:
        parts = []
    if len(parts) != 3:
        raise H4loError(f"{path}:{number}: origin expected [x, y, yaw], got {value!r}")
    out["origin"] = (parts[0], parts[1])
    return out


def read_pgm(path: Path) -> np.ndarray:
    """Read an 8-bit binary PGM (P5) image as a (H, W) uint8 array."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise H4loError(f"{path}: cannot read map image ({exc.strerror})") from None
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:
        while pos < len(data) and data[pos : pos + 1].isspace():
            pos += 1
        if data[pos : pos + 1] == b"#":
            pos = data.find(b"\n", pos) + 1 or len(data)
            continue
        start = pos
        while pos < len(data) and not data[pos : pos + 1].isspace():
            pos += 1
        if start == pos:
            raise H4loError(f"{path}: byte {pos}: PGM header ends early")
        tokens.append(data[start:pos])
    if tokens[0] != b"P5":
        raise H4loError(f"{path}: byte 0: expected a binary PGM ('P5'), got {tokens[0][:8]!r}")
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise H4loError(f"{path}: PGM header expected width height maxval") from None
    if not (0 < maxval < 256) or width <= 0 or height <= 0:
        raise H4loError(f"{path}: expected an 8-bit PGM, got {width}x{height} maxval {maxval}")
    pos += 1  # the single whitespace after maxval
    body = data[pos:]
    if len(body) < width * height:
        raise H4loError(
            f"{path}: byte {len(data)}: expected {width * height} pixels, got {len(body)}"
        )
    return np.frombuffer(body, dtype=np.uint8, count=width * height).reshape(height, width)
