"""The built-in report sections (registered under ``h4lo.report_sections``).

Each loads what it needs from the context; a missing input raises ``MissingArtefact`` and the
report shows "missing: ..." in its place, a corrupt one raises ``H4loError`` and is named.
"""

from __future__ import annotations

import html
from dataclasses import dataclass

import numpy as np

from h4lo.evaluate.checkpoints import checkpoint_errors
from h4lo.evaluate.localisation import error_stats
from h4lo.geometry import Trajectory
from h4lo.params import Params as BaseParams
from h4lo.params import param
from h4lo.report.context import ReportContext
from h4lo.report.figures import (
    adjacency, coverage, errors, floorplan, landmarks, pose_graph, radio, streams, style,
)
from h4lo.report.section import MissingArtefact, Section, SectionPlugin
from h4lo.states.files import States


def _floor_states(states: States | None, floor: int) -> dict[str, np.ndarray] | None:
    if states is None:
        return None
    pick = states.on_floor(floor)
    return {k: getattr(states, k)[pick] for k in ("id", "x", "y", "size", "n_samples", "n_poses")}


def _state_gid(ctx: ReportContext):
    prefix = ctx.new_id("fig")
    return lambda state: f"{prefix}-state-{state}"


class MapSection(SectionPlugin, name="map", title="Map, trajectory and states", order=10):
    """The occupancy map with the trajectory, start and end, and the states as numbered squares."""

    @dataclass
    class Params(BaseParams):
        max_points: int = param(3000, "trajectory points drawn (the path is decimated beyond this)", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        if ctx.kind == "model":  # a model has states but no walk of its own
            traj = ctx.optional(ctx.trajectory) or Trajectory(np.zeros(0), np.zeros((0, 3)))
            if not ctx.has("derived/states/states.json"):
                raise MissingArtefact("states.json")
        else:
            traj = ctx.trajectory()
        states = ctx.optional(ctx.states)
        floors = ctx.trajectory_floors(traj)
        parts = []
        for floor in ctx.floors():
            on_floor = floors == floor
            floor_states = _floor_states(states, floor)
            if not on_floor.any() and (floor_states is None or not len(floor_states["id"])):
                continue
            occ = ctx.optional(ctx.occupancy_map, floor)
            fig = floorplan.floorplan_figure(
                occ, traj.xy[on_floor], floor_states, ctx.floor_name(floor),
                gid=_state_gid(ctx), walls=walls(ctx) if floor == 0 else None,
                max_points=ctx.params.max_points, plan=ctx.optional(ctx.plan, floor),
            )
            parts.append(ctx.svg(fig, f"map of {ctx.floor_name(floor)} with trajectory and states"))
        notes = []
        if ctx.kind == "session" and not ctx.has("derived/poses/map.yaml"):
            instead = ("the building's outline is drawn instead" if walls(ctx) is not None
                       else "no occupancy map drawn")
            notes.append(f"missing: <code>derived/poses/map.yaml</code> ({instead})")
        if not ctx.has("derived/states/states.json"):
            notes.append("missing: <code>derived/states/states.json</code> (no states drawn)")
        hint = '<p class="hint">Hover over or click a state square for its samples and RSS means.</p>'
        body = "".join(f'<p class="missing">{n}</p>' for n in notes) + (hint if states else "")
        return self.section(body + "".join(parts))


class PoseGraphSection(SectionPlugin, name="pose_graph", title="Pose graph", order=15):
    """The SLAM pose graph with its loop closures (when the poses plugin wrote one)."""

    def render(self, ctx: ReportContext) -> Section | None:
        if not ctx.has("derived/poses/graph.json"):
            if ctx.kind == "model" or ctx.has("derived/poses/trajectory.tum"):
                return None  # a model dir, or a poses plugin that writes no graph
            raise MissingArtefact("derived/poses/graph.json")
        g = ctx.graph()
        fig = pose_graph.pose_graph_figure(
            g["node"]["id"], g["node"]["x"], g["node"]["y"], g["edge"]["from"], g["edge"]["to"],
            g["edge_kind"], "pose graph",
        )
        pruned = f" ({int(g['loops_pruned'])} more pruned as outliers)" if g.get("loops_pruned") else ""
        facts = (f"<p>{len(g['node']['id'])} nodes, {int(g.get('loop_closures', 0))} loop closures{pruned}, "
                 f"{int(g.get('submaps', 0))} submaps.</p>")
        return self.section(facts + ctx.png(fig, "pose graph"))


class StatesSection(SectionPlugin, name="states", title="States and their adjacency", order=20):
    """The state adjacency graph and a table of the states."""

    def render(self, ctx: ReportContext) -> Section | None:
        states = ctx.states()
        parts = [
            f"<p>{len(states)} states, {len(states.adjacency)} adjacent pairs, "
            f"{states.unlabelled} unlabelled RSS samples.</p>"
        ]
        for floor in ctx.floors():
            pick = states.on_floor(floor)
            if not pick.any():
                continue
            fig = adjacency.adjacency_figure(
                states.id[pick], states.x[pick], states.y[pick], states.n_samples[pick],
                states.adjacency, f"adjacency, {ctx.floor_name(floor)}",
            )
            parts.append(ctx.png(fig, f"state adjacency graph, {ctx.floor_name(floor)}"))
        rows = "".join(
            f'<tr data-state="{i}"><td>{i}</td><td>{f}</td><td>{x:.2f}</td><td>{y:.2f}</td>'
            f"<td>{s:.2f}</td><td>{n}</td><td>{p}</td></tr>"
            for i, f, x, y, s, n, p in zip(
                states.id, states.floor, states.x, states.y, states.size, states.n_samples,
                states.n_poses,
            )
        )
        parts.append(
            f"<details><summary>all {len(states)} states</summary><table class=\"data\">"
            "<tr><th>state</th><th>floor</th><th>x (m)</th><th>y (m)</th><th>size (m)</th>"
            f"<th>RSS samples</th><th>poses</th></tr>{rows}</table></details>"
        )
        return self.section("".join(parts))


def walls(ctx: ReportContext) -> np.ndarray | None:
    """The building's wall polygon (``streams/layout.csv``, building frame), or None when there is
    none or the session is not registered (``[frame]``: its poses are then in a frame of their own)."""
    if "frame" not in ctx.manifest or not ctx.has("streams/layout.csv"):
        return None
    return ctx.optional(ctx.layout)


def access_points_on_floor(manifest: dict, floor: int) -> dict[str, tuple[float, float]]:
    """Known access point positions on ``floor`` (building frame), when the session is registered
    to the building (``[frame]``); otherwise none."""
    known = {k: v for k, v in manifest.get("access_points", {}).items()
             if int(v.get("floor", floor)) == floor}
    if "frame" not in manifest:
        return {}
    return {str(k): (float(v["x"]), float(v["y"])) for k, v in known.items()}


def _stars_note(manifest: dict, stars: int) -> str:
    """What the radio map says about the access points' positions (drawn as stars when known)."""
    if stars:
        return "stars are the known access point positions"
    if not manifest.get("access_points"):
        return ("the access points' positions are not known (session.toml has no "
                "<code>[access_points]</code>: a recorded session has none until they are added), so none are drawn")
    if "frame" not in manifest:
        return ("access point positions are not drawn: the session is not registered to the "
                "building frame (<code>h4lo frame</code>)")
    return "none of the known access point positions is on the floors and access points shown"


class RadioMapSection(SectionPlugin, name="radio_map", title="Radio map", order=30):
    """Per access point RSS heat maps (Gaussian-process regression) with the measured points."""

    @dataclass
    class Params(BaseParams):
        cell: float = param(0.5, "samples are averaged over cells of this size before regression (m)", gt=0)
        length_scale: float = param(2.0, "RBF kernel length scale (m)", gt=0)
        noise_db: float = param(4.0, "RSS noise of one sample (dB)", gt=0)
        mask_distance: float = param(2.0, "the map is blank farther than this from any measurement (m)", gt=0)
        max_aps: int = param(12, "the access points with the most samples are shown", gt=0)
        max_cells: int = param(600, "cells per access point in the regression (cost grows as n^3)", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        p = ctx.params
        if not ctx.has("derived/states/labels.csv") and ctx.has("derived/fingerprints/radio_map.csv"):
            return self._from_radio_map(ctx)
        labels = ctx.labels()
        parts, stars = [], 0
        for floor in ctx.floors():
            pick = (labels["floor"] == floor) & np.isfinite(labels["rssi"])
            if not pick.any():
                continue
            xy = np.column_stack([labels["x"][pick], labels["y"][pick]])
            aps, counts = np.unique(labels["ap"][pick], return_counts=True)
            shown = aps[np.argsort(-counts, kind="stable")][: p.max_aps]
            per_ap = {}
            for ap in sorted(shown.tolist()):
                sel = labels["ap"][pick] == ap
                cells = radio.bin_samples(xy[sel], labels["rssi"][pick][sel], p.cell)
                if len(cells.mean):
                    per_ap[ap] = radio.strongest_cells(cells, p.max_cells)
            if not per_ap:
                continue
            ap_pos = access_points_on_floor(ctx.manifest, floor)
            stars += len(set(ap_pos) & set(per_ap))
            fig = radio.radio_map_figure(
                per_ap, ctx.optional(ctx.occupancy_map, floor), ap_pos,
                f"RSS per access point, {ctx.floor_name(floor)}", p.length_scale, p.noise_db,
                p.mask_distance,
            )
            parts.append(ctx.png(fig, f"RSS heat maps, {ctx.floor_name(floor)}", dpi=90))
            if len(aps) > len(shown):
                parts.append(f"<p>{len(aps) - len(shown)} access points with fewer samples not shown.</p>")
        if not parts:
            return self.section("<p>no labelled RSS samples with positions.</p>")
        note = ("<p>Gaussian-process regression (RBF kernel, length scale "
                f"{p.length_scale:g} m) of the RSS averaged over {p.cell:g} m cells; dots are "
                f"measured cells; {_stars_note(ctx.manifest, stars)}.</p>")
        return self.section(note + "".join(parts))


    def _from_radio_map(self, ctx: ReportContext) -> Section:
        """A model dir: the regression over the model's mean RSS per state at the state centres."""
        p = ctx.params
        rm, states = ctx.radio_map(), ctx.states()
        idx, found = style.index_of(states.id, rm["state"].astype(int))
        heard = found & (rm["n"] > 0) & np.isfinite(rm["mean"])
        parts = []
        for floor in ctx.floors():
            on = heard & (states.floor[idx] == floor)
            names, counts = np.unique(rm["ap"][on], return_counts=True)
            per_ap = {}
            for ap in sorted(names[np.argsort(-counts, kind="stable")][: p.max_aps].tolist()):
                sel = on & (rm["ap"] == ap)
                xy = np.column_stack([states.x[idx[sel]], states.y[idx[sel]]])
                per_ap[ap] = radio.strongest_cells(
                    radio.Cells(xy, rm["mean"][sel], rm["n"][sel]), p.max_cells)
            if per_ap:
                fig = radio.radio_map_figure(
                    per_ap, ctx.optional(ctx.occupancy_map, floor),
                    access_points_on_floor(ctx.manifest, floor),
                    f"RSS per access point, {ctx.floor_name(floor)}", p.length_scale, p.noise_db,
                    p.mask_distance)
                parts.append(ctx.png(fig, f"RSS heat maps, {ctx.floor_name(floor)}", dpi=90))
        note = ("<p>Gaussian-process regression (RBF kernel, length scale "
                f"{p.length_scale:g} m) of the model's mean RSS per state (<code>radio_map.csv</code>); "
                "dots are the state centres.</p>")
        return self.section(note + "".join(parts))


class CoverageSection(SectionPlugin, name="coverage", title="Coverage", order=40):
    """Where the survey is thin: RSS samples per state, thin states flagged."""

    @dataclass
    class Params(BaseParams):
        min_samples: int = param(10, "states with fewer RSS samples are flagged as thin", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        states = ctx.states()
        parts = []
        thin = states.n_samples < ctx.params.min_samples
        parts.append(
            f"<p>{int(thin.sum())} of {len(states)} states have fewer than "
            f"{ctx.params.min_samples} RSS samples"
            + (": " + ", ".join(str(i) for i in states.id[thin][:40]) if thin.any() else "")
            + ("…" if thin.sum() > 40 else "") + ".</p>"
        )
        for floor in ctx.floors():
            fs = _floor_states(states, floor)
            if fs is None or not len(fs["id"]):
                continue
            fig = coverage.coverage_figure(
                ctx.optional(ctx.occupancy_map, floor), fs, ctx.params.min_samples,
                f"coverage, {ctx.floor_name(floor)}", gid=_state_gid(ctx),
            )
            parts.append(ctx.svg(fig, f"coverage, {ctx.floor_name(floor)}"))
        return self.section("".join(parts))


STAT_KEYS = ("n", "mean", "median", "p75", "p90", "rmse", "max")


def localisation_errors(ctx: ReportContext) -> tuple[str, dict, dict[str, np.ndarray] | None]:
    """``(stage, statistics, estimates)``: errors from estimates.csv (or its evaluation.json)."""
    stage, est, evaluation = ctx.localisation()
    if "error" in est:
        return stage, _shown(error_stats(est["error"])), est
    if evaluation is not None:
        return stage, _shown(evaluation), None
    return stage, {}, None


def _shown(stats: dict) -> dict[str, float]:
    """The statistics of the table that have a value."""
    return {k: stats[k] for k in STAT_KEYS if stats.get(k) is not None}


def stats_table(rows: dict[str, dict]) -> str:
    """An HTML table of error statistics, one row per name."""
    head = "".join(f"<th>{k}</th>" for k in STAT_KEYS)
    body = ""
    for name, stats in rows.items():
        cells = "".join(
            f"<td>{stats[k]:.0f}</td>" if k == "n" and k in stats else
            f"<td>{stats[k]:.2f}</td>" if k in stats else "<td>–</td>" for k in STAT_KEYS
        )
        body += f"<tr><td>{html.escape(name)}</td>{cells}</tr>"
    return f'<table class="data"><tr><th></th>{head}</tr>{body}</table><p class="hint">errors in metres</p>'


def scores_table(scores: dict) -> str:
    """An HTML table of checkpoint scores (see :mod:`h4lo.evaluate.scores`): overall and per floor."""
    rows = {"all floors": scores, **{f"floor {k}": v for k, v in scores.get("per_floor", {}).items()}}
    pct = lambda v: "–" if v is None else f"{100 * v:.1f} %"  # noqa: E731
    num = lambda v: "–" if v is None else f"{v:.2f}"  # noqa: E731
    body = "".join(f"<tr><td>{html.escape(name)}</td><td>{r['n']}</td><td>{num(r['mean'])}</td><td>{num(r['ce95'])}</td>"
                   f"<td>{num(r['score_mean'])}</td><td>{num(r['score_p75'])}</td><td>{pct(r['floor_hit_rate'])}</td>"
                   f"<td>{pct(r.get('room_hit_rate'))}</td></tr>" for name, r in rows.items())
    return ('<table class="data"><tr><th>at checkpoints</th><th>n</th><th>mean</th><th>CE95</th><th>score mean</th>'
            f'<th>score p75</th><th>floor hit</th><th>room hit</th></tr>{body}</table>'
            '<p class="hint">score = horizontal error + 15 m per floor of difference (Indoor Location Competition / '
            'IPIN); errors in metres</p>')


class LocalisationSection(SectionPlugin, name="localisation", title="Localisation error", order=50):
    """Localisation error: CDF, error along time and mean error per state; without ground truth
    the estimated track with its confidence and the errors at the surveyor's checkpoints."""

    @dataclass
    class Params(BaseParams):
        window: int = param(15, "estimates in the running median of the error-along-time plot", gt=0)
        max_points: int = param(3000, "estimates drawn on the track (decimated beyond this)", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        if ctx.kind == "model" and not ctx.has("derived/fingerprints/estimates.csv"):
            return None  # a trained model without a self-evaluation
        stage, stats, est = localisation_errors(ctx)
        source = ("localisation of this session" if stage == "localisation"
                  else "held-out self-evaluation of the fingerprint model")
        parts = [f"<p>From <code>derived/{stage}/</code> ({source}).</p>"]
        scored = self._checkpoints(ctx)
        competition = (ctx.localisation()[2] or {}).get("checkpoints")  # the scores the stage kept
        rows = {stage: stats} if stats and stats.get("n") else {}
        if scored is not None and scored["n"] and not competition:
            rows["checkpoints"] = _shown(scored)
        if rows:
            parts.append(stats_table(rows))
        if competition:
            parts.append(scores_table(competition))
        if scored is not None:
            parts.append(checkpoint_table(scored))
        if est is None:
            if scored is None:
                parts.append('<p class="missing">missing: ground truth (no <code>error</code> column '
                             f"in <code>derived/{stage}/estimates.csv</code>) and checkpoints "
                             "(<code>h4lo checkpoint</code>)</p>")
            parts += self._tracks(ctx, scored)
            return self.section("".join(parts))
        error = est["error"]
        parts.append(ctx.png(errors.cdf_figure({stage: error}, "error CDF"), "error CDF"))
        parts.append(ctx.png(
            errors.error_time_figure(est["t"], error, ctx.params.window, "error along time"),
            "error along time"))
        states = ctx.optional(ctx.states)
        if states is not None:
            state_of = errors.state_at_times(ctx.optional(ctx.labels), est["t"])
            for floor in ctx.floors():
                fs = _floor_states(states, floor)
                on = est["floor"] == floor
                if fs is None or not len(fs["id"]) or not on.any():
                    continue
                if state_of is not None:
                    mean = errors.mean_by_state(state_of[on], error[on], fs["id"])
                elif {"true_x", "true_y"} <= set(est):
                    true_xy = np.column_stack([est["true_x"][on], est["true_y"][on]])
                    mean, _ = errors.error_per_state(true_xy, error[on], np.column_stack([fs["x"], fs["y"]]))
                else:
                    continue
                fig = errors.error_map_figure(
                    ctx.optional(ctx.occupancy_map, floor), fs, mean,
                    f"mean error per state, {ctx.floor_name(floor)}", gid=_state_gid(ctx))
                parts.append(ctx.svg(fig, f"error per state, {ctx.floor_name(floor)}"))
        return self.section("".join(parts))

    @staticmethod
    def _checkpoints(ctx: ReportContext) -> dict | None:
        """The checkpoints scored against the estimates, None without checkpoints."""
        marks = ctx.optional(ctx.checkpoints)
        if marks is None or not len(marks["t"]):
            return None
        _, est, _ = ctx.localisation()
        return checkpoint_errors(est["t"], np.column_stack([est["x"], est["y"]]), est["floor"], marks)

    def _tracks(self, ctx: ReportContext, scored: dict | None) -> list[str]:
        """Per floor, the estimated track on the plan and map with the checkpoints."""
        _, est, _ = ctx.localisation()
        marks = scored["checkpoints"] if scored is not None else []
        parts = []
        for floor in ctx.floors():
            on = np.flatnonzero(est["floor"] == floor)
            here = [m for m in marks if m["floor"] == floor]
            if not len(on) and not here:
                continue
            on = on[::max(1, int(np.ceil(len(on) / ctx.params.max_points)))]
            fig = errors.track_figure(
                ctx.optional(ctx.occupancy_map, floor), ctx.optional(ctx.plan, floor),
                np.column_stack([est["x"][on], est["y"][on]]), est["p"][on] if "p" in est else None, here,
                f"estimated track, {ctx.floor_name(floor)}")
            parts.append(ctx.png(fig, f"estimated track, {ctx.floor_name(floor)}"))
        return parts


def checkpoint_table(scored: dict) -> str:
    """The checkpoints with the estimate that scored each and its error."""
    rows = "".join(
        f"<tr><td>{m['t']:.1f}</td><td>{m['floor']}</td><td>{m['x']:.2f}, {m['y']:.2f}</td>"
        + (f"<td>{m['est_x']:.2f}, {m['est_y']:.2f}</td><td>{m['est_floor']}</td><td>{m['dt']:+.2f}</td>"
           f"<td>{m['error']:.2f}</td></tr>" if m["error"] is not None else
           '<td colspan="4">no estimate within reach in time</td></tr>')
        for m in scored["checkpoints"])
    return ('<details open><summary>checkpoints: '
            f"{scored['n']} of {len(scored['checkpoints'])} scored, floor right at {scored['floor_hits']}</summary>"
            '<table class="data"><tr><th>t (s)</th><th>floor</th><th>marked (m)</th><th>estimate (m)</th>'
            f"<th>est. floor</th><th>dt (s)</th><th>error (m)</th></tr>{rows}</table></details>")


class StreamsSection(SectionPlugin, name="streams", title="Streams and drops", order=60):
    """Stream rates over the session and the dropped data the recorder accounted."""

    @dataclass
    class Params(BaseParams):
        bin_s: float = param(5.0, "width of the rate bins (s)", gt=0)

    def render(self, ctx: ReportContext) -> Section | None:
        if ctx.kind == "model":
            return None  # a model dir has no streams
        times = {n: t for n, t in ctx.stream_times().items() if len(t)}
        if not times:
            raise MissingArtefact("streams/ (no stream with samples)")
        drops = ctx.optional(ctx.drops)
        fig = streams.streams_figure(times, drops if drops and len(drops["t"]) else None,
                                     ctx.params.bin_s, "stream rates")
        parts = [ctx.png(fig, "stream rates and drops")]
        if drops is None:
            parts.append('<p class="hint">no <code>streams/drops.csv</code>: no losses recorded '
                         "(or the session was not recorded by h4lo).</p>")
        elif len(drops["t"]):
            keys = np.char.add(np.char.add(drops["stream"].astype(str), " / "), drops["kind"].astype(str))
            names, inverse = np.unique(keys, return_inverse=True)
            totals = np.bincount(inverse, weights=drops["count"])
            events = np.bincount(inverse)
            rows = "".join(f"<tr><td>{html.escape(n)}</td><td>{int(e)}</td><td>{int(c)}</td></tr>"
                           for n, e, c in zip(names, events, totals))
            parts.append('<table class="data"><tr><th>stream / kind</th><th>events</th>'
                         f"<th>lost</th></tr>{rows}</table>")
        else:
            parts.append("<p>No drops recorded.</p>")
        return self.section("".join(parts))


class LandmarksSection(SectionPlugin, name="landmarks", title="ActionSLAM landmarks", order=70):
    """ActionSLAM landmarks with their uncertainty ellipses (only for ActionSLAM runs)."""

    def render(self, ctx: ReportContext) -> Section | None:
        if not ctx.has("derived/poses/landmarks.json"):
            return None
        marks = ctx.landmarks()
        steps = ctx.optional(ctx.steps)
        parts = [f"<p>{len(marks['id'])} landmarks.</p>"]
        for floor in np.unique(marks["floor"]).astype(int):
            pick = marks["floor"] == floor
            sub = {k: v[pick] for k, v in marks.items()}
            path = None
            if steps is not None:
                on = steps["floor"] == floor
                path = np.column_stack([steps["x"][on], steps["y"][on]])
            fig = landmarks.landmarks_figure(sub, path, f"landmarks, {ctx.floor_name(floor)}")
            parts.append(ctx.png(fig, f"landmarks, {ctx.floor_name(floor)}"))
        return self.section("".join(parts))


__all__ = [
    "CoverageSection", "LandmarksSection", "LocalisationSection", "MapSection",
    "PoseGraphSection", "RadioMapSection", "StatesSection", "StreamsSection",
]
