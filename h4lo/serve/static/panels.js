// The action panels: floors and plans, rooms, states, loop closures, runs, localisation, streams.
/* global L */
import { get, post, put, sessionUrl, status } from "./api.js";
import { fmt, h } from "./dom.js";
import * as lay from "./layers.js";
import { floorOf } from "./session.js";

// Collects map clicks into a polyline preview; `done(points)` when enough.
function clickTool(ctx, n, done, color) {
  const pts = [];
  const group = L.layerGroup();
  ctx.extra = group;
  ctx.redraw();
  ctx.tool = (latlng) => {
    pts.push(lay.xy(latlng));
    L.circleMarker(latlng, { radius: 4, color: color || "#ff7f0e" }).addTo(group);
    if (pts.length > 1) L.polyline(pts.map((p) => lay.ll(p[0], p[1])), { color: color || "#ff7f0e", weight: 2 }).addTo(group);
    if (n && pts.length >= n) { ctx.tool = null; done(pts); }
  };
  return { points: pts, finish: () => { ctx.tool = null; done(pts); } };
}

export function planPanel(ctx) {
  const floor = floorOf(ctx);
  const name = h("input#floor-name", { type: "text", value: floor.name });
  const height = h("input#floor-height", { type: "number", step: "0.01", value: floor.height });
  const file = h("input#plan-file", { type: "file", accept: ".png,.jpg,.jpeg,.pdf,.geojson,.json,image/png,image/jpeg,application/pdf,application/geo+json" });
  const distance = h("input#scale-distance", { type: "number", step: "0.001", min: "0", placeholder: "metres" });
  const newIndex = h("input#new-floor-index", { type: "number", step: "1", placeholder: "index" });
  const newHeight = h("input#new-floor-height", { type: "number", step: "0.01", placeholder: "height (m)" });
  const scaleInfo = h("div#scale-info.hint");
  const saveFloor = async () => {
    await post(sessionUrl(ctx.sid, "floor"), { index: floor.index, name: name.value, height: height.value });
    status(`floor ${floor.index} saved`); await ctx.reload();
  };
  const upload = async () => {
    const f = file.files[0];
    if (!f) return;
    const type = f.type || (f.name.endsWith(".geojson") ? "application/geo+json" : "");
    const blob = new Blob([await f.arrayBuffer()], { type });
    const entry = await put(sessionUrl(ctx.sid, `plan/${floor.index}`), blob);
    status(`plan stored as ${entry.geojson && f.name.match(/json$/) ? entry.geojson : entry.plan}`);
    ctx.shown.plan = true;
    await ctx.reload();
    ctx.openTab("plan");
  };
  const scale = () => {
    scaleInfo.textContent = "click two points on the plan whose distance you know";
    clickTool(ctx, 2, async (pts) => {
      const d = Number(distance.value);
      if (!(d > 0)) { scaleInfo.textContent = "type the distance (m) first, then click again"; return; }
      const entry = await post(sessionUrl(ctx.sid, `plan/${floor.index}/scale`), { p1: pts[0], p2: pts[1], distance: d });
      status(`plan scale set: extent ${entry.plan_extent.map((v) => v.toFixed(2)).join(", ")}`);
      await ctx.reload(); ctx.openTab("plan");
    });
  };
  const addFloor = async () => {
    await post(sessionUrl(ctx.sid, "floor"), { index: Number(newIndex.value), height: newHeight.value, name: `floor ${newIndex.value}` });
    await ctx.reload();
  };
  const e = floor.plan_extent;
  return h("div", {},
    h("h2", {}, `Floor ${floor.index}`),
    h("div.row", {}, h("label", {}, "name ", name)), h("div.row", {}, h("label", {}, "height (m) ", height)),
    h("button#save-floor", { onclick: saveFloor }, "Save floor"),
    h("h3", {}, "Plan"),
    h("p.hint", {}, floor.plan ? `${floor.plan}, corners (${fmt(e[0])}, ${fmt(e[1])}) – (${fmt(e[2])}, ${fmt(e[3])}) m` : "no plan image"),
    floor.geojson ? h("p.hint", {}, `outline: ${floor.geojson}`) : null,
    h("div.row", {}, file, h("button#upload-plan", { onclick: upload }, "Upload")),
    h("p.hint", {}, "PNG, JPEG, PDF (its first page) or GeoJSON in building metres."),
    h("h3", {}, "Scale"),
    h("div.row", {}, h("label", {}, "distance ", distance), h("button#set-scale", { onclick: scale, disabled: !floor.plan }, "Click two points")),
    scaleInfo,
    h("h3", {}, "Another floor"),
    h("div.row", {}, newIndex, newHeight, h("button", { onclick: addFloor }, "Add")));
}

export function roomsPanel(ctx) {
  const name = h("input#room-name", { type: "text", placeholder: "room name" });
  const info = h("div.hint#room-info", {}, "Draw: click the corners on the map, then Finish.");
  let tool = null;
  const start = () => { tool = clickTool(ctx, 0, async (pts) => {
    if (!name.value.trim()) { info.textContent = "give the room a name first"; return; }
    await post(sessionUrl(ctx.sid, "room"), { name: name.value, floor: ctx.floor, polygon: pts });
    status(`room ${name.value} saved; the states stage names states by it`);
    await ctx.reload(); ctx.openTab("rooms");
  }, "#2ca02c"); info.textContent = "click the corners…"; };
  const rows = ctx.data.rooms.filter((r) => r.floor === ctx.floor).map((r) => h("tr", {}, h("td", {}, r.name), h("td", {}, r.polygon.length),
    h("td", {}, h("button.small", { onclick: async () => { await post(sessionUrl(ctx.sid, "room"), { name: r.name, delete: true }); await ctx.reload(); } }, "delete"))));
  const named = ctx.data.states ? ctx.data.states.states.filter((s) => s.room).length : 0;
  return h("div", {},
    h("h2", {}, "Rooms and zones"),
    h("div.row", {}, name, h("button#draw-room", { onclick: start }, "Draw"), h("button#finish-room", { onclick: () => tool && tool.finish() }, "Finish")),
    info,
    h("table.data#rooms", {}, h("tr", {}, h("th", {}, "room"), h("th", {}, "corners"), h("th", {})), rows),
    h("p.hint", {}, `${named} state(s) carry a room name. States take their room when the states stage runs.`),
    h("button#run-states", { onclick: () => ctx.runJob("states", "naming the states…") }, "Run the states stage"));
}

export function statesPanel(ctx) {
  const s = ctx.selectedState;
  const box = h("div");
  const edit = async (action, values) => {
    await post(sessionUrl(ctx.sid, "state-edit"), { action, values, floor: ctx.floor });
    ctx.selectedState = null;
    await ctx.runJob("states", `${action}: running the states stage…`);
  };
  if (!ctx.data.states) return h("div", {}, h("h2", {}, "States"), h("p.hint", {}, "No states yet: run the pipeline."));
  if (!s) box.append(h("p.hint", {}, "Click a state on the map."));
  else {
    box.append(h("h3", {}, `State ${s.id}${s.room ? ` · ${s.room}` : ""}`),
      h("p", {}, `centre (${fmt(s.x)}, ${fmt(s.y)}) m, ${s.n_samples} samples, ${s.n_poses} poses, ${s.kind}`),
      h("div.row", {},
        h("button#exclude-state", { onclick: () => edit("exclude", [s.x, s.y]) }, "Exclude"),
        h("button#merge-state", { onclick: () => { status("click the state to merge into this one"); ctx.pendingMerge = (o) => { ctx.pendingMerge = null; edit("merge", [s.x, s.y, o.x, o.y]); }; } }, "Merge with…"),
        h("button#split-state", { onclick: () => { status("click two points: the line to split along"); clickTool(ctx, 2, (p) => edit("split", [s.x, s.y, Math.atan2(p[1][1] - p[0][1], p[1][0] - p[0][0]) * 180 / Math.PI])); } }, "Split…")));
    const detail = h("div#state-detail", {}, h("p.hint", {}, "loading samples…"));
    box.append(detail);
    get(sessionUrl(ctx.sid, `state/${s.id}`)).then((d) => detail.replaceChildren(
      h("p", {}, `${d.n_samples} RSS samples${d.t_first !== null ? `, ${fmt(d.t_first, 1)}–${fmt(d.t_last, 1)} s` : ""}`),
      h("table.data", {}, h("tr", {}, h("th", {}, "AP"), h("th", {}, "n"), h("th", {}, "mean dBm"), h("th", {}, "std")),
        d.per_ap.map((a) => h("tr", {}, h("td", {}, a.ap), h("td", {}, a.n), h("td", {}, fmt(a.mean, 1)), h("td", {}, fmt(a.std, 1))))),
      h("details", {}, h("summary", {}, `first ${d.samples.length} samples`), h("table.data", {},
        d.samples.map((r) => h("tr", {}, h("td", {}, fmt(r.t, 2)), h("td", {}, r.ap), h("td", {}, r.rssi))))))).catch((e) => detail.replaceChildren(h("p.error", {}, e.message)));
  }
  return h("div", {}, h("h2", {}, `States (${ctx.data.states.states.length})`), box,
    h("p.hint", {}, "Edits are kept in the session's h4lo.toml ([states] split / merge / exclude); h4lo run applies them."),
    h("button", { onclick: async () => { await post(sessionUrl(ctx.sid, "state-edit"), { action: "clear" }); await ctx.runJob("states", "clearing the edits…"); } }, "Clear all edits"));
}

export function loopsPanel(ctx) {
  ctx.shown.loops = true;
  const loops = ctx.data.loops;
  if (!loops) return h("div", {}, h("h2", {}, "Loop closures"), h("p.hint", {}, "No pose graph (graph.json) yet."));
  const sel = ctx.selectedLoop;
  if (sel) ctx.extra = L.polyline([lay.ll(sel.x_from, sel.y_from), lay.ll(sel.x_to, sel.y_to)], { color: "#ff7f0e", weight: 6, opacity: 0.8 });
  const reject = async (lp, rejected) => {
    await post(sessionUrl(ctx.sid, "loop"), { t_from: lp.t_from, t_to: lp.t_to, rejected });
    ctx.selectedLoop = null;
    await ctx.runJob("poses", `${rejected ? "rejected" : "restored"} loop ${lp.index}: re-optimising…`);
  };
  const rows = loops.loops.map((lp) => h("tr", { class: `${lp.kind}${sel && sel.index === lp.index ? " selected" : ""}`, "data-loop": lp.index },
    h("td", {}, h("a", { href: "#", onclick: (e) => { e.preventDefault(); ctx.selectedLoop = lp; ctx.openTab("loops"); ctx.map.panTo(lay.ll(lp.x_to, lp.y_to)); } }, lp.index)),
    h("td", {}, fmt(lp.t_from, 1)), h("td", {}, fmt(lp.t_to, 1)), h("td", {}, lp.score ?? "–"),
    h("td", {}, fmt(lp.residual_m, 3)), h("td", {}, fmt(lp.residual_deg, 2)), h("td", {}, lp.kind === "loop" ? "kept" : "pruned"),
    h("td", {}, h("button.small.reject", { onclick: () => reject(lp, true) }, "reject"))));
  return h("div", {},
    h("h2", {}, `Loop closures (${loops.loops.length})`),
    sel ? h("p", {}, `loop ${sel.index}: scans at ${fmt(sel.t_from, 2)} s and ${fmt(sel.t_to, 2)} s, score ${sel.score}, residual ${fmt(sel.residual_m, 3)} m`) : null,
    h("div.scroll", {}, h("table.data#loops", {}, h("tr", {}, ["#", "t submap", "t scan", "score", "res. m", "res. °", "", ""].map((t) => h("th", {}, t))), rows)),
    h("h3", {}, `Rejected (${loops.rejected.length})`),
    h("table.data#rejected", {}, loops.rejected.map((p) => h("tr", {}, h("td", {}, fmt(p[0], 2)), h("td", {}, fmt(p[1], 2)),
      h("td", {}, h("button.small", { onclick: () => reject({ t_from: p[0], t_to: p[1], index: "" }, false) }, "restore"))))),
    h("p.hint", {}, "A rejection is kept in the poses parameters of the session's h4lo.toml (rejected_loops); h4lo run reproduces it."));
}

export function runPanel(ctx) {
  const stages = ["poses", "states", "fingerprints"];
  return h("div", {},
    h("h2", {}, "Run"),
    h("div.row", {}, h("button#run-all", { onclick: () => ctx.runJob(null) }, "Run the pipeline"),
      ...stages.map((s) => h("button", { "data-stage": s, onclick: () => ctx.runJob(s) }, `up to ${s}`))),
    h("p.hint", {}, "The same as h4lo run: stages whose inputs and parameters did not change are skipped; the report is written after."));
}

export function checkpointsPanel(ctx) {
  const loc = ctx.data.localisation, cps = ctx.data.checkpoints;
  ctx.shown.track = Boolean(loc);
  const group = L.layerGroup();
  for (const c of cps.checkpoints) {
    if (c.floor !== ctx.floor) continue;
    L.circleMarker(lay.ll(c.x, c.y), { radius: 6, color: "#000", fillColor: "#ffbf00", fillOpacity: 1 }).bindTooltip(`t ${fmt(c.t, 1)} s`).addTo(group);
    if (c.est_x !== null) L.polyline([lay.ll(c.x, c.y), lay.ll(c.est_x, c.est_y)], { color: "#d62728", weight: 2 }).addTo(group);
  }
  const marker = L.circleMarker([0, 0], { radius: 8, color: "#d62728", weight: 3, fill: false });
  ctx.extra = group;
  const span = ctx.data.path ? [ctx.data.path.t[0], ctx.data.path.t[ctx.data.path.t.length - 1]] : loc ? [loc.t[0], loc.t[loc.t.length - 1]] : [0, 0];
  const time = h("input#cp-time", { type: "number", step: "0.1", value: fmt(span[0], 1) });
  const slider = h("input#cp-slider", { type: "range", min: span[0], max: span[1], step: "0.1", value: span[0],
    oninput: () => { time.value = slider.value; showAt(); } });
  time.oninput = () => { slider.value = time.value; showAt(); };
  function showAt() {
    if (!loc) return;
    const t = Number(time.value);
    let best = 0;
    for (let i = 0; i < loc.t.length; i++) if (Math.abs(loc.t[i] - t) < Math.abs(loc.t[best] - t)) best = i;
    marker.setLatLng(lay.ll(loc.x[best], loc.y[best])).addTo(group);
  }
  const mark = () => {
    status("click where the surveyor was at that time");
    ctx.tool = async (latlng) => {
      ctx.tool = null;
      const [x, y] = lay.xy(latlng);
      await post(sessionUrl(ctx.sid, "checkpoint"), { t: Number(time.value), x, y, floor: ctx.floor });
      await ctx.reload(); ctx.openTab("checkpoints");
    };
  };
  const rows = cps.checkpoints.map((c) => h("tr", {}, h("td", {}, fmt(c.t, 1)), h("td", {}, `${fmt(c.x)}, ${fmt(c.y)}`), h("td", {}, c.floor),
    h("td.error-m", {}, c.error === null ? "no estimate" : fmt(c.error)),
    h("td", {}, h("button.small", { onclick: async () => { await post(sessionUrl(ctx.sid, "checkpoint"), { t: c.t, delete: true }); await ctx.reload(); ctx.openTab("checkpoints"); } }, "×"))));
  const ev = loc && loc.evaluation;
  return h("div", {},
    h("h2", {}, "Localisation"),
    loc ? h("p", {}, `track from derived/${loc.stage}/ (${loc.t.length} estimates; colour = confidence p)`) : h("p.hint", {}, "No localisation yet (h4lo localise MODEL SESSION, or run the fingerprints stage)."),
    ev && ev.n ? h("p", {}, `against ground truth: mean ${fmt(ev.mean)} m, median ${fmt(ev.median)} m, p90 ${fmt(ev.p90)} m`) : null,
    h("h3", {}, "Checkpoints"),
    h("p.hint", {}, "Pick the time, then click where the surveyor was; the error is the estimate nearest in time against it."),
    h("div.row", {}, slider), h("div.row", {}, h("label", {}, "t (s) ", time), h("button#mark-checkpoint", { onclick: mark }, "Mark on the plan")),
    h("table.data#checkpoints", {}, h("tr", {}, ["t (s)", "x, y (m)", "floor", "error (m)", ""].map((t) => h("th", {}, t))), rows),
    cps.n ? h("p#checkpoint-stats", {}, `${cps.n} scored: mean ${fmt(cps.mean)} m, median ${fmt(cps.median)} m, max ${fmt(cps.max)} m; floor right at ${cps.floor_hits}`) : null);
}

export function streamsPanel(ctx) {
  return h("div", {}, h("h2", {}, "Streams"),
    h("table.data#streams", {}, h("tr", {}, ["stream", "kind", "samples", "span s", "rate Hz", "max gap s", "drops"].map((t) => h("th", {}, t))),
      ctx.data.streams.map((s) => h("tr", { class: s.problem ? "bad" : "" }, h("td", {}, s.name + (s.reference ? " (reference)" : "")), h("td", {}, s.kind),
        h("td", {}, s.n ?? "–"), h("td", {}, s.span_s ?? "–"), h("td", {}, s.median_rate_hz ?? "–"), h("td", {}, s.max_gap_s ?? "–"),
        h("td", { class: s.drops ? "bad" : "" }, s.drops)))),
    ctx.data.streams.filter((s) => s.problem).map((s) => h("p.error", {}, s.problem)));
}
