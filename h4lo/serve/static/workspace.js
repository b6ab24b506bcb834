// The workspace page: sessions (check result, stages up to date, frame, floors) and models.
import { get } from "./api.js";
import { h } from "./dom.js";

export async function showWorkspace(view) {
  const ws = await get("/api/workspace");
  document.getElementById("crumb").textContent = ws.workspace;
  const rows = ws.sessions.map((s) => h("tr", {},
    h("td", {}, h("a", { href: `/s/${s.id}`, class: "session-link" }, s.name), h("div.hint", {}, s.id)),
    h("td", {}, (s.problems || []).length ? h("span.bad", { title: s.problems.join("\n") }, `${s.problems.length} problem(s)`) : h("span.good", {}, "ok")),
    h("td", {}, (s.stages || []).map((st) => h(`span.stage.${st.status.replace(/ /g, "-")}`, { title: `${st.plugin || ""} ${st.detail || ""}` }, `${st.stage}: ${st.status}`))),
    h("td", {}, s.frame || h("span.hint", {}, "not registered")),
    h("td", {}, (s.floors || []).map((f) => `${f.index} ${f.name}${f.plan ? " (plan)" : ""}`).join(", "))));
  const models = ws.models.map((m) => h("tr", {}, h("td", {}, m.name, h("div.hint", {}, m.id)), h("td", {}, m.plugin || "–"),
    h("td", {}, m.states_plugin || "–"), h("td", {}, Object.entries(m.figures || {}).map(([k, v]) => `${k} ${v}`).join(", ")),
    h("td", {}, (m.sessions || []).length)));
  view.replaceChildren(h("section.page", {},
    h("h1", {}, "Sessions"),
    ws.sessions.length ? h("table.data", { id: "sessions" }, h("tr", {}, ["session", "check", "stages", "frame", "floors"].map((t) => h("th", {}, t))), rows)
      : h("p.hint", {}, "No session in this folder (a session is a folder with session.toml)."),
    h("h1", {}, "Models"),
    ws.models.length ? h("table.data", { id: "models" }, h("tr", {}, ["model", "plugin", "states", "figures", "sessions"].map((t) => h("th", {}, t))), models)
      : h("p.hint", {}, "No model yet ('h4lo train')."),
  ));
}
