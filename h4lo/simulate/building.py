"""Synthetic buildings: rooms along a corridor, walls with door gaps, furniture, stairs, a lift;
ray casting.

A floor is a row of rooms below a corridor and a row above it (the corridor spans the building).
Every room has a door to the corridor; neighbouring rooms sometimes share a door too. With two or
three floors a stairwell at the corridor's east end holds a straight stair run between each pair of
floors (stacked), and optionally a lift shaft at its west end serves every floor. Walls and
furniture are line segments ``(x0, y0, x1, y1)``; furniture stands against walls and is at most
``FURNITURE_DEPTH`` deep, so a walk that keeps ``CLEARANCE`` from every wall never touches it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from h4lo.geometry import wrap_angle

FLOOR_HEIGHT = 3.0  # m between floors
DOOR_WIDTH = 0.9  # m, room doors
STAIR_DOOR_WIDTH = 1.2  # m, corridor to stairwell
DOOR_MARGIN = 1.1  # m, least distance from a door centre to a room corner
CLEARANCE = 0.8  # m, least distance of the walk's waypoints from any wall
FURNITURE_DEPTH = 0.5  # m, deepest furniture block (away from its wall)
STAIRWELL_LENGTH = 6.0  # m (x)
STAIRWELL_WIDTH = 3.0  # m (y)
LIFT_SIZE = 1.8  # m, the lift cab's inside (square)
LIFT_DOOR_WIDTH = 1.0  # m
MAX_FLOORS = 3


@dataclass
class Stairs:
    """A straight stair run from ``bottom`` (on ``from_floor``) to ``top`` (on ``to_floor``)."""

    bottom: np.ndarray  # (2,) x, y of the first step's centre
    top: np.ndarray  # (2,) x, y of the last step's centre
    width: float
    from_floor: int
    to_floor: int


@dataclass
class Building:
    """Rooms, walls, doors and furniture per floor (floors share the footprint and the rooms)."""

    rooms: np.ndarray  # (R, 4) x0 y0 x1 y1, the same rectangles on every floor
    room_kind: list[str]  # "room", "corridor", "stairwell" or "lift" per room
    floor_heights: np.ndarray  # (F,) m
    walls: list[np.ndarray]  # per floor (K, 4) structural wall segments
    doors: list[np.ndarray]  # per floor (D, 4) door openings as segments across the gap
    door_rooms: list[np.ndarray]  # per floor (D, 2) int: the two rooms a door joins
    furniture: list[np.ndarray]  # per floor (F, 4) furniture outline segments
    stairs: list[Stairs] = field(default_factory=list)
    outline: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (P, 2) closed polygon

    @property
    def n_floors(self) -> int:
        return len(self.floor_heights)

    @property
    def lift(self) -> int | None:
        """Index of the lift shaft's room, None without a lift."""
        return self.room_kind.index("lift") if "lift" in self.room_kind else None

    def lift_door(self, floor: int) -> np.ndarray:
        """The lift's door opening on ``floor`` as a segment (1, 4); (0, 4) without a lift."""
        if self.lift is None:
            return np.zeros((0, 4))
        return self.doors[floor][np.any(self.door_rooms[floor] == self.lift, axis=1)]

    def segments(self, floor: int = 0) -> np.ndarray:
        """All segments a LiDAR sees on ``floor``: walls and furniture, (K, 4)."""
        return np.vstack([self.walls[floor], self.furniture[floor]])

    def floor_of(self, z: np.ndarray) -> np.ndarray:
        """Index of the floor whose height is nearest to each height ``z``."""
        z = np.atleast_1d(np.asarray(z, dtype=float))
        return np.argmin(np.abs(z[:, None] - self.floor_heights[None, :]), axis=1)

    def room_at(self, xy: np.ndarray) -> np.ndarray:
        """Index of the room containing each point (-1 outside every room), (N,)."""
        xy = np.atleast_2d(np.asarray(xy, dtype=float))
        r = self.rooms
        inside = (
            (xy[:, None, 0] >= r[None, :, 0]) & (xy[:, None, 0] <= r[None, :, 2])
            & (xy[:, None, 1] >= r[None, :, 1]) & (xy[:, None, 1] <= r[None, :, 3])
        )
        return np.where(inside.any(axis=1), np.argmax(inside, axis=1), -1)

    def bounds(self) -> tuple[float, float, float, float]:
        """Bounding box ``x0, y0, x1, y1`` of the building."""
        return (float(self.rooms[:, 0].min()), float(self.rooms[:, 1].min()),
                float(self.rooms[:, 2].max()), float(self.rooms[:, 3].max()))


def make_building(rng: np.random.Generator, floors: int = 1, lift: bool = False) -> Building:
    """A random building with ``floors`` (1 to 3) floors, drawn from ``rng``; with ``lift`` (and
    more than one floor) a lift shaft at the corridor's west end. The lift draws nothing from
    ``rng``, so a building with a lift is the same building as without one, plus the shaft."""
    n_side = int(rng.integers(2, 4))
    bottom_w = rng.uniform(3.5, 5.5, n_side)
    length = float(bottom_w.sum())
    top_w = 3.5 + (length - 3.5 * n_side) * rng.dirichlet(np.ones(n_side))
    depth_b, depth_t = rng.uniform(3.5, 5.0, 2)
    corridor = float(rng.uniform(2.0, 2.6))
    y_c0, y_c1 = depth_b, depth_b + corridor
    height = y_c1 + depth_t
    rooms, kinds = [], []
    for widths, y0, y1 in ((bottom_w, 0.0, y_c0), (top_w, y_c1, height)):
        edges = np.concatenate([[0.0], np.cumsum(widths)])
        edges[-1] = length
        for x0, x1 in zip(edges[:-1], edges[1:]):
            rooms.append((x0, y0, x1, y1))
            kinds.append("room")
    rooms.append((0.0, y_c0, length, y_c1))
    kinds.append("corridor")
    y_mid = (y_c0 + y_c1) / 2
    stairs: list[Stairs] = []
    if floors >= 2:
        rooms.append((length, y_mid - STAIRWELL_WIDTH / 2, length + STAIRWELL_LENGTH, y_mid + STAIRWELL_WIDTH / 2))
        kinds.append("stairwell")
        stairs = [Stairs(bottom=np.array([length + 1.0, y_mid + 0.6]), top=np.array([length + 4.4, y_mid + 0.6]),
                         width=1.0, from_floor=f, to_floor=f + 1) for f in range(floors - 1)]
    room_arr = np.array(rooms, dtype=float)
    corridor_index = kinds.index("corridor")
    walls, doors, door_rooms, furniture = [], [], [], []
    for floor in range(floors):
        d, pairs = _make_doors(rng, room_arr, kinds, corridor_index)
        segs = _walls_from_rooms(room_arr, d)
        if floors >= 2:  # railing along the stair run (longer upstairs, where it guards the void)
            start = length + (1.6 if floor == 0 else 1.0)
            segs = np.vstack([segs, [[start, y_mid + 0.05, length + 4.4, y_mid + 0.05]]])
        walls.append(segs)
        doors.append(d)
        door_rooms.append(pairs)
        furniture.append(_make_furniture(rng, room_arr, kinds, d))
    outline = [(0, 0), (length, 0)]
    if floors >= 2:
        x1 = length + STAIRWELL_LENGTH
        outline += [(length, y_mid - STAIRWELL_WIDTH / 2), (x1, y_mid - STAIRWELL_WIDTH / 2),
                    (x1, y_mid + STAIRWELL_WIDTH / 2), (length, y_mid + STAIRWELL_WIDTH / 2)]
    outline += [(length, height), (0, height)]
    building = Building(rooms=room_arr, room_kind=kinds, floor_heights=np.arange(floors) * FLOOR_HEIGHT,
                        walls=walls, doors=doors, door_rooms=door_rooms, furniture=furniture,
                        stairs=stairs, outline=np.array(outline, dtype=float))
    return _add_lift(building, y_mid) if lift and floors >= 2 else building


def _add_lift(b: Building, y_mid: float) -> Building:
    """The building with a lift shaft west of the corridor: a cab of ``LIFT_SIZE`` whose door (in
    the corridor's west wall) opens on every floor."""
    rooms = np.vstack([b.rooms, [[-LIFT_SIZE, y_mid - LIFT_SIZE / 2, 0.0, y_mid + LIFT_SIZE / 2]]])
    kinds = b.room_kind + ["lift"]
    lift, corridor = len(rooms) - 1, kinds.index("corridor")
    door = np.array([[0.0, y_mid - LIFT_DOOR_WIDTH / 2, 0.0, y_mid + LIFT_DOOR_WIDTH / 2]])
    doors = [np.vstack([d, door]) for d in b.doors]
    door_rooms = [np.vstack([p, [[lift, corridor]]]) for p in b.door_rooms]
    railing = [w[len(_walls_from_rooms(b.rooms, d)):] for w, d in zip(b.walls, b.doors)]
    walls = [np.vstack([_walls_from_rooms(rooms, d), r]) for d, r in zip(doors, railing)]
    x0, y0, _, y1 = rooms[lift]
    outline = np.vstack([b.outline, [[0.0, y1], [x0, y1], [x0, y0], [0.0, y0]]])  # after (0, height)
    return Building(rooms=rooms, room_kind=kinds, floor_heights=b.floor_heights, walls=walls, doors=doors,
                    door_rooms=door_rooms, furniture=b.furniture, stairs=b.stairs, outline=outline)


def _make_doors(rng: np.random.Generator, rooms: np.ndarray, kinds: list[str], corridor: int
                ) -> tuple[np.ndarray, np.ndarray]:
    """Door openings (D, 4) and the room pairs they join (D, 2) for one floor."""
    doors, pairs = [], []
    c = rooms[corridor]
    for i, (x0, y0, x1, y1) in enumerate(rooms):
        if kinds[i] == "room":  # to the corridor, through the wall the two share
            y = y1 if np.isclose(y1, c[1]) else y0
            xc = rng.uniform(x0 + DOOR_MARGIN, x1 - DOOR_MARGIN)
            doors.append((xc - DOOR_WIDTH / 2, y, xc + DOOR_WIDTH / 2, y))
            pairs.append((i, corridor))
        elif kinds[i] == "stairwell":
            yc = (c[1] + c[3]) / 2
            doors.append((x0, yc - STAIR_DOOR_WIDTH / 2, x0, yc + STAIR_DOOR_WIDTH / 2))
            pairs.append((i, corridor))
    for i in range(len(rooms)):  # neighbours in a row
        for j in range(i + 1, len(rooms)):
            if kinds[i] != "room" or kinds[j] != "room" or rooms[i][1] != rooms[j][1]:
                continue
            if np.isclose(rooms[i][2], rooms[j][0]) and rng.random() < 0.5:
                x = rooms[i][2]
                yc = rng.uniform(rooms[i][1] + DOOR_MARGIN, rooms[i][3] - DOOR_MARGIN)
                doors.append((x, yc - DOOR_WIDTH / 2, x, yc + DOOR_WIDTH / 2))
                pairs.append((i, j))
    return np.array(doors, dtype=float), np.array(pairs, dtype=int)


def _walls_from_rooms(rooms: np.ndarray, doors: np.ndarray) -> np.ndarray:
    """Wall segments: the union of the rooms' edges on each line, minus the door gaps."""
    lines: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for x0, y0, x1, y1 in rooms:
        for key, span in ((("h", y0), (x0, x1)), (("h", y1), (x0, x1)),
                          (("v", x0), (y0, y1)), (("v", x1), (y0, y1))):
            lines.setdefault((key[0], round(key[1], 9)), []).append(span)
    gaps: dict[tuple[str, float], list[tuple[float, float]]] = {}
    for x0, y0, x1, y1 in doors:
        if np.isclose(y0, y1):
            gaps.setdefault(("h", round(y0, 9)), []).append((min(x0, x1), max(x0, x1)))
        else:
            gaps.setdefault(("v", round(x0, 9)), []).append((min(y0, y1), max(y0, y1)))
    segs = []
    for (orient, c), spans in sorted(lines.items()):
        for a, b in _subtract(_union(spans), gaps.get((orient, c), [])):
            segs.append((a, c, b, c) if orient == "h" else (c, a, c, b))
    return np.array(segs, dtype=float)


def _union(spans: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out: list[list[float]] = []
    for a, b in sorted(spans):
        if out and a <= out[-1][1] + 1e-9:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def _subtract(spans: list[tuple[float, float]], gaps: list[tuple[float, float]]) -> list[tuple[float, float]]:
    out = []
    for a, b in spans:
        pieces = [(a, b)]
        for g0, g1 in gaps:
            pieces = [p for lo, hi in pieces for p in ((lo, min(hi, g0)), (max(lo, g1), hi)) if p[1] - p[0] > 1e-9]
        out.extend(pieces)
    return out


def _make_furniture(rng: np.random.Generator, rooms: np.ndarray, kinds: list[str], doors: np.ndarray) -> np.ndarray:
    """Blocks against the walls of ordinary rooms, clear of the doors, as (F, 4) segments."""
    segs: list[tuple[float, float, float, float]] = []
    for i, (x0, y0, x1, y1) in enumerate(rooms):
        if kinds[i] != "room":
            continue
        placed: list[tuple[float, float, float, float]] = []
        for _ in range(int(rng.integers(1, 4))):
            for _attempt in range(20):
                block = _furniture_block(rng, (x0, y0, x1, y1))
                if not _blocks_door(block, doors) and not any(_overlap(block, p) for p in placed):
                    placed.append(block)
                    break
        for bx0, by0, bx1, by1 in placed:
            corners = [(bx0, by0), (bx1, by0), (bx1, by1), (bx0, by1)]
            for (ax, ay), (cx, cy) in zip(corners, corners[1:] + corners[:1]):
                on_wall = (ax == cx and ax in (x0, x1)) or (ay == cy and ay in (y0, y1))
                if not on_wall:
                    segs.append((ax, ay, cx, cy))
    return np.array(segs, dtype=float).reshape(-1, 4)


def _furniture_block(rng: np.random.Generator, room: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = room
    side = int(rng.integers(4))  # 0 south, 1 east, 2 north, 3 west
    along = (x1 - x0) if side in (0, 2) else (y1 - y0)
    size = rng.uniform(0.8, min(2.0, along - 0.4))
    depth = rng.uniform(0.35, FURNITURE_DEPTH)
    start = rng.uniform(0.0, along - size)
    if side == 0:
        return (x0 + start, y0, x0 + start + size, y0 + depth)
    if side == 2:
        return (x0 + start, y1 - depth, x0 + start + size, y1)
    if side == 1:
        return (x1 - depth, y0 + start, x1, y0 + start + size)
    return (x0, y0 + start, x0 + depth, y0 + start + size)


def _blocks_door(block: tuple[float, float, float, float], doors: np.ndarray, margin: float = 0.8) -> bool:
    """Whether the block comes within ``margin`` of a door opening (its passage must stay free)."""
    bx0, by0, bx1, by1 = block
    lo = np.minimum(doors[:, :2], doors[:, 2:]) - margin
    hi = np.maximum(doors[:, :2], doors[:, 2:]) + margin
    return bool(np.any((bx0 < hi[:, 0]) & (bx1 > lo[:, 0]) & (by0 < hi[:, 1]) & (by1 > lo[:, 1])))


def _overlap(a: tuple[float, ...], b: tuple[float, ...]) -> bool:
    return a[0] < b[2] and a[2] > b[0] and a[1] < b[3] and a[3] > b[1]


def raycast(segments: np.ndarray, origins: np.ndarray, angles: np.ndarray, max_range: float = np.inf,
            block: int = 24, chunk: int = 1 << 20) -> tuple[np.ndarray, np.ndarray]:
    """Distance along each ray to the nearest segment, and the segment's index.

    ``origins`` (M, 2) and world ``angles`` (M,) define the rays; ``segments`` is (K, 4). Rays that
    hit nothing within ``max_range`` get ``inf`` and index -1. Consecutive rays are taken in blocks
    of ``block``; a block is tested only against the segments inside its angular sector (a LiDAR
    sweep's neighbouring rays share nearly one origin and direction, so that is a few segments),
    at most about ``chunk`` ray-segment pairs at a time. Any order of rays gives the same answer; sweep order is fastest.
    """
    origins = np.asarray(origins, dtype=float).reshape(-1, 2)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    m = len(origins)
    dist = np.full(m, np.inf)
    index = np.full(m, -1, dtype=np.int64)
    if m == 0 or len(segments) == 0:
        return dist, index
    segments = np.asarray(segments, dtype=float)
    n_blocks = -(-m // block)
    pad = n_blocks * block - m
    o = np.vstack([origins, np.repeat(origins[-1:], pad, axis=0)]).reshape(n_blocks, block, 2)
    a = np.concatenate([angles, np.repeat(angles[-1:], pad)]).reshape(n_blocks, block)
    step = max(16, chunk // (block * len(segments)))
    for lo in range(0, n_blocks, step):
        hi = min(n_blocks, lo + step)
        d, k = _cast_blocks(segments, o[lo:hi], a[lo:hi], max_range)
        dist[lo * block:hi * block] = d[: max(0, min(m, hi * block) - lo * block)]
        index[lo * block:hi * block] = k[: max(0, min(m, hi * block) - lo * block)]
    return dist, index


def _cast_blocks(segs: np.ndarray, o: np.ndarray, a: np.ndarray, max_range: float) -> tuple[np.ndarray, np.ndarray]:
    """Ray casting for (B, n) blocks of rays against candidate segments per block."""
    nb, n = a.shape
    centre_o = o.mean(axis=1)  # (B, 2)
    spread = np.max(np.linalg.norm(o - centre_o[:, None, :], axis=2), axis=1)
    centre_a = a[:, n // 2]
    half = np.max(np.abs(wrap_angle(a - centre_a[:, None])), axis=1)
    # candidate segments: within range and inside the block's angular sector (with a margin)
    p0, p1 = segs[None, :, :2] - centre_o[:, None, :], segs[None, :, 2:] - centre_o[:, None, :]
    e = p1 - p0
    u = np.clip(-np.sum(p0 * e, axis=2) / np.maximum(np.sum(e * e, axis=2), 1e-18), 0, 1)
    near = np.linalg.norm(p0 + u[..., None] * e, axis=2)  # (B, K) distance to the segment
    margin = np.arcsin(np.clip(spread[:, None] / np.maximum(near, 1e-9), 0, 1))
    h = half[:, None] + margin + 1e-6
    d0 = wrap_angle(np.arctan2(p0[..., 1], p0[..., 0]) - centre_a[:, None])
    d1 = wrap_angle(np.arctan2(p1[..., 1], p1[..., 0]) - centre_a[:, None])
    lo_d, hi_d = np.minimum(d0, d1), np.maximum(d0, d1)
    overlap = np.where(hi_d - lo_d <= np.pi, (lo_d <= h) & (hi_d >= -h), (hi_d <= h) | (lo_d >= -h))
    cand = (overlap | (h > 1.0)) & (near <= max_range + spread[:, None])
    count = cand.sum(axis=1)
    empty = count == 0
    cand[empty, 0] = True  # a stand-in candidate keeps every block non-empty (it is tested exactly)
    count[empty] = 1
    blk, seg_of = np.nonzero(cand)  # block-major, so each block's candidates are contiguous
    c_start = np.concatenate([[0], np.cumsum(count)[:-1]])
    # pairs in ray-major order within each block: ray j of block b meets candidates c_start[b]..
    pair_count = count * n
    p_start = np.concatenate([[0], np.cumsum(pair_count)[:-1]])
    total = int(pair_count.sum())
    pb = np.repeat(np.arange(nb), pair_count)
    j = np.arange(total) - p_start[pb]
    ray = pb * n + j // count[pb]
    seg = seg_of[c_start[pb] + j % count[pb]]
    ox, oy = o.reshape(-1, 2)[ray].T
    ang = a.reshape(-1)[ray]
    dx, dy = np.cos(ang), np.sin(ang)
    sx, sy = segs[seg, 0], segs[seg, 1]
    ex, ey = segs[seg, 2] - sx, segs[seg, 3] - sy
    qx, qy = sx - ox, sy - oy
    den = dx * ey - dy * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qx * ey - qy * ex) / den
        v = (qx * dy - qy * dx) / den
    t[~((t > 1e-9) & (v >= 0.0) & (v <= 1.0) & (t <= max_range))] = np.inf
    ray_start = p_start[np.arange(nb).repeat(n)] + np.tile(np.arange(n), nb) * count.repeat(n)
    best = np.minimum.reduceat(t, ray_start)
    k = np.full(nb * n, -1, dtype=np.int64)
    win = np.isfinite(t) & (t == best[ray])
    k[ray[win]] = seg[win]
    return best, k


def crossings(segments: np.ndarray, a: np.ndarray, b: np.ndarray, chunk: int = 1 << 21) -> np.ndarray:
    """How many of ``segments`` (K, 4) each line ``a[i] -> b[i]`` ((N, 2) each) crosses, (N,)."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    n = len(a)
    out = np.zeros(n, dtype=np.int64)
    if n == 0 or len(segments) == 0:
        return out
    p, q = segments[None, :, :2], segments[None, :, 2:]
    step = max(1, chunk // len(segments))
    for lo in range(0, n, step):
        hi = min(n, lo + step)
        s, e = a[lo:hi, None, :], b[lo:hi, None, :]
        d1 = _orient(s, e, p)
        d2 = _orient(s, e, q)
        d3 = _orient(p, q, s)
        d4 = _orient(p, q, e)
        out[lo:hi] = np.sum((d1 * d2 < 0) & (d3 * d4 < 0), axis=1)
    return out


def _orient(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    return (b[..., 0] - a[..., 0]) * (c[..., 1] - a[..., 1]) - (b[..., 1] - a[..., 1]) * (c[..., 0] - a[..., 0])
