"""Multi-floor surveys on simulated walks: floors found from the IMU, poses per floor, localisation.

1. Floor detector (the IMU alone, ``h4lo.floors``): on simulated two- and three-floor walks with
   stairs and lifts, the share of poses off the stairs / out of the lift on the right floor, the
   changes of floor found against the true ones, and the kinds. Its one rate threshold
   (``climb_speed``) is chosen by cross-validation: on the CHOOSE seeds the value with the best hit
   rate (the middle of the best plateau), then reported on the TEST seeds, which chose nothing.
2. Pipeline (``--pipeline``): on four-minute two-floor and six-minute three-floor sessions (TEST
   seeds), ``h4lo run`` with grid poses and with the true poses (``--poses reference``): the share
   of grid poses off the stairs on the right floor, loop closures joining two floors, each floor's
   map error (the grid trajectory laid onto the truth by one SE(2) fit: the distance of every
   occupied cell of ``map_floor<k>`` to that floor's true walls and furniture, and the poses' ATE
   on the floor), the self-evaluated p90 localisation error and HMM floor hit rate of each and the
   p90 ratio, and the p90 of the held-out samples whose state the fold's training part covers
   (see :mod:`h4lo.fingerprint.folds`); with the true poses also the HMM with ``missing = detect``
   (an option, not the default). The sessions start with only the ground floor in their manifest, so every other
   floor is found. After the poses stage each session is registered to the simulated building's frame, where its
   access points are (:func:`register_by_truth`), as a surveyor registers a session with ``h4lo frame``.

3. Choosing the fingerprint model (``--choose``): on the CHOOSE walks labelled with the true
   poses, the fingerprint stage's self-evaluated p90 for each parameter set of ``MENU``, and the
   nested leave-one-walk-out figure: each walk scored with the set that has the lowest mean p90
   over the other walks (:func:`choose_model`). Nothing here uses a TEST seed.

4. LiDAR (``--lidar``): on the TEST walks, ambiguous climbs decided by the scans
   (:func:`lidar_figures`): true changes the IMU is made to under-measure, and a fake climb.

No seed here is used by the tests (they use 1-9, 21, 31, 101-102). Usage:
``.venv/bin/python benchmarks/floors.py [--pipeline] [--walks N] [--lidar] [--choose]``; ends with one JSON line.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from h4lo.evaluate.localisation import segment_distance
from h4lo.floors import FloorParams, detect_floors
from h4lo.geometry import fit_se2, transform_points
from h4lo.mapfiles import read_map
from h4lo.simulate import simulate_motion

CHOOSE = [(2000 + i, floors, lift) for i, (floors, lift) in enumerate([(2, False), (2, True), (3, True)] * 4)]
TEST = [(1000 + i, floors, lift) for i, (floors, lift) in enumerate([(2, False), (2, True), (3, True)] * 4)]
SPEEDS = (0.05, 0.07, 0.1, 0.14, 0.2, 0.28)
MINUTES = {2: 4.0, 3: 6.0}
MARGIN_S = 1.0  # a pose within this of a change of floor is on the stairs / in the lift
MENU = {"defaults": {}, "walls off": {"walls": False}, "kriging off": {"kriging": False}, "kriging off, smooth_m 4": {"kriging": False, "smooth_m": 4.0},
        "shrinkage 10": {"shrinkage": 10.0}, "trend_var 2": {"trend_var": 2.0}, "motion speed": {"motion": "speed"},
        "missing detect": {"missing": "detect"}, "still_move 1": {"still_move": 1.0}, "still_move 0.3": {"still_move": 0.3},
        "still_move 0.1": {"still_move": 0.1}, "still_move 0": {"still_move": 0.0},
        "motion speed, still_move 0.1": {"motion": "speed", "still_move": 0.1}}


def changes(truth) -> list[tuple[float, float, str, int]]:
    """(start, end, kind, floor at the start) of the walk's true changes of floor."""
    a = truth.actions
    return [(float(a["t"][i]), float(a["t"][i] + a["duration"][i]), str(a["type"][i]).split("_")[0], int(a["floor"][i]))
            for i in range(len(a["t"])) if str(a["type"][i]).startswith(("stairs", "lift"))]


def off_changes(t: np.ndarray, true: list[tuple[float, float, str, int]]) -> np.ndarray:
    """Times not within ``MARGIN_S`` of a true change of floor."""
    off = np.ones(len(t), bool)
    for start, end, *_ in true:
        off &= (t < start - MARGIN_S) | (t > end + MARGIN_S)
    return off


def detector_figures(walk: tuple[int, int, bool], climb_speed: float) -> dict:
    """The detector on one walk's IMU: hit rate off the changes, changes found, kinds right."""
    seed, floors, lift = walk
    building, truth, imu = simulate_motion(seed, floors, MINUTES[floors], lift)
    track, _ = detect_floors(imu, FloorParams(climb_speed=climb_speed), {0: 0.0})
    true = changes(truth)
    off = off_changes(truth.t, true)
    hit = float(np.mean(track.floor_at(truth.t[off]) == building.floor_of(truth.z[off])))
    matched = [tr for tr in track.transitions if any(s - 3 < tr.t < e and s < tr.t_end < e + 3 for s, e, *_ in true)]
    kinds = sum(any(s - 3 < tr.t < e and kind == tr.kind for s, e, kind, _ in true) for tr in matched)
    return {"seed": seed, "floors": floors, "lift": lift, "hit": hit, "changes": len(true),
            "found": len(track.transitions), "matched": len(matched), "kinds_right": int(kinds),
            "storey_m": round(float(track.storey), 3)}


def choose_speed(walks: list, speeds: tuple[float, ...]) -> tuple[float, dict[float, float]]:
    """The ``climb_speed`` with the best mean hit rate over ``walks`` (the middle of the values
    within 0.0005 of the best)."""
    score = {v: float(np.mean([detector_figures(w, v)["hit"] for w in walks])) for v in speeds}
    best = max(score.values())
    plateau = [v for v in speeds if score[v] >= best - 5e-4]
    return plateau[len(plateau) // 2], score


def summarise(rows: list[dict]) -> dict:
    return {"walks": len(rows), "hit_min": min(r["hit"] for r in rows), "hit_mean": float(np.mean([r["hit"] for r in rows])),
            "changes": sum(r["changes"] for r in rows), "found": sum(r["found"] for r in rows),
            "matched": sum(r["matched"] for r in rows), "kinds_right": sum(r["kinds_right"] for r in rows)}


def map_figures(session, building) -> dict[str, dict]:
    """Per floor of the grid run: the median and p90 distance (m) of the occupied cells of its map
    to the floor's true segments, and the ATE (m) of its poses, after one SE(2) fit of the whole
    grid trajectory onto the truth."""
    traj, truth = session.poses(), session.read_trajectory("ground_truth")
    true_xy = np.column_stack([np.interp(traj.t, truth.t, truth.poses[:, i]) for i in (0, 1)])
    fit = fit_se2(traj.xy, true_xy)
    floor = session.floor_of(traj.z)
    out = {}
    for f in np.unique(floor):
        occ = read_map(session.derived_dir("poses") / f"map_floor{f}.yaml")
        rows, cols = np.nonzero(occ.image[::-1] == 0)  # image rows run from the top
        cells = np.column_stack([cols + 0.5, rows + 0.5]) * occ.resolution + np.asarray(occ.origin)
        segments = building.segments(int(f))
        if building.lift is not None:  # its doors, shut, are walls to the LiDAR
            segments = np.vstack([segments, building.lift_door(int(f))])
        wall = segment_distance(transform_points(fit, cells), segments)
        on = floor == f
        err = np.hypot(*(transform_points(fit, traj.xy[on]) - true_xy[on]).T)
        out[str(int(f))] = {"wall_median_m": round(float(np.median(wall)), 3),
                            "wall_p90_m": round(float(np.percentile(wall, 90)), 3),
                            "ate_m": round(float(np.sqrt(np.mean(err ** 2))), 3)}
    return out


def lidar_figures(walk: tuple[int, int, bool]) -> dict:
    """The LiDAR on ambiguous climbs of one walk (:mod:`h4lo.slam.climbs`): each true change of
    floor in turn made to look like 0.45 storeys to the IMU (refused: the IMU alone is wrong after
    it), and one fake climb of 0.55 storeys (counted: wrong) in the middle of the longest stay on a
    floor after the first change, towards a floor visited before. The poses are the truth at the
    scans with a front end's drift between visits (0.4 m, -0.3 m, 3 degrees from the first change
    on). Counts the climbs the scans could decide (both floors scanned before) and decided right,
    and the share of scans on the right floor with the IMU alone and with the LiDAR's verdicts."""
    import dataclasses

    from h4lo.floors.detect import Climb, assign_floors, climbs
    from h4lo.slam.climbs import lidar_verdicts
    from h4lo.floors.vertical import vertical_motion, vertical_specific_force
    from h4lo.simulate import simulate_walk
    from h4lo.slam.plugin import scan_points

    seed, floors, lift = walk
    sim = simulate_walk(seed=seed, floors=floors, minutes=MINUTES[floors], lift=lift)
    params = FloorParams()
    motion = vertical_motion(sim.imu["t"], vertical_specific_force(sim.imu, "imu"), climb_speed=params.climb_speed)
    found = climbs(motion, min_rise=0.35 * params.min_storey)
    t, gt = sim.scans.t, sim.truth
    poses = np.column_stack([np.interp(t, gt.t, gt.poses[:, 0]), np.interp(t, gt.t, gt.poses[:, 1]),
                             np.interp(t, gt.t, np.unwrap(gt.poses[:, 2]))])
    true = changes(sim)
    if true:
        poses[t > true[0][1]] += [0.4, -0.3, np.radians(3.0)]
    true_floor = sim.building.floor_of(np.interp(t, gt.t, gt.z))
    off = off_changes(t, true)
    scans = scan_points(sim.scans, 0.15, 12.0)
    out = {"seed": seed, "cases": 0, "decided": 0, "right": 0, "hit_imu": [], "hit_lidar": []}

    def case(climbs_: list, at: float, changed: bool) -> None:
        retrack = lambda v: assign_floors(climbs_, 0, {0: 0.0}, params.min_storey, motion, v)  # noqa: E731
        verdicts = lidar_verdicts(retrack, t, poses, scans, 0.05)
        out["cases"] += 1
        if at in verdicts:
            out["decided"] += 1
            out["right"] += int(verdicts[at] == changed)
        for key, track in (("hit_imu", retrack({})), ("hit_lidar", retrack(verdicts))):
            out[key].append(float(np.mean(track.floor_at(t[off]) == true_floor[off])))

    storey = float(np.median([abs(c.rise) for c in found])) if found else 3.0
    for k, c in enumerate(found):
        case([dataclasses.replace(x, rise=x.rise * (0.45 * storey / abs(x.rise) if i == k else 1.0))
              for i, x in enumerate(found)], c.t, True)
    if len(true) >= 2:
        stays = [(true[i][1], true[i + 1][0]) for i in range(len(true) - 1)] + [(true[-1][1], float(t[-1]))]
        lo, hi = max(stays, key=lambda s: s[1] - s[0])
        mid = round((lo + hi) / 2, 1)
        here = int(true_floor[np.searchsorted(t, mid)])
        way = -1.0 if here == floors - 1 else 1.0
        case(sorted(found + [Climb(mid, mid + 3.0, way * 0.55 * storey, False)], key=lambda c: c.t), mid, False)
    return out


def register_by_truth(session) -> dict:
    """Put the session's poses into the simulated building's frame, where its access points are
    (``h4lo frame`` by control points: the true position at every pose, as a surveyor's marked
    points on the plan would); the grid's poses start at its own origin, the true poses' are in it."""
    from h4lo.frame import register

    traj, truth = session.poses(), session.read_trajectory("ground_truth")
    true_xy = np.column_stack([np.interp(traj.t, truth.t, truth.poses[:, i]) for i in (0, 1)])
    return register(session, points=(traj.xy, true_xy), reference=session.streams()["ground_truth"]["frame"])


def pipeline_figures(walk: tuple[int, int, bool], root: Path) -> dict:
    """``h4lo run`` with grid poses and with the true poses on one simulated session."""
    from h4lo.pipeline import run_pipeline
    from h4lo.session import Session
    from h4lo.simulate import simulate_session

    seed, floors, lift = walk
    out = {"seed": seed, "floors": floors, "lift": lift}
    for poses in ("grid", "reference"):
        path = root / f"s{seed}-{poses}"
        session = simulate_session(path, seed=seed, floors=floors, minutes=MINUTES[floors], lift=lift)
        session.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}])  # the rest is found
        started = time.perf_counter()
        run_pipeline(session, {"poses": poses}, {}, {}, None, stages=("poses",))
        register_by_truth(Session.open(path))
        outcomes = run_pipeline(Session.open(path), {"poses": poses}, {}, {}, None,
                                stages=("poses", "states", "fingerprints"))
        out[f"{poses}_seconds"] = round(time.perf_counter() - started, 1)
        fp = next(o for o in outcomes if o.stage == "fingerprints").summary
        out[f"{poses}_p90"] = fp.get("p90")
        out[f"{poses}_hmm_floor_hit"] = fp.get("floor_hit_rate")
        out[f"{poses}_covered_p90"], out[f"{poses}_covered_share"] = fp.get("covered_p90"), fp.get("covered_share")
        session = Session.open(path)
        traj = session.poses()
        truth = session.read_trajectory("ground_truth")
        actions = session.read_table("actions")
        true = [(float(t), float(t + d), str(k).split("_")[0], 0) for t, d, k in
                zip(actions["t"], actions["duration"], actions["type"]) if str(k).startswith(("stairs", "lift"))]
        off = off_changes(traj.t, true)
        true_floor = session.floor_of(np.interp(traj.t, truth.t, truth.z))
        out[f"{poses}_floor_hit"] = float(np.mean(session.floor_of(traj.z)[off] == true_floor[off]))
        graph_path = session.derived_dir("poses") / "graph.json"
        if graph_path.is_file():
            graph = json.loads(graph_path.read_text())
            node_floor = {n["id"]: n.get("floor", 0) for n in graph["nodes"]}
            loops = [e for e in graph["edges"] if e["kind"] == "loop"]
            out["loops"] = len(loops)
            out["loops_across_floors"] = sum(node_floor[e["from"]] != node_floor[e["to"]] for e in loops)
            out["maps"] = map_figures(session, simulate_motion(seed, floors, MINUTES[floors], lift)[0])
        out[f"{poses}_floors_found"] = len(session.floors())
        if poses == "reference":  # the same model with the detection likelihood (not the default)
            outcomes = run_pipeline(session, {"poses": poses}, {"fingerprints": {"missing": "detect"}}, {}, None,
                                    stages=("poses", "states", "fingerprints"))
            fp = next(o for o in outcomes if o.stage == "fingerprints").summary
            out["reference_p90_detect"], out["reference_hmm_floor_hit_detect"] = fp.get("p90"), fp.get("floor_hit_rate")
    out["ratio"] = (out["grid_p90"] / out["reference_p90"]) if out.get("reference_p90") else None
    return out


def truth_labelled(walk: tuple[int, int, bool], root: Path):
    """One walk as a session at ``root``, its states made from the true poses (``--poses reference``)."""
    from h4lo.pipeline import run_pipeline
    from h4lo.simulate import simulate_session

    seed, floors, lift = walk
    session = simulate_session(root / f"s{seed}", seed=seed, floors=floors, minutes=MINUTES[floors], lift=lift)
    session.update_manifest(floors=[{"index": 0, "name": "ground", "height": 0.0}])
    run_pipeline(session, {"poses": "reference"}, {}, {}, None, stages=("poses", "states"))
    return session


def choose_model(walks: list, menu: dict[str, dict], root: Path) -> dict:
    """The fingerprint stage's self-evaluated p90 (m) of every walk under every parameter set of
    ``menu`` (``hmm`` on the states of the true poses), each set's mean, and the nested
    leave-one-walk-out choice: per walk, the set with the lowest mean over the other walks, and
    that set's p90 on the walk."""
    from h4lo.fingerprint.hmm import HmmFingerprints, HmmParams

    p90 = {name: [] for name in menu}
    for walk in walks:
        session = truth_labelled(walk, root)
        for name, kw in menu.items():
            p90[name].append(HmmFingerprints().run(session, HmmParams(**kw)).summary["p90"])
        print(f"  seed {walk[0]}: " + ", ".join(f"{name} {v[-1]:.2f}" for name, v in p90.items()), flush=True)
    table = {name: np.asarray(v) for name, v in p90.items()}
    chosen, held_out = [], []
    for i in range(len(walks)):
        others = {name: float(np.mean(np.delete(v, i))) for name, v in table.items()}
        best = min(others, key=others.get)
        chosen.append(best)
        held_out.append(float(table[best][i]))
    return {"seeds": [w[0] for w in walks], "p90": {k: [round(float(x), 3) for x in v] for k, v in table.items()},
            "mean": {k: round(float(v.mean()), 3) for k, v in table.items()}, "chosen": chosen,
            "nested_mean": round(float(np.mean(held_out)), 3), "nested_p90": [round(x, 3) for x in held_out]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--pipeline", action="store_true", help="also run the pipeline on the TEST sessions")
    parser.add_argument("--walks", type=int, default=len(TEST), help="TEST walks of the pipeline part")
    parser.add_argument("--lidar", action="store_true", help="also the LiDAR on ambiguous climbs of the TEST walks")
    parser.add_argument("--choose", action="store_true", help="also the fingerprint model's menu on the CHOOSE walks")
    args = parser.parse_args()
    started = time.perf_counter()
    chosen, scores = choose_speed(CHOOSE, SPEEDS)
    print("climb_speed chosen on the CHOOSE seeds: " + ", ".join(f"{v:g} m/s {100 * s:.3f} %" for v, s in scores.items())
          + f" -> {chosen:g} (default {FloorParams().climb_speed:g})")
    test = [detector_figures(w, chosen) for w in TEST]
    default = [detector_figures(w, FloorParams().climb_speed) for w in TEST]
    for r in test:
        print(f"  seed {r['seed']} {r['floors']} floors{' + lift' if r['lift'] else ''}: {100 * r['hit']:.3f} % on the "
              f"right floor off the changes; {r['found']} changes found ({r['matched']} of {r['changes']} true, "
              f"{r['kinds_right']} of the right kind); storey {r['storey_m']} m")
    result = {"detector": {"chosen_climb_speed": chosen, "choose_scores": scores, "test": summarise(test),
                           "test_default": summarise(default)}}
    s = result["detector"]["test"]
    print(f"TEST seeds (left out of the choice): hit rate min {100 * s['hit_min']:.3f} %, mean {100 * s['hit_mean']:.3f} %; "
          f"{s['matched']} of {s['changes']} changes found, {s['found'] - s['matched']} false, {s['kinds_right']} kinds right")
    if args.lidar:
        rows = [lidar_figures(w) for w in TEST]
        for r in rows:
            print(f"  seed {r['seed']}: {r['cases']} ambiguous climbs, {r['decided']} decided by the scans, "
                  f"{r['right']} right; scans on the right floor (off the changes) IMU alone "
                  f"{', '.join(f'{100 * h:.1f}' for h in r['hit_imu'])} %, with the LiDAR "
                  f"{', '.join(f'{100 * h:.1f}' for h in r['hit_lidar'])} %")
        total = {k: sum(r[k] for r in rows) for k in ("cases", "decided", "right")}
        print(f"TEST seeds: {total['cases']} ambiguous climbs, {total['decided']} decided by the scans, {total['right']} right")
        result["lidar"] = {"total": total, "walks": rows}
    if args.choose:
        with tempfile.TemporaryDirectory() as tmp:
            result["choose"] = choose_model(CHOOSE, MENU, Path(tmp))
        c = result["choose"]
        print("CHOOSE walks, true poses, mean self-evaluated p90: " + ", ".join(f"{k} {v:.3f} m" for k, v in c["mean"].items())
              + f"; nested leave-one-walk-out {c['nested_mean']:.3f} m (chosen: "
              + ", ".join(f"{k} {c['chosen'].count(k)}x" for k in dict.fromkeys(c["chosen"])) + ")")
    if args.pipeline:
        rows = []
        with tempfile.TemporaryDirectory() as tmp:
            for walk in TEST[:args.walks]:
                row = pipeline_figures(walk, Path(tmp))
                rows.append(row)
                print(f"  seed {row['seed']} {row['floors']} floors{' + lift' if row['lift'] else ''}: grid poses "
                      f"{100 * row['grid_floor_hit']:.2f} % on the right floor, {row.get('loops')} loops "
                      f"({row.get('loops_across_floors')} across floors), {row['grid_floors_found']} floors found "
                      f"(true poses {row['reference_floors_found']}); p90 grid "
                      f"{row['grid_p90']:.2f} m, true poses {row['reference_p90']:.2f} m, ratio {row['ratio']:.2f}; "
                      f"HMM floor hit {100 * row['grid_hmm_floor_hit']:.1f} % (true poses "
                      f"{100 * row['reference_hmm_floor_hit']:.1f} %) ({row['grid_seconds']} s, {row['reference_seconds']} s); "
                      f"true poses with missing=detect: p90 {row['reference_p90_detect']:.2f} m, floor hit "
                      f"{100 * row['reference_hmm_floor_hit_detect']:.1f} %; covered samples: grid "
                      f"{100 * row['grid_covered_share']:.0f} %, p90 {row['grid_covered_p90']:.2f} m, true poses "
                      f"{100 * row['reference_covered_share']:.0f} %, p90 {row['reference_covered_p90']:.2f} m")
                for f, m in row.get("maps", {}).items():
                    print(f"    floor {f}: map cells to the true walls median {m['wall_median_m']} m, p90 "
                          f"{m['wall_p90_m']} m; poses ATE {m['ate_m']} m")
        result["pipeline"] = rows
    result["seconds"] = round(time.perf_counter() - started, 1)
    print(json.dumps(result))


if __name__ == "__main__":
    main()
