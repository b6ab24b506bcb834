// Requests to the workbench: every state-changing one carries the page's token (the browser adds the Origin).
const TOKEN = document.querySelector('meta[name="h4lo-token"]').content;

async function answer(response) {
  const type = response.headers.get("content-type") || "";
  const body = type.includes("json") ? await response.json() : await response.text();
  if (!response.ok) throw new Error((body && body.error) || `${response.status} ${response.statusText}`);
  return body;
}

export async function get(url) {
  return answer(await fetch(url, { headers: { "x-h4lo-token": TOKEN } }));
}

export async function post(url, data) {
  return answer(await fetch(url, {
    method: "POST",
    headers: { "content-type": "application/json", "x-h4lo-token": TOKEN },
    body: JSON.stringify(data || {}),
  }));
}

export async function put(url, file) {
  return answer(await fetch(url, {
    method: "PUT",
    headers: { "content-type": file.type || "application/octet-stream", "x-h4lo-token": TOKEN },
    body: file,
  }));
}

// Follows a pipeline job's server-sent events; onEvent gets each event, the promise ends with the last.
export function follow(job, onEvent) {
  return new Promise((resolve) => {
    const source = new EventSource(`/api/jobs/${job}/events`);
    source.onmessage = (m) => {
      const event = JSON.parse(m.data);
      onEvent(event);
      if (event.kind === "done" || event.kind === "error") { source.close(); resolve(event); }
    };
    source.onerror = () => { source.close(); resolve({ kind: "error", message: "lost the connection to the server" }); };
  });
}

export function sessionUrl(id, rest) {
  return `/api/session/${id.split("/").map(encodeURIComponent).join("/")}/${rest}`;
}

export function status(text, isError) {
  const el = document.getElementById("status");
  el.textContent = text || "";
  el.className = isError ? "error" : "";
}
