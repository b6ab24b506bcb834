// Leaflet on plans: CRS.Simple with 1 unit = 1 m, latlng = [y, x]; a canvas layer for an image under
// a rigid transform (the occupancy map laid into the building frame); the session's vector layers.
/* global L */

export const ll = (x, y) => L.latLng(y, x);
export const xy = (latlng) => [latlng.lng, latlng.lat];

export function newMap(element, options) {
  return L.map(element, Object.assign({
    crs: L.CRS.Simple, minZoom: -4, maxZoom: 9, zoomSnap: 0.25, zoomDelta: 0.5, zoomAnimation: false,
    attributionControl: false, boxZoom: false,
  }, options || {}));
}

// Compose (x, y, yaw) poses: a ⊕ b, and apply to a point.
export function apply(pose, p) {
  const c = Math.cos(pose[2]), s = Math.sin(pose[2]);
  return [pose[0] + c * p[0] - s * p[1], pose[1] + s * p[0] + c * p[1]];
}

// An image whose pixel (u, v) lies at session point origin + res * (u, H - v), drawn under `pose`.
export const PosedImage = L.Layer.extend({
  initialize(url, meta, pose, opacity) {
    this._meta = meta; this._pose = pose; this._opacity = opacity ?? 1;
    this.drawn = new Promise((resolve) => { this._drawn = resolve; });  // the image's first drawing (or its failure)
    this._img = new Image(); this._img.onload = () => this._draw(); this._img.onerror = () => this._drawn(false);
    this._img.src = url;
  },
  onAdd(map) {
    this._canvas = L.DomUtil.create("canvas", "posed-image leaflet-zoom-hide");
    map.getPanes().overlayPane.appendChild(this._canvas);
    map.on("moveend zoomend resize viewreset", this._draw, this);
    this._draw();
  },
  onRemove(map) { map.off("moveend zoomend resize viewreset", this._draw, this); this._canvas.remove(); },
  setPose(pose) { this._pose = pose; this._draw(); return this; },
  setOpacity(o) { this._opacity = o; this._draw(); return this; },
  _draw() {
    const map = this._map;
    if (!map || !this._img.complete || !this._img.naturalWidth) return;
    const size = map.getSize(), topLeft = map.containerPointToLayerPoint([0, 0]);
    L.DomUtil.setPosition(this._canvas, topLeft);
    this._canvas.width = size.x; this._canvas.height = size.y;
    const m = this._meta, W = m.width, H = m.height;
    const world = (u, v) => apply(this._pose, [m.origin[0] + u * m.resolution, m.origin[1] + (H - v) * m.resolution]);
    const px = (p) => map.latLngToContainerPoint(ll(p[0], p[1]));
    const c0 = px(world(0, 0)), c1 = px(world(W, 0)), c2 = px(world(0, H));
    const ctx = this._canvas.getContext("2d");
    ctx.setTransform(1, 0, 0, 1, 0, 0); ctx.clearRect(0, 0, size.x, size.y);
    ctx.globalAlpha = this._opacity; ctx.imageSmoothingEnabled = false;
    ctx.setTransform((c1.x - c0.x) / W, (c1.y - c0.y) / W, (c2.x - c0.x) / H, (c2.y - c0.y) / H, c0.x, c0.y);
    ctx.drawImage(this._img, 0, 0);
    this._drawn(true);
  },
});

export function planLayer(sid, floor, sessionUrl) {
  const group = L.layerGroup();
  if (floor.plan && floor.plan_extent) {
    const [x0, y0, x1, y1] = floor.plan_extent;
    L.imageOverlay(`${sessionUrl(sid, `planfile/${floor.index}/image`)}?v=${encodeURIComponent(floor.plan_extent.join(","))}`,
      [ll(x0, y0), ll(x1, y1)], { className: "plan-image", interactive: false }).addTo(group);
  }
  if (floor.geojson) {
    fetch(sessionUrl(sid, `planfile/${floor.index}/geojson`)).then((r) => r.json()).then((doc) => {
      L.geoJSON(doc, { coordsToLatLng: (c) => ll(c[0], c[1]), style: { color: "#555", weight: 1.5, fill: false },
        interactive: false }).addTo(group);
    });
  }
  return group;
}

export function pathLayer(path, floor) {
  const pts = [];
  for (let i = 0; i < path.x.length; i++) if (path.floor[i] === floor) pts.push(ll(path.x[i], path.y[i]));
  return L.polyline(pts, { color: "#1f77b4", weight: 2, opacity: 0.8, interactive: false, className: "path-line" });
}

export function statesLayer(states, floor, onClick) {
  const group = L.layerGroup();
  for (const s of states.states) {
    if (s.floor !== floor) continue;
    const r = s.size / 2;
    const rect = L.rectangle([ll(s.x - r, s.y - r), ll(s.x + r, s.y + r)], {
      color: s.kind === "fill" ? "#999" : "#d62728", weight: 1, fillOpacity: s.room ? 0.35 : 0.15,
      fillColor: s.room ? "#2ca02c" : "#d62728", className: `state state-${s.id}`,
    });
    rect.bindTooltip(`state ${s.id}${s.room ? ` · ${s.room}` : ""} · ${s.n_samples} samples`);
    rect.on("click", (e) => { L.DomEvent.stopPropagation(e); onClick(s); });
    rect.addTo(group);
  }
  return group;
}

export function loopsLayer(loops, onClick) {
  const group = L.layerGroup();
  for (const lp of loops.loops) {
    const line = L.polyline([ll(lp.x_from, lp.y_from), ll(lp.x_to, lp.y_to)], {
      color: lp.kind === "loop" ? "#9467bd" : "#bbb", weight: 2, dashArray: lp.kind === "loop" ? null : "4 4",
      className: `loop loop-${lp.index}`,
    });
    line.bindTooltip(`loop ${lp.index}: score ${lp.score ?? "–"}, residual ${lp.residual_m.toFixed(3)} m`);
    line.on("click", (e) => { L.DomEvent.stopPropagation(e); onClick(lp); });
    line.addTo(group);
  }
  return group;
}

export function roomsLayer(rooms, floor) {
  const group = L.layerGroup();
  for (const r of rooms) {
    if (r.floor !== floor) continue;
    L.polygon(r.polygon.map((p) => ll(p[0], p[1])), { color: "#2ca02c", weight: 2, fillOpacity: 0.08, interactive: false })
      .bindTooltip(r.name, { permanent: true, direction: "center", className: "room-label" }).addTo(group);
  }
  return group;
}

export function trackLayer(loc, floor) {
  const group = L.layerGroup();
  for (let i = 0; i < loc.x.length; i++) {
    if (loc.floor[i] !== floor) continue;
    const p = loc.p[i];
    L.circleMarker(ll(loc.x[i], loc.y[i]), { radius: 3, weight: 0, fillOpacity: 0.25 + 0.6 * p,
      fillColor: `hsl(${Math.round(120 * p)}, 80%, 40%)`, interactive: false }).addTo(group);
  }
  return group;
}

// RSS coverage of one access point: a square per cell, colour by mean RSS (-100 .. -40 dBm).
export function coverageLayer(cov, floor) {
  const group = L.layerGroup();
  for (const c of cov.cells) {
    if (c.floor !== floor) continue;
    const f = Math.max(0, Math.min(1, (c.rssi + 100) / 60));
    L.rectangle([ll(c.x, c.y), ll(c.x + cov.cell, c.y + cov.cell)], { weight: 0, fillOpacity: 0.55,
      fillColor: `hsl(${Math.round(240 * (1 - f))}, 80%, 50%)`, interactive: true })
      .bindTooltip(`${cov.ap}: ${c.rssi} dBm (${c.n})`).addTo(group);
  }
  return group;
}
