// Small DOM helpers: h("tag.class", {attributes}, children...) and text formatting.
export function h(spec, attrs, ...children) {
  const [head, id] = spec.split("#");
  const [tag, ...classes] = head.split(".");
  const [idName, ...more] = (id || "").split(".");
  const el = document.createElement(tag || "div");
  if (idName) el.id = idName;
  if (classes.length || more.length) el.className = classes.concat(more).join(" ");
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on")) el.addEventListener(k.slice(2), v);
    else if (k === "text") el.textContent = v;
    else el.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children.flat()) if (c !== null && c !== undefined) el.append(c instanceof Node ? c : String(c));
  return el;
}

export function fmt(v, digits = 2) {
  return v === null || v === undefined || Number.isNaN(v) ? "–" : Number(v).toFixed(digits);
}
