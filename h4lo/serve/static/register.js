// Registration: click map <-> plan point pairs (the fit and its RMS live), or drag / rotate the map
// over the plan, or start from map matching to a registered session. Saving writes [frame] through
// the same library function as `h4lo frame --points` (or `--transform`).
/* global L */
import { get, post, sessionUrl, status } from "./api.js";
import { fmt, h } from "./dom.js";
import * as lay from "./layers.js";
import { floorOf } from "./session.js";

// Residual (m) of each [map x, map y, plan x, plan y] pair under the placement `pose`, and their RMS.
export function pairResiduals(pose, pairs) {
  const r = pairs.map((p) => { const q = lay.apply(pose, [p[0], p[1]]); return Math.hypot(q[0] - p[2], q[1] - p[3]); });
  return { residuals_m: r, rms_m: r.length ? Math.sqrt(r.reduce((a, v) => a + v * v, 0) / r.length) : null };
}

export function registerPanel(ctx) {
  // fit: the least-squares fit of the pairs (server); dragged: the placement was moved by hand since
  const st = ctx.reg || (ctx.reg = { pairs: [], pending: null, fit: null, dragged: false });
  ctx.candidate = ctx.candidate || ctx.data.frame_pose.slice();
  openSessionMap(ctx);
  const table = h("table.data#pairs");
  const fitBox = h("div#fit.fit");
  const refitButton = h("button#refit", { onclick: () => refit() }, "Fit the pairs again");
  const reference = h("input#reference", { type: "text", placeholder: "building frame name",
    value: (ctx.data.frame && ctx.data.frame.reference) || "" });

  // The residuals shown: the fit's, or live under the dragged placement.
  const shown = () => (st.dragged && st.pairs.length ? pairResiduals(ctx.candidate, st.pairs) : st.fit);

  function render() {
    const res = shown();
    refitButton.disabled = st.pairs.length < 2;
    table.replaceChildren(h("tr", {}, ["#", "map x", "map y", "plan x", "plan y", "residual", ""].map((t) => h("th", {}, t))),
      ...st.pairs.map((p, i) => h("tr", {}, h("td", {}, i + 1), ...p.map((v) => h("td", {}, v.toFixed(3))),
        h("td.residual", {}, res ? fmt(res.residuals_m[i], 3) : "–"),
        h("td", {}, h("button.small", { onclick: () => { st.pairs.splice(i, 1); refit(); } }, "×")))));
    if (st.pending) table.append(h("tr", {}, h("td", {}, st.pairs.length + 1), h("td", {}, st.pending[0].toFixed(3)),
      h("td", {}, st.pending[1].toFixed(3)), h("td", { colspan: 4 }, "now click the same point on the plan")));
    renderFit();
    markers();
  }

  function renderFit() {
    const res = shown(), C = ctx.candidate;
    if (st.dragged) {
      fitBox.replaceChildren(h("div", {}, `placement (moved by hand): x ${fmt(C[0], 3)} m, y ${fmt(C[1], 3)} m, yaw ${fmt(C[2] * 180 / Math.PI, 2)}°`,
        res ? [", ", h("strong#rms", {}, `RMS ${fmt(res.rms_m, 3)} m`), ` over ${st.pairs.length} pair(s)`] : null));
    } else if (st.fit) {
      fitBox.replaceChildren(h("div", {}, `fit: x ${fmt(st.fit.x, 3)} m, y ${fmt(st.fit.y, 3)} m, yaw ${fmt(st.fit.yaw_deg, 2)}°, `,
        h("strong#rms", {}, `RMS ${fmt(st.fit.rms_m, 3)} m`)));
    } else {
      fitBox.replaceChildren(h("span.hint", {}, "two pairs or more give a fit"));
    }
  }

  // While the map is dragged: the RMS, the residual column and the pairs' map points on the plan follow the mouse.
  st.live = () => {
    const res = shown();
    renderFit();
    if (res) table.querySelectorAll("td.residual").forEach((td, i) => { td.textContent = fmt(res.residuals_m[i], 3); });
    st.pairs.forEach((p, i) => {
      const q = lay.apply(ctx.candidate, [p[0], p[1]]);
      if (st.lines && st.lines[i]) st.lines[i].setLatLngs([lay.ll(q[0], q[1]), lay.ll(p[2], p[3])]);
    });
  };

  async function refit() {
    st.fit = null;
    if (st.pairs.length >= 2) {
      st.fit = await post("/api/fit", { pairs: st.pairs });
      ctx.candidate = [st.fit.x, st.fit.y, st.fit.yaw_deg * Math.PI / 180];
      if (st.dragged) status("placement: the fit of the pairs");
      st.dragged = false;
    }
    render();
    ctx.redraw();
  }

  function markers() {
    const onPlan = L.layerGroup(), onMap = L.layerGroup();
    st.lines = st.pairs.map((p, i) => {
      L.circleMarker(lay.ll(p[2], p[3]), { radius: 5, color: "#e377c2" }).bindTooltip(String(i + 1), { permanent: true }).addTo(onPlan);
      L.circleMarker(lay.ll(p[0], p[1]), { radius: 5, color: "#e377c2" }).bindTooltip(String(i + 1), { permanent: true }).addTo(onMap);
      const q = lay.apply(ctx.candidate, [p[0], p[1]]);  // where the pair's map point lies under the placement
      return L.polyline([lay.ll(q[0], q[1]), lay.ll(p[2], p[3])], { color: "#d62728", weight: 2, className: "pair-residual" }).addTo(onPlan);
    });
    if (st.pending) L.circleMarker(lay.ll(st.pending[0], st.pending[1]), { radius: 6, color: "#ff7f0e" }).addTo(onMap);
    ctx.extra = onPlan;
    if (ctx.smapMarks) ctx.smapMarks.remove();
    ctx.smapMarks = onMap.addTo(ctx.smap);
  }

  ctx.tool = (latlng, where) => {
    const p = lay.xy(latlng);
    if (where === "session") { st.pending = p; render(); return; }
    if (!st.pending) { status("click the point on the session map (left) first"); return; }
    st.pairs.push([st.pending[0], st.pending[1], p[0], p[1]]);
    st.pending = null;
    refit();
  };

  const save = async () => {
    const body = st.pairs.length >= 2 && !st.dragged ? { pairs: st.pairs, reference: reference.value }
      : { transform: [ctx.candidate[0], ctx.candidate[1], ctx.candidate[2] * 180 / Math.PI], reference: reference.value };
    const out = await post(sessionUrl(ctx.sid, "frame"), body);
    status(`saved [frame] by ${out.method}: x ${fmt(out.x, 3)}, y ${fmt(out.y, 3)}, yaw ${fmt(out.yaw_deg, 2)}°`);
    ctx.reg = null;
    await ctx.reload();
  };

  const matchSelect = h("select#match-to", {}, h("option", { value: "" }, "— a registered session —"));
  get("/api/workspace").then((ws) => ws.sessions.filter((s) => s.frame && s.id !== ctx.sid)
    .forEach((s) => matchSelect.append(h("option", { value: s.id }, `${s.name} (${s.frame})`))));
  const match = async () => {
    if (!matchSelect.value) return;
    status("matching maps…");
    const m = await post(sessionUrl(ctx.sid, "match"), { to: matchSelect.value });
    ctx.candidate = [m.x, m.y, m.yaw_deg * Math.PI / 180];
    reference.value = m.reference;
    st.pairs = []; st.fit = null; st.dragged = false; render(); ctx.redraw();
    status(`map matching: score ${m.score} (runner-up ${m.runner_up})${m.warning ? ` — ${m.warning}` : ""}; drag to refine, then save`);
  };

  const dragToggle = h("input#drag", { type: "checkbox", onchange: (e) => dragMode(ctx, e.target.checked, render) });
  render();
  return h("div", {},
    h("h2", {}, "Register to the plan"),
    h("p.hint", {}, "Click a point on the session map (left), then the same point on the plan (right). Three pairs or more; the fit and RMS update as you go, and follow the map while you drag it."),
    table, fitBox,
    h("label.check", {}, dragToggle, " move the map with the mouse (drag: move, shift+drag: rotate)"),
    h("div.row", {}, refitButton),
    h("div.row", {}, h("label", {}, "frame ", reference)),
    h("div.row", {}, h("button#save-frame", { onclick: save }, "Save [frame]"),
      h("button", { onclick: () => { st.pairs = []; st.pending = null; st.fit = null; st.dragged = false; ctx.candidate = ctx.data.frame_pose.slice(); render(); ctx.redraw(); } }, "Reset")),
    h("h3", {}, "First guess by map matching"), h("div.row", {}, matchSelect, h("button", { onclick: match }, "Match")),
  );
}

function openSessionMap(ctx) {
  ctx.splitEl.classList.remove("hidden");
  if (!ctx.smap) {
    ctx.smap = lay.newMap(ctx.splitEl);
    ctx.smap.on("click", (e) => { if (ctx.tool) ctx.tool(e.latlng, "session"); });
  }
  if (ctx.smapLayer) ctx.smapLayer.remove();
  const floor = floorOf(ctx), d = ctx.data;
  const group = L.layerGroup().addTo(ctx.smap);
  if (floor.map) new lay.PosedImage(`${sessionUrl(ctx.sid, `map/${floor.index}.png`)}?v=${floor.map.version}`, floor.map, [0, 0, 0], 1).addTo(group);
  if (d.path) {
    // the page's path is in the building frame: take the saved frame back off
    const F = d.frame_pose, c = Math.cos(-F[2]), s = Math.sin(-F[2]);
    const pts = d.path.x.map((x, i) => { const dx = x - F[0], dy = d.path.y[i] - F[1]; return lay.ll(c * dx - s * dy, s * dx + c * dy); });
    L.polyline(pts, { color: "#1f77b4", weight: 1.5, opacity: 0.6, interactive: false }).addTo(group);
  }
  ctx.smapLayer = group;
  ctx.smap.invalidateSize();
  if (floor.map) {
    const m = floor.map;
    ctx.smap.fitBounds([lay.ll(m.origin[0], m.origin[1]), lay.ll(m.origin[0] + m.width * m.resolution, m.origin[1] + m.height * m.resolution)]);
  }
}

// Drag (translate) or shift+drag (rotate about the view centre) the map's candidate placement; the
// pairs stay, their residuals and RMS under the placement follow the mouse.
function dragMode(ctx, on, render) {
  const map = ctx.map, el = map.getContainer();
  if (ctx.dragOff) { ctx.dragOff(); ctx.dragOff = null; }
  if (!on) { map.dragging.enable(); return; }
  map.dragging.disable();
  let start = null;
  const down = (e) => {
    start = { p: lay.xy(map.mouseEventToLatLng(e)), pose: ctx.candidate.slice(), shift: e.shiftKey };
    e.preventDefault();
  };
  const moveTo = (e) => {
    if (!start) return;
    const p = lay.xy(map.mouseEventToLatLng(e));
    if (start.shift) {
      const c = lay.xy(map.getCenter());
      const a = Math.atan2(p[1] - c[1], p[0] - c[0]) - Math.atan2(start.p[1] - c[1], start.p[0] - c[0]);
      const q = [start.pose[0] - c[0], start.pose[1] - c[1]];
      ctx.candidate = [c[0] + Math.cos(a) * q[0] - Math.sin(a) * q[1], c[1] + Math.sin(a) * q[0] + Math.cos(a) * q[1], start.pose[2] + a];
    } else {
      ctx.candidate = [start.pose[0] + p[0] - start.p[0], start.pose[1] + p[1] - start.p[1], start.pose[2]];
    }
    ctx.reg.dragged = true;
    if (ctx.mapImage) ctx.mapImage.setPose(ctx.candidate);
    ctx.reg.live();
  };
  const up = () => {
    if (!start) return;
    start = null;
    render(); ctx.redraw();
    status(`placement: x ${fmt(ctx.candidate[0], 3)} m, y ${fmt(ctx.candidate[1], 3)} m, yaw ${fmt(ctx.candidate[2] * 180 / Math.PI, 2)}° (save to keep)`);
  };
  el.addEventListener("mousedown", down); window.addEventListener("mousemove", moveTo); window.addEventListener("mouseup", up);
  ctx.dragOff = () => { el.removeEventListener("mousedown", down); window.removeEventListener("mousemove", moveTo); window.removeEventListener("mouseup", up); };
}
