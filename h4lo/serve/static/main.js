// The workbench's router: "/" is the workspace, "/s/<session path>" a session.
import { showWorkspace } from "./workspace.js";
import { showSession } from "./session.js";
import { status } from "./api.js";

const path = decodeURIComponent(location.pathname);
const view = document.getElementById("view");
const start = path.startsWith("/s/") ? showSession(view, path.slice(3)) : showWorkspace(view);
start.then(() => { performance.mark("h4lo-ready"); document.body.dataset.ready = "1"; })
  .catch((e) => { status(e.message, true); document.body.dataset.ready = "error"; });
