"""A surveyor's walk through a synthetic building, with its ground truth at 100 Hz.

The route visits every room through its doors (tours in a greedy nearest-room order, repeated
until the time is filled, so places are revisited and loops close), walks inner loops in some
rooms, stands still, sits down on the chair of each floor and, with more floors, takes the stairs
(or the lift) to the next floor between tours, up to the top floor and back down. Waypoints keep ``CLEARANCE`` from every wall and cross walls only through door
centres, perpendicular to the wall; the path is smoothed by a Gaussian (a convex combination of
nearby points, so it stays clear too) and timed with a speed limit from the curvature and bounded
acceleration.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d

from h4lo.geometry import wrap_angle
from h4lo.simulate.building import CLEARANCE, Building

RATE_HZ = 100.0  # ground truth and IMU rate
WALK_SPEED = 1.2  # m/s, mean walking speed (each leg varies by +-8 %)
STAIR_SPEED = 0.45  # m/s horizontal on the stairs
LATERAL_ACC = 1.0  # m/s^2, speed limit in turns: v <= sqrt(LATERAL_ACC / curvature)
ACCELERATION = 0.8  # m/s^2, speeding up and slowing down
PATH_SMOOTHING = 0.35  # m, Gaussian sigma along the path
STEP_LENGTH = 0.65  # m on the flat; 0.28 m (one tread) on the stairs
STAIR_TREAD = 0.28  # m, one step of the stairs (its riser: the floor height over the steps of the run)
STAIR_RISE_SHAPE = 0.6  # per step the body rises 1 -+ this x cos(phase) times the mean rate (a smoothed staircase)
STAIR_PITCH = (0.15, 0.30)  # rad, head pitched down looking at the steps going up / going down
LIFT_ACCELERATION = (0.5, 1.0)  # m/s^2, range of a lift's acceleration (one value per building)
LIFT_SPEED = (0.8, 1.5)  # m/s, range of its top speed
LIFT_DOORS = (2.0, 1.5)  # s standing in the cab before it moves (turning, doors closing) / after it stops
HELMET_HEIGHT = 1.80  # m above the floor standing; SIT_DROP lower when seated
SIT_DROP = 0.45  # m
BOB_AMPLITUDE = 0.02  # m vertical head bob per step
SWAY_AMPLITUDE = 0.015  # m lateral sway per stride
HEAD_YAW_STD = 0.12  # rad, head turns while walking
LOOK_AROUND = 0.6  # rad, head turns while standing
STAND_SECONDS = (2.0, 5.0)
SIT_SECONDS = (6.0, 10.0)
DENSE_STEP = 0.05  # m between path samples before timing


@dataclass
class WalkTruth:
    """The walk at 100 Hz: helmet pose, body heading, heights, gait, and the actions."""

    t: np.ndarray  # (N,) s
    xy: np.ndarray  # (N, 2) helmet position, m
    yaw: np.ndarray  # (N,) helmet yaw, rad, unwrapped (body heading + head turn)
    body_yaw: np.ndarray  # (N,) walking direction of the torso, rad, unwrapped
    z: np.ndarray  # (N,) floor height under the surveyor (continuous on the stairs), m
    height: np.ndarray  # (N,) helmet height above z (sitting, head bob), m
    pitch: np.ndarray  # (N,) rad
    roll: np.ndarray  # (N,) rad
    speed: np.ndarray  # (N,) horizontal speed, m/s
    gait: np.ndarray  # (N,) 0 standing ... 1 walking at full stride
    step_phase: np.ndarray  # (N,) rad, 2 pi per step
    sitting: np.ndarray  # (N,) 0 standing ... 1 seated
    actions: dict[str, np.ndarray]  # t type x y floor duration
    lift_closed: np.ndarray | None = None  # (N,) bool: in the lift with its doors closed (None: never)


class _Route:
    """Waypoints ``(x, y, z)`` with stops (kind, seconds) at some of them, stair runs and lift rides."""

    def __init__(self, building: Building):
        self.b = building
        self.points: list[tuple[float, float, float]] = []
        self.stops: dict[int, tuple[str, float]] = {}
        self.stairs: list[tuple[int, int, str]] = []  # (first point, last point, kind)
        self.rides: dict[int, float] = {}  # lift stop (point) -> the height the cab takes it to
        self.lift_motion = (1.0, 1.0)  # the lift's acceleration (m/s^2) and top speed (m/s)
        self.length = 0.0
        self.pause_time = 0.0

    def add(self, x: float, y: float, floor: int) -> None:
        z = float(self.b.floor_heights[floor])
        if self.points:
            px, py, pz = self.points[-1]
            d = np.hypot(x - px, y - py)
            if d < 1e-6 and pz == z:
                return
            self.length += d
        self.points.append((float(x), float(y), z))

    def stop(self, kind: str, seconds: float) -> None:
        self.stops[len(self.points) - 1] = (kind, float(seconds))
        self.pause_time += seconds

    def estimate_seconds(self) -> float:
        """A rough duration: slower than cruising, plus the stops and ~0.2 s lost per waypoint."""
        return self.length / (0.9 * WALK_SPEED) + self.pause_time + 0.2 * len(self.points)


def _door_graph(b: Building, floor: int) -> dict[int, list[tuple[int, int]]]:
    graph: dict[int, list[tuple[int, int]]] = {i: [] for i in range(len(b.rooms))}
    for d, (i, j) in enumerate(b.door_rooms[floor]):
        graph[int(i)].append((int(j), d))
        graph[int(j)].append((int(i), d))
    return graph


def _bfs(graph: dict[int, list[tuple[int, int]]], start: int) -> dict[int, tuple[int, int] | None]:
    """Predecessor (room, door) of each reachable room on a fewest-doors path from ``start``."""
    prev: dict[int, tuple[int, int] | None] = {start: None}
    queue = [start]
    while queue:
        nxt = []
        for room in queue:
            for other, door in graph[room]:
                if other not in prev:
                    prev[other] = (room, door)
                    nxt.append(other)
        queue = nxt
    return prev


class _Planner:
    def __init__(self, building: Building, rng: np.random.Generator):
        self.b = building
        self.rng = rng
        self.route = _Route(building)
        self.graphs = [_door_graph(building, f) for f in range(building.n_floors)]
        self.floor = 0
        self.up = True  # the direction of the next change of floor
        ordinary = [i for i, k in enumerate(building.room_kind) if k == "room"]
        self.room = int(rng.choice(ordinary))
        self.chairs = [int(rng.choice(ordinary)) for _ in range(building.n_floors)]
        self.tours = 0  # tours finished on each floor so far (the first tour is brisk)

    def centre(self, room: int) -> np.ndarray:
        x0, y0, x1, y1 = self.b.rooms[room]
        return np.array([(x0 + x1) / 2, (y0 + y1) / 2])

    def cross(self, door: int, into: int) -> None:
        x0, y0, x1, y1 = self.b.doors[self.floor][door]
        c = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
        normal = np.array([0.0, 1.0]) if np.isclose(y0, y1) else np.array([1.0, 0.0])
        if np.dot(self.centre(into) - c, normal) < 0:
            normal = -normal
        for p in (c - CLEARANCE * normal, c, c + CLEARANCE * normal):
            self.route.add(p[0], p[1], self.floor)

    def go(self, target: int) -> None:
        prev = _bfs(self.graphs[self.floor], self.room)
        hops = []
        room = target
        while prev[room] is not None:
            before, door = prev[room]  # type: ignore[misc]
            hops.append((door, room))
            room = before
        for door, room in reversed(hops):
            self.cross(door, room)
        self.room = target

    def visit(self, room: int) -> None:
        self.go(room)
        kind = self.b.room_kind[room]
        x0, y0, x1, y1 = self.b.rooms[room]
        if kind == "corridor" and self.tours >= self.b.n_floors:
            y = (y0 + y1) / 2
            ends = [x0 + 1.0, x1 - 1.0]
            here = self.route.points[-1][0] if self.route.points else x0
            if abs(here - ends[1]) < abs(here - ends[0]):
                ends.reverse()
            for x in ends:
                self.route.add(x, y, self.floor)
            return
        if kind == "corridor":
            return
        c = self.centre(room)
        self.route.add(c[0], c[1], self.floor)
        if self.tours >= self.b.n_floors and self.rng.random() < 0.5:  # an inner loop along the walls
            inset = CLEARANCE + 0.2
            corners = np.array([[x0 + inset, y0 + inset], [x1 - inset, y0 + inset],
                                [x1 - inset, y1 - inset], [x0 + inset, y1 - inset]])
            first = int(self.rng.integers(4))
            order = [(first + k) % 4 for k in range(5)]
            if self.rng.random() < 0.5:
                order = [(first - k) % 4 for k in range(5)]
            for k in order:
                self.route.add(corners[k, 0], corners[k, 1], self.floor)
            self.route.add(c[0], c[1], self.floor)
        if room == self.chairs[self.floor]:
            self.route.stop("sit", self.rng.uniform(*SIT_SECONDS))
        elif self.rng.random() < 0.3:
            self.route.stop("stand", self.rng.uniform(*STAND_SECONDS))

    def tour(self) -> None:
        """Visit every room of the current floor, nearest (fewest doors) first."""
        left = [i for i, k in enumerate(self.b.room_kind) if k not in ("stairwell", "lift")]
        while left:
            prev = _bfs(self.graphs[self.floor], self.room)
            hops = {r: self._hops(prev, r) for r in left}
            best = min(hops.values())
            choices = [r for r in left if hops[r] == best]
            room = int(self.rng.choice(choices))
            self.visit(room)
            left.remove(room)
        self.tours += 1

    @staticmethod
    def _hops(prev: dict[int, tuple[int, int] | None], room: int) -> int:
        n = 0
        while prev[room] is not None:
            room = prev[room][0]  # type: ignore[index]
            n += 1
        return n

    def next_floor(self) -> int:
        """The floor after this one: up to the top floor, then down to the ground, and so on."""
        if self.floor == self.b.n_floors - 1:
            self.up = False
        elif self.floor == 0:
            self.up = True
        return self.floor + (1 if self.up else -1)

    def change_floor(self) -> None:
        """To the next floor: by the lift (when the building has one, half of the time; it may
        skip a floor) or by the stairs."""
        target = self.next_floor()
        if self.b.lift is not None and self.rng.random() < 0.5:
            if self.b.n_floors > 2 and self.rng.random() < 0.5:  # ride on to the far end
                target = 0 if target < self.floor else self.b.n_floors - 1
            self.take_lift(target)
        else:
            self.take_stairs(target)

    def take_stairs(self, target: int) -> None:
        """Walk to the stairwell and up or down the run to the floor ``target`` (one floor away)."""
        stairs = self.b.stairs[min(self.floor, target)]
        well = self.b.room_kind.index("stairwell")
        self.go(well)
        x0, y0 = self.b.rooms[well][:2]
        y_mid = (self.b.rooms[well][1] + self.b.rooms[well][3]) / 2
        entry = (x0 + CLEARANCE, y_mid)
        landing = [(stairs.top[0] + 0.7, stairs.top[1]), (stairs.top[0] + 0.7, y_mid - 0.7), (x0 + CLEARANCE, y_mid - 0.7)]
        low, high = stairs.from_floor, stairs.to_floor
        r = self.route
        if target > self.floor:
            r.add(entry[0], entry[1] + 0.6, low)
            r.add(*stairs.bottom, low)
            first = len(r.points) - 1
            r.add(*stairs.top, high)
            r.stairs.append((first, len(r.points) - 1, "stairs_up"))
            for p in landing:
                r.add(*p, high)
            r.add(*entry, high)
        else:
            for p in reversed(landing):
                r.add(*p, high)
            r.add(*stairs.top, high)
            first = len(r.points) - 1
            r.add(*stairs.bottom, low)
            r.stairs.append((first, len(r.points) - 1, "stairs_down"))
            r.add(entry[0], entry[1] + 0.6, low)
            r.add(*entry, low)
        self.floor = target
        self.room = well

    def take_lift(self, target: int) -> None:
        """Walk into the lift, ride it to the floor ``target`` (standing still) and stay in the cab
        (the next tour walks out)."""
        lift = self.b.lift
        self.go(lift)
        c = self.centre(lift)
        self.route.add(c[0], c[1], self.floor)
        heights = self.b.floor_heights
        if not self.route.rides:  # the building's lift, drawn at its first ride
            self.route.lift_motion = (float(self.rng.uniform(*LIFT_ACCELERATION)), float(self.rng.uniform(*LIFT_SPEED)))
        ride = (abs(heights[target] - heights[self.floor]), *self.route.lift_motion)
        self.route.stop("lift", sum(LIFT_DOORS) + ride_seconds(*ride))
        self.route.rides[len(self.route.points) - 1] = float(heights[target])
        self.floor = target
        self.room = lift


def ride_seconds(dz: float, acceleration: float, speed: float) -> float:
    """Duration (s) of a lift ride over ``dz`` m with a trapezoidal speed profile."""
    ramp = speed / acceleration
    if dz <= acceleration * ramp**2:  # never reaches top speed
        return 2 * np.sqrt(dz / acceleration)
    return 2 * ramp + (dz - acceleration * ramp**2) / speed


def ride_profile(tau: np.ndarray, dz: float, acceleration: float, speed: float) -> np.ndarray:
    """Fraction (0..1) of a ride over ``dz`` m done ``tau`` s after it starts (trapezoidal speed,
    its corners rounded over 0.25 s as a lift's jerk limit does)."""
    total = ride_seconds(dz, acceleration, speed)
    fine = np.linspace(-1.0, total + 1.0, int((total + 2.0) * 400) + 1)
    v = np.clip(np.minimum(acceleration * fine, acceleration * (total - fine)), 0.0, speed)
    v = gaussian_filter1d(v, 0.25 * 400, mode="nearest")
    z = np.concatenate([[0.0], np.cumsum((v[1:] + v[:-1]) / 2 * np.diff(fine))])
    return np.interp(tau, fine, z / z[-1])


def plan_route(building: Building, rng: np.random.Generator, seconds: float) -> _Route:
    """Waypoints and stops for a walk of at least ``seconds`` (estimated)."""
    p = _Planner(building, rng)
    c = p.centre(p.room)
    p.route.add(c[0], c[1], 0)
    p.route.stop("stand", 3.0)  # the surveyor stands still while the devices settle
    while p.route.estimate_seconds() < seconds * 1.15 + 10:
        p.tour()
        if building.n_floors > 1:
            p.change_floor()
    _add_turn_stops(p.route, rng)
    return p.route


def _add_turn_stops(route: _Route, rng: np.random.Generator) -> None:
    """Stop and turn on the spot wherever the route reverses (turns by more than 120 degrees)."""
    pts = np.array(route.points)[:, :2]
    if len(pts) < 3:
        return
    d_in = pts[1:-1] - pts[:-2]
    d_out = pts[2:] - pts[1:-1]
    turn = np.abs(wrap_angle(np.arctan2(d_out[:, 1], d_out[:, 0]) - np.arctan2(d_in[:, 1], d_in[:, 0])))
    moving = (np.hypot(*d_in.T) > 1e-6) & (np.hypot(*d_out.T) > 1e-6)
    for i in np.flatnonzero((turn > np.radians(120)) & moving) + 1:
        if int(i) not in route.stops:
            route.stops[int(i)] = ("turn", 0.8 + 0.8 * float(turn[i - 1]) / np.pi + rng.uniform(0, 0.3))


def _smooth_leg(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Dense, Gaussian-smoothed samples (n, 3) of a polyline and the dense index of each waypoint."""
    seg = np.hypot(*np.diff(points[:, :2], axis=0).T)
    s_way = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(s_way[-1] / DENSE_STEP)) + 1)
    s = np.linspace(0.0, s_way[-1], n)
    dense = np.column_stack([np.interp(s, s_way, points[:, k]) for k in range(3)])
    sigma = PATH_SMOOTHING / max(s[1] - s[0], 1e-9)
    radius = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    padded = np.pad(dense, ((radius, radius), (0, 0)), mode="reflect", reflect_type="odd")
    smooth = np.column_stack([np.convolve(padded[:, k], kernel, mode="valid") for k in range(3)])
    index = np.clip(np.round(s_way / max(s[1] - s[0], 1e-9)).astype(int), 0, n - 1)
    return smooth, index


def _time_leg(dense: np.ndarray, speed: float) -> np.ndarray:
    """Times (n,) along a dense path that starts and ends at rest."""
    d = np.diff(dense[:, :2], axis=0)
    ds = np.hypot(d[:, 0], d[:, 1])
    s = np.concatenate([[0.0], np.cumsum(ds)])
    heading = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    curvature = np.zeros(len(dense))
    if len(ds) > 1:
        curvature[1:-1] = np.abs(np.diff(heading)) / np.maximum((ds[1:] + ds[:-1]) / 2, 1e-9)
    curvature = gaussian_filter1d(curvature, 2.0)
    limit = np.minimum(speed**2, LATERAL_ACC / np.maximum(curvature, 1e-9))
    slope = np.zeros(len(dense))
    slope[1:] = np.abs(np.diff(dense[:, 2])) / np.maximum(ds, 1e-9)
    limit = np.where(gaussian_filter1d(slope, 3.0) > 0.15, np.minimum(limit, STAIR_SPEED**2), limit)
    limit[0] = limit[-1] = 0.0
    forward = 2 * ACCELERATION * s + np.minimum.accumulate(limit - 2 * ACCELERATION * s)
    back_s = s[-1] - s
    backward = (2 * ACCELERATION * back_s + np.minimum.accumulate((limit - 2 * ACCELERATION * back_s)[::-1])[::-1])
    v = np.sqrt(np.maximum(np.minimum(forward, backward), 0.0))
    dt = 2 * ds / np.maximum(v[1:] + v[:-1], 1e-3)
    return np.concatenate([[0.0], np.cumsum(dt)])


def _tangent(dense: np.ndarray) -> np.ndarray:
    g = np.gradient(dense[:, :2], axis=0) if len(dense) > 1 else np.array([[1.0, 0.0]])
    return np.unwrap(np.arctan2(g[:, 1], g[:, 0]))


def time_route(route: _Route, rng: np.random.Generator) -> dict:
    """Timeline of the route: dense samples ``t x y z heading`` plus stop, stair and lift intervals
    (a lift stop carries its waypoint to the height of its ride)."""
    pts = np.array(route.points)
    cuts = sorted({0, len(pts) - 1, *route.stops})
    parts_t, parts_p, parts_h = [np.zeros(1)], [pts[:1]], [np.zeros(1)]
    stops: list[tuple[str, float, float]] = []  # (kind, start, duration)
    lifts: list[tuple[float, float, str, float, float]] = []  # (start, duration, kind, doors closed, opened)
    way_time = np.zeros(len(pts))
    heading = None
    t0 = 0.0
    for k, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        if a in route.stops:
            kind, dur = route.stops[a]
            stops.append((kind, t0, dur))
            t0 += dur
        ride_from = pts[a, 2]
        if a in route.rides:
            pts[a, 2] = route.rides[a]  # the leg out of the cab starts on the floor it rode to
        dense, index = _smooth_leg(pts[a:b + 1])
        times = _time_leg(dense, WALK_SPEED * rng.uniform(0.92, 1.08))
        h = _tangent(dense)
        if heading is None:
            heading = h[0]
            parts_h[0][0] = heading
        turn = float(wrap_angle(h[0] - heading))
        h = h + (heading + turn - h[0])  # continue the unwrapped heading
        if a in route.stops:  # the turn on the spot happens during the stop
            n = max(3, int(route.stops[a][1] * RATE_HZ))
            tau = np.linspace(0, route.stops[a][1], n)
            ramp = 0.5 - 0.5 * np.cos(np.pi * tau / tau[-1])
            hold = np.repeat(dense[:1], n - 1, axis=0)
            if a in route.rides:  # the cab carries the surveyor from the old height to the new one
                z0, z1 = ride_from, route.rides[a]
                ramp = 0.5 - 0.5 * np.cos(np.pi * np.clip(tau / LIFT_DOORS[0], 0, 1))
                hold[:, 2] = z0 + (z1 - z0) * ride_profile(tau[1:] - LIFT_DOORS[0], abs(z1 - z0), *route.lift_motion)
                start = t0 - tau[-1] + LIFT_DOORS[0]
                ride = tau[-1] - sum(LIFT_DOORS)
                lifts.append((start, ride, "lift_up" if z1 > z0 else "lift_down", start - 0.5, start + ride + 0.3))
            parts_t.append(t0 - route.stops[a][1] + tau[1:])
            parts_p.append(hold)
            parts_h.append(heading + turn * ramp[1:])
        parts_t.append(t0 + times[1:])
        parts_p.append(dense[1:])
        parts_h.append(h[1:])
        way_time[a:b + 1] = t0 + times[index]
        heading = h[-1]
        t0 += times[-1]
    last = cuts[-1]
    if last in route.stops:
        kind, dur = route.stops[last]
        stops.append((kind, t0, dur))
        parts_t.append(t0 + np.array([dur]))
        parts_p.append(pts[last:last + 1])
        parts_h.append(np.array([heading]))
    stairs = [(way_time[i], way_time[j] - way_time[i], kind) for i, j, kind in route.stairs]
    return {"t": np.concatenate(parts_t), "p": np.vstack(parts_p), "heading": np.concatenate(parts_h),
            "stops": stops, "stairs": stairs, "lifts": lifts}


def simulate_truth(building: Building, rng: np.random.Generator, seconds: float) -> WalkTruth:
    """Plan, time and animate a walk of ``seconds`` through ``building``."""
    target = seconds
    while True:
        line = time_route(plan_route(building, rng, target), rng)
        if line["t"][-1] >= seconds:
            break
        target *= 1.2 * seconds / max(line["t"][-1], 1.0)  # the estimate fell short: plan further
    n = int(np.floor(seconds * RATE_HZ))
    t = np.arange(n) / RATE_HZ
    sig = 0.08 * RATE_HZ
    x = gaussian_filter1d(np.interp(t, line["t"], line["p"][:, 0]), sig, mode="nearest")
    y = gaussian_filter1d(np.interp(t, line["t"], line["p"][:, 1]), sig, mode="nearest")
    z = np.round(gaussian_filter1d(np.interp(t, line["t"], line["p"][:, 2]), sig, mode="nearest"), 9)
    body = gaussian_filter1d(np.interp(t, line["t"], line["heading"]), sig, mode="nearest")
    vx, vy = np.gradient(x, 1 / RATE_HZ), np.gradient(y, 1 / RATE_HZ)
    speed = np.hypot(vx, vy)
    gait = gaussian_filter1d(np.clip(speed / 1.0, 0.0, 1.0), 0.2 * RATE_HZ, mode="nearest")
    on_stairs = np.abs(np.gradient(z, 1 / RATE_HZ)) > 0.05
    step_len = np.where(on_stairs, 0.28, STEP_LENGTH)
    phase = 2 * np.pi * np.cumsum(speed / step_len) / RATE_HZ + rng.uniform(0, 2 * np.pi)
    sway = SWAY_AMPLITUDE * gait * np.sin(phase / 2)
    x = x - sway * np.sin(body)
    y = y + sway * np.cos(body)
    sitting = np.zeros(n)
    looking = np.zeros(n)
    for kind, start, dur in line["stops"]:
        if kind == "sit":
            sitting = np.maximum(sitting, _plateau(t, start + 0.2, dur - 0.4, 1.2))
        elif kind == "stand":
            looking = np.maximum(looking, _plateau(t, start, dur, 0.8))
    height = HELMET_HEIGHT - SIT_DROP * sitting + BOB_AMPLITUDE * gait * np.cos(phase)
    climbing = np.zeros(n)
    for start, dur, _kind in line["stairs"]:
        climbing = np.maximum(climbing, _plateau(t, start, dur, 0.01))
    if building.stairs:  # the body rises step by step: faster while pushing up, slower between
        riser = stair_riser(building)
        height -= (climbing > 0) * STAIR_RISE_SHAPE * riser / (2 * np.pi) * np.sin(2 * np.pi * z / riser)
    head = HEAD_YAW_STD * smooth_noise(rng, n, 0.6 * RATE_HZ)
    head += looking * LOOK_AROUND * np.sin(2 * np.pi * t / 5.0 + rng.uniform(0, 2 * np.pi))
    head += np.radians(1.5) * gait * np.sin(phase / 2)
    pitch = np.radians(1.5) * gait * np.cos(phase) + np.radians(3.0) * smooth_noise(rng, n, 1.0 * RATE_HZ)
    roll = np.radians(1.5) * gait * np.sin(phase / 2) + np.radians(2.0) * smooth_noise(rng, n, 1.0 * RATE_HZ)
    for start, dur, kind in line["stairs"]:  # looking down at the steps
        pitch += STAIR_PITCH[kind == "stairs_down"] * _plateau(t, start - 0.3, dur + 0.6, 0.8)
    closed = np.zeros(n, bool)
    for *_ride, shut, opened in line["lifts"]:
        closed |= (t >= shut) & (t < opened)
    actions = _actions(building, line, t, x, y, z, seconds)
    return WalkTruth(t=t, xy=np.column_stack([x, y]), yaw=body + head, body_yaw=body, z=z, height=height,
                     pitch=pitch, roll=roll, speed=speed, gait=gait, step_phase=phase, sitting=sitting,
                     actions=actions, lift_closed=closed if closed.any() else None)


def stair_riser(building: Building) -> float:
    """Height (m) of one step of the building's stairs: a floor's rise over the treads of the run."""
    st = building.stairs[0]
    steps = max(1, round(float(np.hypot(*(st.top - st.bottom))) / STAIR_TREAD))
    return float(building.floor_heights[st.to_floor] - building.floor_heights[st.from_floor]) / steps


def _plateau(t: np.ndarray, start: float, dur: float, ramp: float) -> np.ndarray:
    """0 before ``start``, rising over ``ramp`` s to 1, falling to 0 by ``start + dur``."""
    ramp = min(ramp, max(dur, 1e-3) / 2)
    up = np.clip((t - start) / ramp, 0, 1)
    down = np.clip((start + dur - t) / ramp, 0, 1)
    w = np.minimum(up, down)
    return 0.5 - 0.5 * np.cos(np.pi * w)


def smooth_noise(rng: np.random.Generator, n: int, sigma: float) -> np.ndarray:
    """Smooth Gaussian noise with unit standard deviation (correlation ``sigma`` samples)."""
    w = gaussian_filter1d(rng.standard_normal(n + int(6 * sigma)), sigma, mode="wrap")[:n]
    return w / max(np.std(w), 1e-12)


def _actions(building: Building, line: dict, t: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray,
             seconds: float) -> dict[str, np.ndarray]:
    events = [(start, kind, dur) for kind, start, dur in line["stops"] if kind in ("stand", "sit")]
    events += [(start, kind, dur) for start, dur, kind in line["stairs"]]
    events += [(start, kind, dur) for start, dur, kind, *_doors in line["lifts"]]
    events = sorted(e for e in events if e[0] < seconds)
    starts = np.array([e[0] for e in events], dtype=float)
    ex, ey, ez = (np.interp(starts, t, v) for v in (x, y, z))
    return {
        "t": np.round(starts, 6),
        "type": np.array([e[1] for e in events], dtype=str),
        "x": np.round(ex, 4),
        "y": np.round(ey, 4),
        "floor": building.floor_of(ez).astype(np.int64) if len(events) else np.zeros(0, dtype=np.int64),
        "duration": np.round(np.minimum([e[2] for e in events], seconds - starts) if events else np.zeros(0), 3),
    }
