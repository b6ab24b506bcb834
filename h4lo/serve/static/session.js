// The session page: the map in the building frame with its layers, and the panels of the actions.
/* global L */
import { follow, get, post, sessionUrl, status } from "./api.js";
import { fmt, h } from "./dom.js";
import * as lay from "./layers.js";
import { registerPanel } from "./register.js";
import { checkpointsPanel, loopsPanel, planPanel, roomsPanel, runPanel, statesPanel, streamsPanel } from "./panels.js";

const TABS = [
  ["layers", "Layers"], ["plan", "Floors & plan"], ["register", "Register"], ["rooms", "Rooms"],
  ["states", "States"], ["loops", "Loops"], ["run", "Run"], ["checkpoints", "Localisation"], ["streams", "Streams"],
];

// `first`: the promise of the session's data when the page asked for it already.
export async function showSession(view, sid, first) {
  const ctx = {
    sid, data: null, floor: 0, tool: null, tab: "layers", shown: { map: true, plan: true, path: true, states: true,
      loops: false, rooms: true, track: false, coverage: false }, ap: null, candidate: null, overlays: L.layerGroup(),
  };
  window.h4lo = ctx;  // for the browser tests and the curious
  const mapEl = h("div#map.map");
  const side = h("aside.side");
  const floorSelect = h("select#floor", { onchange: () => { ctx.floor = Number(floorSelect.value); draw(ctx); } });
  const tabs = h("nav.tabs", {}, TABS.map(([key, label]) => h("button", { "data-tab": key, onclick: () => openTab(ctx, key) }, label)));
  ctx.panel = h("div.panel");
  ctx.jobBox = h("div#job.job.hidden");  // outside the panel: a run's outcome stays when the page reloads its data
  side.append(h("div.floorbar", {}, h("label", {}, "Floor ", floorSelect)), tabs, ctx.panel, ctx.jobBox);
  ctx.splitEl = h("div#session-map.map.hidden");
  view.replaceChildren(h("div.workbench", {}, side, h("div.maps", {}, ctx.splitEl, mapEl)));
  ctx.map = lay.newMap(mapEl);
  ctx.map.on("click", (e) => { if (ctx.tool) ctx.tool(e.latlng, "plan"); });
  ctx.overlays.addTo(ctx.map);
  ctx.floorSelect = floorSelect;
  ctx.reload = () => reload(ctx);
  ctx.redraw = () => draw(ctx);
  ctx.openTab = (key) => openTab(ctx, key);
  ctx.runJob = (stage, label) => runJob(ctx, stage, label);
  await reload(ctx, first);
  ctx.map.invalidateSize();
  fitView(ctx);
  if (ctx.mapImage) await ctx.mapImage.drawn;  // the page is ready when every layer is drawn
}

// The session's data again (or `data`, its promise), drawn with the open tab's panel.
async function reload(ctx, data) {
  ctx.data = await (data || get(sessionUrl(ctx.sid, "view")));
  const d = ctx.data;
  if (ctx.shown.track && d.localisation_stage) await need(ctx, "localisation");
  if (ctx.shown.loops && d.has_graph) await need(ctx, "loops");
  document.getElementById("crumb").replaceChildren(h("span", {}, " / ", d.name,
    d.frame ? h("span.hint", {}, ` · frame ${d.frame.reference} (${d.frame.method})`) : h("span.hint", {}, " · not registered"),
    h("a.report", { href: sessionUrl(ctx.sid, "report"), target: "_blank" }, "report")));
  if (d.frame_stale) status(d.frame_stale, true);
  ctx.floorSelect.replaceChildren(...d.floors.map((f) => h("option", { value: f.index }, `${f.index} · ${f.name}`)));
  if (!d.floors.some((f) => f.index === ctx.floor)) ctx.floor = d.floors[0].index;
  ctx.floorSelect.value = ctx.floor;
  await openTab(ctx, ctx.tab);
}

// The parts of the page's data fetched when first shown (the streams' health, the loop closures, the
// localisation and its checkpoints), so the map is drawn without waiting for them; a reload forgets them.
const LAZY = {
  streams: (d, r) => { d.streams = r; },
  loops: (d, r) => { d.loops = r; },
  localisation: (d, r) => { d.localisation = r.localisation; d.checkpoints = r.checkpoints; },
};

async function need(ctx, part) {
  const d = ctx.data;
  if (part in d) return;
  if (part === "loops" && !d.has_graph) { d.loops = null; return; }
  LAZY[part](d, await get(sessionUrl(ctx.sid, part)));
}

export function floorOf(ctx) {
  return ctx.data.floors.find((f) => f.index === ctx.floor);
}

// The transform that takes the page's building frame (the saved [frame]) to the candidate one while registering.
function delta(ctx) {
  if (!ctx.candidate) return null;
  const F = ctx.data.frame_pose, C = ctx.candidate;
  const yaw = C[2] - F[2];
  const c = Math.cos(yaw), s = Math.sin(yaw);
  return [C[0] - (c * F[0] - s * F[1]), C[1] - (s * F[0] + c * F[1]), yaw];
}

function draw(ctx) {
  const { data: d, shown } = ctx;
  ctx.overlays.clearLayers();
  const floor = floorOf(ctx);
  const move = delta(ctx);
  if (shown.plan) lay.planLayer(ctx.sid, floor, sessionUrl).addTo(ctx.overlays);
  if (shown.map && floor.map) {
    ctx.mapImage = new lay.PosedImage(`${sessionUrl(ctx.sid, `map/${floor.index}.png`)}?v=${floor.map.version}`, floor.map,
      ctx.candidate || d.frame_pose, 0.9).addTo(ctx.overlays);
  }
  if (shown.coverage && ctx.coverage) lay.coverageLayer(ctx.coverage, ctx.floor).addTo(ctx.overlays);
  if (shown.rooms) lay.roomsLayer(d.rooms, ctx.floor).addTo(ctx.overlays);
  if (shown.path && d.path) {
    const path = move ? moved(d.path, move) : d.path;
    lay.pathLayer(path, ctx.floor).addTo(ctx.overlays);
  }
  if (shown.states && d.states && !move) lay.statesLayer(d.states, ctx.floor, (s) => selectState(ctx, s)).addTo(ctx.overlays);
  if (shown.loops && d.loops && !move) lay.loopsLayer(d.loops, (lp) => selectLoop(ctx, lp)).addTo(ctx.overlays);
  if (shown.track && d.localisation) lay.trackLayer(d.localisation, ctx.floor).addTo(ctx.overlays);
  if (ctx.extra) ctx.extra.addTo(ctx.overlays);
}

function moved(path, pose) {
  const x = [], y = [];
  for (let i = 0; i < path.x.length; i++) {
    const p = lay.apply(pose, [path.x[i], path.y[i]]);
    x.push(p[0]); y.push(p[1]);
  }
  return { ...path, x, y };
}

export function fitView(ctx) {
  const d = ctx.data, floor = floorOf(ctx);
  const b = L.latLngBounds([]);
  if (d.path) for (let i = 0; i < d.path.x.length; i += 10) b.extend(lay.ll(d.path.x[i], d.path.y[i]));
  if (floor.plan_extent) { const e = floor.plan_extent; b.extend(lay.ll(e[0], e[1])); b.extend(lay.ll(e[2], e[3])); }
  if (b.isValid()) ctx.map.fitBounds(b.pad(0.05)); else ctx.map.setView([0, 0], 3);
}

const TAB_NEEDS = { streams: "streams", checkpoints: "localisation", loops: "loops" };

async function openTab(ctx, key) {
  ctx.tab = key;
  if (TAB_NEEDS[key]) {
    try { await need(ctx, TAB_NEEDS[key]); } catch (e) { status(e.message, true); return; }
    if (ctx.tab !== key) return;  // another tab was opened meanwhile
  }
  ctx.tool = null;
  ctx.extra = null;
  if (key !== "register") { ctx.candidate = null; ctx.splitEl.classList.add("hidden"); ctx.map.dragging.enable(); }
  document.querySelectorAll(".tabs button").forEach((b) => b.classList.toggle("active", b.dataset.tab === key));
  const panels = { layers: layersPanel, plan: planPanel, register: registerPanel, rooms: roomsPanel, states: statesPanel,
    loops: loopsPanel, run: runPanel, checkpoints: checkpointsPanel, streams: streamsPanel };
  ctx.panel.replaceChildren(panels[key](ctx));
  ctx.map.invalidateSize();
  draw(ctx);
}

function layersPanel(ctx) {
  const d = ctx.data;
  const toggle = (key, label, available) => h("label.check", {}, h("input", { type: "checkbox", "data-layer": key,
    checked: ctx.shown[key] && available, disabled: !available, onchange: async (e) => {
      ctx.shown[key] = e.target.checked;
      if (key === "coverage" && e.target.checked && !ctx.coverage) await loadCoverage(ctx, ctx.ap);
      if (key === "track" && e.target.checked) await need(ctx, "localisation");
      if (key === "loops" && e.target.checked) await need(ctx, "loops");
      draw(ctx);
    } }), ` ${label}`);
  const apSelect = h("select#ap", { onchange: async () => { await loadCoverage(ctx, apSelect.value); ctx.shown.coverage = true; draw(ctx); } });
  if (ctx.coverage) apSelect.replaceChildren(...ctx.coverage.aps.map((a) => h("option", { value: a, selected: a === ctx.coverage.ap }, a)));
  const floor = floorOf(ctx);
  return h("div", {},
    h("h2", {}, "Layers"),
    toggle("plan", "floor plan", Boolean(floor.plan || floor.geojson)),
    toggle("map", "occupancy map", Boolean(floor.map)),
    toggle("path", "path", Boolean(d.path)),
    toggle("states", `states (${d.states ? d.states.states.length : 0})`, Boolean(d.states)),
    toggle("loops", d.loops ? `loop closures (${d.loops.loops.length})` : "loop closures", d.has_graph),
    toggle("rooms", `rooms (${d.rooms.length})`, true),
    toggle("track", "localised track (colour = confidence)", Boolean(d.localisation_stage)),
    toggle("coverage", "RSS coverage of access point", Boolean(d.states)), d.states ? h("div", {}, apSelect) : null,
    h("p.hint", {}, "Everything is drawn in the building frame (the session's [frame]); a session not registered is its own frame."),
    h("button", { onclick: () => fitView(ctx) }, "Fit view"));
}

async function loadCoverage(ctx, ap) {
  ctx.coverage = await get(sessionUrl(ctx.sid, `coverage${ap ? `?ap=${encodeURIComponent(ap)}` : ""}`));
  ctx.ap = ctx.coverage.ap;
  const sel = document.getElementById("ap");
  if (sel) sel.replaceChildren(...ctx.coverage.aps.map((a) => h("option", { value: a, selected: a === ctx.ap }, a)));
}

function selectState(ctx, s) {
  ctx.selectedState = s;
  if (ctx.pendingMerge) { ctx.pendingMerge(s); return; }
  if (ctx.tab !== "states") openTab(ctx, "states"); else ctx.panel.replaceChildren(statesPanel(ctx));
}

function selectLoop(ctx, lp) {
  ctx.selectedLoop = lp;
  if (ctx.tab !== "loops") openTab(ctx, "loops"); else ctx.panel.replaceChildren(loopsPanel(ctx));
}

// Runs the pipeline up to `stage` (all when null) with live progress in #job; reloads when done.
async function runJob(ctx, stage, label) {
  const box = ctx.jobBox;
  box.classList.remove("hidden");
  box.replaceChildren(h("div", {}, label || `running ${stage || "the pipeline"}…`));
  const bars = {};
  const { job } = await post(sessionUrl(ctx.sid, "run"), { stage });
  const last = await follow(job, (e) => {
    if (e.kind === "progress") {
      if (!bars[e.stage]) { bars[e.stage] = h("progress", { max: 1, value: 0 }); box.append(h("div.bar", {}, `${e.stage} `, bars[e.stage])); }
      bars[e.stage].max = e.total; bars[e.stage].value = e.done;
    } else if (e.kind === "stage") {
      box.append(h("div", { class: `stage ${e.status.replace(/ /g, "-")}` }, `${e.stage}: ${e.status} ${e.plugin || ""} ${e.seconds ? `${fmt(e.seconds, 1)} s` : ""} ${e.detail || ""}`));
    }
  });
  if (last.kind === "error") { box.append(h("div.error", {}, `error: ${last.message}`)); status(`error: ${last.message}`, true); }
  else { box.append(h("div.good", { id: "job-done" }, "done")); status("run finished"); await reload(ctx); }
  return last;
}
