// The workbench's router: "/" is the workspace, "/s/<session path>" a session. A session's data is
// asked for first, so the server works on it while the page's modules load.
import { get, sessionUrl, status } from "./api.js";

const path = decodeURIComponent(location.pathname);
const view = document.getElementById("view");
let start;
if (path.startsWith("/s/")) {
  const sid = path.slice(3);
  const data = get(sessionUrl(sid, "view"));
  data.catch(() => {});  // awaited by the session page, which reports a failure
  start = import("./session.js").then((m) => m.showSession(view, sid, data));
} else {
  start = import("./workspace.js").then((m) => m.showWorkspace(view));
}
start.then(() => { performance.mark("h4lo-ready"); document.body.dataset.ready = "1"; })
  .catch((e) => { status(e.message, true); document.body.dataset.ready = "error"; });
