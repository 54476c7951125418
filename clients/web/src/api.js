// Thin client for the goalmotion HTTP API (v1). Errors are RFC 9457 problem+json: an
// ApiError carries the problem's `detail` (for people), `code` and `field` (where to show it).

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.code = problem.code || "";
    this.field = problem.field || "";
    this.errors = problem.errors || [];
    this.problem = problem;
  }
}

// The API key (servers with keys configured need one): kept in this browser's localStorage,
// sent as `Authorization: Bearer <key>` on every request, SSE and download included.
const KEY_STORAGE = "goalmotion.apiKey";
let apiKey = "";
try {
  apiKey = globalThis.localStorage?.getItem(KEY_STORAGE) || "";
} catch {
  apiKey = "";
}

export function setApiKey(key) {
  apiKey = (key || "").trim();
  try {
    if (apiKey) globalThis.localStorage?.setItem(KEY_STORAGE, apiKey);
    else globalThis.localStorage?.removeItem(KEY_STORAGE);
  } catch {
    /* private mode: the key lasts for this page */
  }
}

export const getApiKey = () => apiKey;
export const authHeaders = () => (apiKey ? { Authorization: `Bearer ${apiKey}` } : {});

async function request(method, url, { json, form, signal } = {}) {
  const init = { method, headers: { Accept: "application/json", ...authHeaders() }, signal };
  if (json !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(json);
  } else if (form !== undefined) {
    init.body = form;
  }
  let resp;
  try {
    resp = await fetch(url, init);
  } catch (err) {
    throw new ApiError(0, { detail: `The service is not reachable (${err.message}).`, code: "network" });
  }
  const text = await resp.text();
  let body = null;
  try {
    body = text ? JSON.parse(text) : null;
  } catch {
    body = null;
  }
  if (!resp.ok) {
    throw new ApiError(resp.status, body && typeof body === "object" ? body : { detail: text || resp.statusText });
  }
  return { status: resp.status, headers: resp.headers, body };
}

export const api = {
  tasks: async () => (await request("GET", "/v1/tasks")).body,
  sampleScenes: async () => (await request("GET", "/v1/sample-scenes")).body,
  useSampleScene: async (name) =>
    (await request("POST", `/v1/sample-scenes/${encodeURIComponent(name)}`)).body,
  uploadScene: async (file, upAxis = "y", scale = 1) => {
    const form = new FormData();
    form.append("file", file, file.name);
    form.append("up_axis", upAxis);
    form.append("scale", String(scale));
    return (await request("POST", "/v1/scenes", { form })).body;
  },
  getScene: async (id) => (await request("GET", `/v1/scenes/${encodeURIComponent(id)}`)).body,
  sceneMeshUrl: (scene) =>
    (scene.links && (scene.links.mesh || scene.links["mesh.glb"])) ||
    `/v1/scenes/${encodeURIComponent(scene.id)}/mesh.glb`,
  submitJob: async (body) => (await request("POST", "/v1/jobs", { json: body })).body,
  cancelJob: async (id) => (await request("POST", `/v1/jobs/${encodeURIComponent(id)}/cancel`)).body,
  getJob: async (id) => (await request("GET", `/v1/jobs/${encodeURIComponent(id)}`)).body,
  motionUrl: (id, ext, sample = 0) =>
    `/v1/jobs/${encodeURIComponent(id)}/motion.${ext}` + (sample ? `?sample=${sample}` : ""),
  motionJson: async (id, sample = 0) => (await request("GET", api.motionUrl(id, "json", sample))).body,
  eventsUrl: (id) => `/v1/jobs/${encodeURIComponent(id)}/events`,
  // A file of the API (a motion download) fetched with the key, as a Blob.
  blob: async (url) => {
    const resp = await fetch(url, { headers: authHeaders() });
    if (!resp.ok) throw await apiError(resp);
    return resp.blob();
  },
};

// The ApiError of a refused answer read by fetch: its problem+json, or its status text.
async function apiError(resp) {
  let problem;
  try {
    problem = await resp.json();
  } catch {
    problem = { detail: resp.statusText };
  }
  return new ApiError(resp.status, problem);
}

// Server-Sent Events over fetch (EventSource cannot send an Authorization header): calls
// onEvent(type, data, id) per event until the stream ends or `signal` aborts.
export async function streamEvents(url, onEvent, { signal } = {}) {
  const resp = await fetch(url, { headers: { Accept: "text/event-stream", ...authHeaders() }, signal });
  if (!resp.ok || !resp.body) throw await apiError(resp);
  const parser = sseParser(onEvent);
  const reader = resp.body.pipeThrough(new TextDecoderStream()).getReader();
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    parser.push(value);
  }
}

// The text/event-stream format (WHATWG HTML, "Parsing an event stream"), fed in chunks.
export function sseParser(onEvent) {
  let buf = "";
  let ev = { type: "", data: [], id: undefined };
  const line = (raw) => {
    const l = raw.endsWith("\r") ? raw.slice(0, -1) : raw;
    if (l === "") {
      if (ev.data.length) onEvent(ev.type || "message", ev.data.join("\n"), ev.id);
      ev = { type: "", data: [], id: ev.id };
      return;
    }
    if (l.startsWith(":")) return;
    const c = l.indexOf(":");
    const field = c < 0 ? l : l.slice(0, c);
    let value = c < 0 ? "" : l.slice(c + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    if (field === "event") ev.type = value;
    else if (field === "data") ev.data.push(value);
    else if (field === "id") ev.id = value;
  };
  return {
    push(chunk) {
      buf += chunk;
      let i;
      while ((i = buf.indexOf("\n")) >= 0) {
        line(buf.slice(0, i));
        buf = buf.slice(i + 1);
      }
    },
  };
}

// The service's task table and progress stages (GET /v1/tasks) in the shapes the page uses:
// `tasks` as served, `goals` (task -> the joints its goals may name), `joints` (every key joint,
// in table order) and `spans` (stage -> [start, end] of the overall progress).
export function taskCatalog(body) {
  const tasks = Array.isArray(body?.tasks) ? body.tasks : [];
  return {
    tasks,
    goals: Object.fromEntries(tasks.map((t) => [t.name, t.goal_joints || []])),
    frames: Object.fromEntries(tasks.map((t) => [t.name, t.goal_frames || "last"])),
    joints: [...new Set(tasks.flatMap((t) => t.key_joints || []))],
    spans: body?.stage_spans || {},
  };
}

// The overall fraction (0..1) of a progress event or a job's `progress`: its own `fraction`,
// else step / total placed in its stage's span; null when neither says.
// The goals a task needs, one slot each: `first_and_last` tasks (climb) have every goal joint
// at frame 0 ("start") and at the last frame ("end"); the others one per goal joint, whose
// frame is the last unless set (`any`: any frame, set on a slider).
export function goalSlots(catalog, task) {
  const joints = catalog.goals[task] || [];
  if (catalog.frames?.[task] === "first_and_last") {
    return [
      ...joints.map((j) => ({ key: `${j}@start`, joint: j, frame: 0, phase: "start" })),
      ...joints.map((j) => ({ key: `${j}@end`, joint: j, frame: null, phase: "end" })),
    ];
  }
  return joints.map((j) => ({ key: j, joint: j, frame: null, phase: null }));
}

// Whether a task's request has a start (climb's is solved from its frame-0 goals).
export function needsStart(catalog, task) {
  return catalog.frames?.[task] !== "first_and_last";
}

export function progressFraction(data, spans) {
  if (typeof data.fraction === "number") return data.fraction;
  if (typeof data.progress === "number") return data.progress;
  const span = spans?.[data.stage];
  if (span && data.total) {
    const [a, b] = span;
    return a + ((b - a) * (data.step || 0)) / data.total;
  }
  return null;
}

// Where in the form an API error belongs: problem `field` / `errors[].loc` -> a UI key
// (`scene`, `task`, `start`, `goals.<i>`, `frames`, `samples`, `seed`, `body`, `general`).
export function errorTargets(err) {
  const paths = [];
  if (err.field) paths.push(String(err.field));
  for (const e of err.errors || []) {
    const loc = [...(e.loc || [])];
    if (loc.length > 1 && loc[0] === "body") loc.shift(); // FastAPI: ["body", "goals", 0, ...]
    if (loc.length) paths.push(loc.join("."));
  }
  const out = [];
  for (const p of paths) {
    const m = /^goals(?:\[(\d+)\]|\.(\d+))?/.exec(p);
    let key = "general";
    if (m) key = (m[1] ?? m[2]) !== undefined ? `goals.${m[1] ?? m[2]}` : "goals";
    else if (/^(scene_id|scene|file|up_axis|scale)/.test(p)) key = "scene";
    else if (/^task/.test(p)) key = "task";
    else if (/^start/.test(p)) key = "start";
    else if (/^(frames|duration)/.test(p)) key = "frames";
    else if (/^samples/.test(p)) key = "samples";
    else if (/^seed/.test(p)) key = "seed";
    else if (/^(body|height)/.test(p)) key = "body";
    else if (/^options/.test(p)) key = "options";
    if (!out.includes(key)) out.push(key);
  }
  return out.length ? out : ["general"];
}
