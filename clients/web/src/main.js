// goalmotion web client: pick / upload a scene, place start and goals, submit a job, follow
// its progress (SSE), then play the motion (motion.glb) in the scene.
import "./style.css";
import {
  api,
  ApiError,
  errorTargets,
  getApiKey,
  goalSlots,
  needsStart,
  progressFraction,
  setApiKey,
  streamEvents,
  taskCatalog,
} from "./api.js";
import { Viewer, jointColor } from "./viewer.js";

const FPS = 30;
// A goal placed by clicking a surface sits this far off it (joint centre, not skin surface).
const SURFACE_OFFSET = { pelvis: 0.1, left_wrist: 0.04, right_wrist: 0.04, left_foot: 0.05, right_foot: 0.05 };
// The tasks, their goal joints and the progress stages: the service's (GET /v1/tasks).
let catalog = taskCatalog(null);
const slotsOf = (task) => goalSlots(catalog, task);
const hasStart = (task) => needsStart(catalog, task);
const slotLabel = (slot) => (slot.phase ? `${pretty(slot.joint)} · ${slot.phase}` : pretty(slot.joint));
const firstActive = (task) => (hasStart(task) ? "start" : slotsOf(task)[0]?.key ?? "start");
const motionFrames = () => Math.round((Number($("#duration").value) || 4) * FPS);
const TERMINAL = new Set(["succeeded", "failed", "canceled"]);

const $ = (sel) => document.querySelector(sel);
const pretty = (name) => name.replace("_", " ");
const fmt = (v, d = 2) => (typeof v === "number" ? v.toFixed(d) : "–");

const state = {
  scene: null, // scene resource
  task: "reach",
  start: null, // {position: [x, y, z], facing_deg}
  goals: [], // {slot, joint, position, frame}
  active: "start", // what a click places: "start" | a goal slot's key (goalSlots)
  job: null,
  motion: null,
  sample: 0,
  submittedAt: 0,
  firstFrameMs: null,
  previewMs: null,
  status: "idle",
  events: null,
};

const viewer = new Viewer($("#canvas"));

// ------------------------------------------------------------------ errors next to fields
function clearErrors(prefix = "") {
  for (const el of document.querySelectorAll("[data-error]")) {
    if (!prefix || el.dataset.error.startsWith(prefix)) {
      el.textContent = "";
      el.closest(".field, li")?.classList.remove("invalid");
    }
  }
}

function showError(err, fallback = "general") {
  if (err instanceof ApiError && (err.status === 401 || err.status === 403)) fallback = "key";
  if (fallback === "key") $("#key-box").open = true;
  const detail = err instanceof ApiError || err?.detail ? err.detail || err.message : String(err?.message ?? err);
  const targets = err instanceof ApiError ? errorTargets(err) : [fallback];
  for (let key of targets) {
    if ((key === "general" && fallback !== "general") || fallback === "key") key = fallback;
    let el = document.querySelector(`[data-error="${key}"]`);
    if (!el && key.startsWith("goals.")) el = document.querySelector('[data-error="goals"]');
    el = el || document.querySelector('[data-error="general"]');
    el.textContent = detail;
    el.closest(".field, li")?.classList.add("invalid");
  }
}

// ------------------------------------------------------------------ tasks
async function loadTasks() {
  try {
    catalog = taskCatalog(await api.tasks());
  } catch (err) {
    showError(err, "task");
    return;
  }
  const select = $("#task");
  select.innerHTML = "";
  for (const t of catalog.tasks) {
    const opt = document.createElement("option");
    opt.value = t.name;
    opt.textContent = `${t.name} — ${t.summary.replace(/\.$/, "")}${t.available === false ? " (no trained model yet)" : ""}`;
    opt.disabled = t.available === false;
    select.append(opt);
  }
  const usable = catalog.tasks.filter((t) => t.available !== false);
  if (!usable.some((t) => t.name === state.task) && usable.length) state.task = usable[0].name;
  select.value = state.task;
  renderLegend();
  renderPlacement();
}

// ------------------------------------------------------------------ scenes
async function loadSampleList() {
  const select = $("#scene-select");
  try {
    const list = await api.sampleScenes();
    const items = Array.isArray(list) ? list : list.scenes || list.items || [];
    select.innerHTML = '<option value="">— choose a scene —</option>';
    for (const s of items) {
      const opt = document.createElement("option");
      opt.value = s.name;
      const tris = s.triangles ? ` · ${Math.round(s.triangles / 1000)}k tris` : "";
      opt.textContent = `${s.title || s.name}${tris}`;
      opt.dataset.title = s.title || s.name;
      opt.title = s.good_for || "";
      select.append(opt);
    }
  } catch (err) {
    select.innerHTML = '<option value="">(no sample scenes)</option>';
    showError(err, "scene");
  }
}

function setSceneInfo(text) {
  $("#scene-info").textContent = text;
}

function describeScene(scene, title) {
  const b = scene.bounds;
  const size = b ? b[1].map((v, i) => (v - b[0][i]).toFixed(1)).join(" × ") + " m" : "";
  const tris = scene.triangles ? `${scene.triangles.toLocaleString()} triangles` : "";
  const status = scene.status === "ready" ? "" : scene.status === "failed" ? "build failed" : "preparing…";
  return [title, size, tris, status].filter(Boolean).join(" · ");
}

// A scene is built on a worker (SDF grid, floor): poll until it is ready or failed.
async function waitSceneReady(scene, title) {
  let s = scene;
  while (s.status === "processing") {
    await new Promise((r) => setTimeout(r, 400));
    if (state.scene?.id !== scene.id) return s; // another scene was picked meanwhile
    s = await api.getScene(scene.id);
  }
  if (state.scene?.id !== scene.id) return s;
  state.scene = s;
  setSceneInfo(describeScene(s, title));
  if (s.status === "failed") {
    throw new ApiError(422, { ...(s.error || {}), detail: s.error?.detail || "The scene could not be built.", field: "scene" });
  }
  if (typeof s.floor?.y === "number") {
    viewer.setFloor(s.floor.y);
    applyCut();
  }
  return s;
}

async function useScene(promise, title, sceneKey = title) {
  clearErrors("scene");
  setSceneInfo("Loading the scene…");
  resetResult();
  try {
    const scene = await promise;
    state.scene = scene;
    state.sceneName = null;
    state.start = null;
    state.goals = [];
    state.active = firstActive(state.task);
    const box = await viewer.setScene(api.sceneMeshUrl(scene), scene.floor?.y ?? null);
    setupCut(box);
    $("#empty-hint").hidden = true;
    state.sceneName = sceneKey; // drawn
    setSceneInfo(describeScene(scene, title));
    renderPlacement();
    state.sceneReady = waitSceneReady(scene, title);
    await state.sceneReady;
  } catch (err) {
    if (!state.scene) setSceneInfo("");
    showError(err, "scene");
  }
}

$("#scene-select").addEventListener("change", (e) => {
  const opt = e.target.selectedOptions[0];
  if (e.target.value) useScene(api.useSampleScene(e.target.value), opt.dataset.title || e.target.value, e.target.value);
});

$("#scene-upload").addEventListener("click", () => {
  const file = $("#scene-file").files[0];
  if (!file) {
    showError({ detail: "Choose a mesh file to upload first." }, "scene");
    return;
  }
  $("#scene-select").value = "";
  useScene(api.uploadScene(file, $("#scene-up").value, Number($("#scene-scale").value) || 1), file.name);
});

// Rooms with a ceiling: cut the scene away above a height (default 2 m over the floor).
function setupCut(box) {
  const height = box.max.y - viewer.floorY;
  const tall = height > 2.4;
  $("#cut-box").hidden = !tall;
  const input = $("#cut");
  input.max = String(Math.ceil(height * 20) / 20);
  input.value = tall ? "2.0" : input.max;
  applyCut();
  if (tall) viewer.frame(box, [0.55, 1.25, 0.75]); // look in over the cut walls
}
function applyCut() {
  const v = Number($("#cut").value);
  const off = $("#cut-box").hidden || v >= Number($("#cut").max);
  viewer.setCut(off ? Infinity : viewer.floorY + v);
  $("#cut-value").textContent = off ? "off" : `${v.toFixed(2)} m`;
}
$("#cut").addEventListener("input", applyCut);

// ------------------------------------------------------------------ task, start, goals
function setActive(what) {
  state.active = what;
  renderPlacement();
}

function renderPlacement() {
  const tools = $("#place-tools");
  tools.innerHTML = "";
  const slots = slotsOf(state.task);
  const items = [...(hasStart(state.task) ? [{ key: "start", joint: null }] : []), ...slots];
  for (const item of items) {
    const b = document.createElement("button");
    b.type = "button";
    b.className = "chip" + (state.active === item.key ? " active" : "");
    b.setAttribute("role", "radio");
    b.setAttribute("aria-checked", String(state.active === item.key));
    b.dataset.place = item.key;
    const placed = item.key === "start" ? !!state.start : state.goals.some((g) => g.slot === item.key);
    const dot = item.key === "start" ? "#2a7fff" : `#${jointColor(item.joint).toString(16).padStart(6, "0")}`;
    b.innerHTML = `<i style="background:${dot}"></i>${item.key === "start" ? "start" : slotLabel(item)}${placed ? " ✓" : ""}`;
    b.addEventListener("click", () => setActive(item.key));
    tools.append(b);
  }
  const active = slots.find((sl) => sl.key === state.active);
  const missing = slots.filter((sl) => !state.goals.some((g) => g.slot === sl.key));
  const required = catalog.frames[state.task] === "first_and_last";
  const hint = !state.scene
    ? "Pick a scene first."
    : state.active === "start"
      ? "Click the floor to place the start; drag while holding to set the facing."
      : `Click a surface to place the ${active ? slotLabel(active) : pretty(state.active)} goal. Drag a sphere to move it.`;
  $("#place-hint").textContent = hint;
  const need = $("#missing-goals");
  need.textContent =
    required && missing.length
      ? `Still missing (${missing.length} of ${slots.length}): ${missing.map(slotLabel).join(", ")}`
      : required
        ? `All ${slots.length} goals placed.`
        : "";
  need.hidden = !need.textContent;

  const list = $("#goal-list");
  list.innerHTML = "";
  if (state.start && hasStart(state.task)) {
    const li = document.createElement("li");
    const p = state.start.position;
    li.innerHTML = `<i style="background:#2a7fff"></i><b>start</b> <code>${fmt(p[0])}, ${fmt(p[2])}</code> · ${Math.round(state.start.facing_deg)}°`;
    list.append(li);
  }
  const frames = motionFrames();
  const kind = catalog.frames[state.task] || "last";
  state.goals.forEach((g, i) => {
    const slot = slots.find((sl) => sl.key === g.slot);
    const li = document.createElement("li");
    li.dataset.goal = String(i);
    let when;
    if (kind === "first_and_last") {
      when = `<span class="frame">${g.frame === 0 ? "frame 0" : "last frame"}</span>`;
    } else if (kind === "any") {
      const v = g.frame ?? frames - 1;
      when =
        `<label class="frame">frame <input type="range" class="frame-slider" min="1" max="${frames - 1}" step="1" value="${v}">` +
        `<output>${g.frame === null ? "last" : v}</output></label>`;
    } else {
      when = `<label class="frame">frame <input type="number" min="1" step="1" placeholder="last" value="${g.frame ?? ""}"></label>`;
    }
    li.innerHTML =
      `<i style="background:#${jointColor(g.joint).toString(16).padStart(6, "0")}"></i><b>${slot ? slotLabel(slot) : pretty(g.joint)}</b> ` +
      `<code>${g.position.map((v) => fmt(v)).join(", ")}</code>` +
      when +
      `<button type="button" class="remove" aria-label="Remove goal">×</button>` +
      `<small class="error" data-error="goals.${i}" role="alert"></small>`;
    const input = li.querySelector("input");
    input?.addEventListener(kind === "any" ? "input" : "change", (e) => {
      const v = Math.round(Number(e.target.value));
      if (kind === "any") {
        g.frame = v >= frames - 1 ? null : v;
        li.querySelector("output").textContent = g.frame === null ? "last" : String(v);
      } else {
        g.frame = e.target.value === "" ? null : v;
      }
    });
    li.querySelector(".remove").addEventListener("click", () => {
      state.goals.splice(i, 1);
      state.active = g.slot;
      renderPlacement();
    });
    list.append(li);
  });
  $("#facing").value = state.start ? Math.round(state.start.facing_deg) : $("#facing").value;
  $("#facing-field").hidden = !hasStart(state.task);
  viewer.setMarkers(state.goals, hasStart(state.task) ? state.start : null);
}

$("#task").addEventListener("change", (e) => {
  state.task = e.target.value;
  const allowed = slotsOf(state.task).map((sl) => sl.key);
  state.goals = state.goals.filter((g) => allowed.includes(g.slot));
  if (!allowed.includes(state.active) && !(state.active === "start" && hasStart(state.task))) state.active = firstActive(state.task);
  clearErrors("task");
  renderPlacement();
});

$("#duration").addEventListener("change", () => renderPlacement()); // a contact slider's range

$("#facing").addEventListener("change", (e) => {
  if (state.start) {
    state.start.facing_deg = Number(e.target.value) || 0;
    renderPlacement();
  }
});

function goalPosition(hit, joint) {
  const off = SURFACE_OFFSET[joint] ?? 0.04;
  const p = hit.point.clone().addScaledVector(hit.normal, off);
  return [p.x, p.y, p.z].map((v) => Math.round(v * 1000) / 1000);
}

function placeGoal(key, position) {
  const slot = slotsOf(state.task).find((sl) => sl.key === key);
  if (!slot) return;
  const existing = state.goals.find((g) => g.slot === key);
  if (existing) existing.position = position;
  else state.goals.push({ slot: key, joint: slot.joint, position, frame: slot.frame });
  // next unplaced goal, if any
  const next = slotsOf(state.task).find((sl) => !state.goals.some((g) => g.slot === sl.key));
  if (next) state.active = next.key;
  clearErrors("goals");
  renderPlacement();
}

// Pointer handling. Registered before OrbitControls so a drag on a marker (or a start drag)
// can switch the controls off before they see the event.
const canvas = $("#canvas");
let drag = null; // {kind: "goal" | "start", index?, x0, y0}
let down = null;
canvas.addEventListener("pointerdown", (e) => {
  if (e.button !== 0 || !state.scene) return;
  down = { x: e.clientX, y: e.clientY };
  const marker = viewer.pickMarker(e.clientX, e.clientY);
  if (marker?.startsWith("goal:")) {
    drag = { kind: "goal", index: Number(marker.slice(5)) };
  } else if (hasStart(state.task) && (state.active === "start" || marker === "start")) {
    const hit = viewer.pick(e.clientX, e.clientY, { floorOnly: true });
    if (!hit) return;
    const facing = state.start ? state.start.facing_deg : Number($("#facing").value) || 0;
    state.start = { position: [hit.point.x, viewer.floorY, hit.point.z].map((v) => Math.round(v * 1000) / 1000), facing_deg: facing };
    drag = { kind: "start" };
    clearErrors("start");
    renderPlacement();
  }
  if (drag) {
    viewer.controls.enabled = false;
    canvas.setPointerCapture(e.pointerId);
  }
});

canvas.addEventListener("pointermove", (e) => {
  if (!drag) return;
  if (drag.kind === "goal") {
    const g = state.goals[drag.index];
    const hit = viewer.pick(e.clientX, e.clientY);
    if (g && hit) {
      g.position = goalPosition(hit, g.joint);
      viewer.setMarkers(state.goals, state.start);
    }
  } else if (drag.kind === "start") {
    const hit = viewer.pick(e.clientX, e.clientY, { floorOnly: true });
    const p = state.start.position;
    if (hit && Math.hypot(hit.point.x - p[0], hit.point.z - p[2]) > 0.15) {
      state.start.facing_deg = Math.round((Math.atan2(hit.point.x - p[0], hit.point.z - p[2]) * 180) / Math.PI);
      viewer.setMarkers(state.goals, state.start);
      $("#facing").value = state.start.facing_deg;
    }
  }
});

canvas.addEventListener("pointerup", (e) => {
  const wasDrag = drag;
  drag = null;
  viewer.controls.enabled = true;
  if (wasDrag) {
    if (wasDrag.kind === "start" && state.active === "start") state.active = slotsOf(state.task)[0]?.key ?? "start";
    renderPlacement();
    return;
  }
  if (!down || Math.hypot(e.clientX - down.x, e.clientY - down.y) > 5) return; // an orbit
  down = null;
  if (state.active !== "start" && state.scene) {
    const hit = viewer.pick(e.clientX, e.clientY);
    const slot = slotsOf(state.task).find((sl) => sl.key === state.active);
    if (hit && slot) placeGoal(slot.key, goalPosition(hit, slot.joint));
  }
});

viewer.enableControls();

// ------------------------------------------------------------------ submit and progress
function request() {
  return {
    scene_id: state.scene?.id,
    task: state.task,
    start:
      state.start && hasStart(state.task) ? { position: state.start.position, facing_deg: state.start.facing_deg } : undefined,
    goals: state.goals.map((g) => ({ joint: g.joint, position: g.position, frame: g.frame })),
    body: { height_m: Number($("#height").value) || 1.7 },
    frames: motionFrames(),
    samples: Math.round(Number($("#samples").value) || 1),
    seed: Math.round(Number($("#seed").value) || 0),
    options: { polish: $("#polish").checked, body_collision: $("#body-collision").checked },
  };
}

function setProgress(frac, label) {
  $("#progress").hidden = false;
  $("#progress .fill").style.width = `${Math.round(Math.max(0, Math.min(1, frac)) * 100)}%`;
  $("#progress .label").textContent = label;
  $("#status-chip").hidden = false;
  $("#status-chip").textContent = label;
}

function localChecks() {
  clearErrors();
  let ok = true;
  if (!state.scene) {
    showError({ detail: "Pick a sample scene or upload a mesh first." }, "scene");
    ok = false;
  }
  if (!state.start && hasStart(state.task)) {
    showError({ detail: "Click the floor to place the start." }, "start");
    ok = false;
  }
  const slots = slotsOf(state.task);
  const missing = slots.filter((sl) => !state.goals.some((g) => g.slot === sl.key));
  if (!state.goals.length) {
    showError({ detail: `Click a surface to place the ${slots[0] ? slotLabel(slots[0]) : "goal"} goal.` }, "goals");
    ok = false;
  } else if (catalog.frames[state.task] === "first_and_last" && missing.length) {
    showError({ detail: `A ${state.task} needs all ${slots.length} goals; missing: ${missing.map(slotLabel).join(", ")}.` }, "goals");
    ok = false;
  }
  return ok;
}

$("#submit").addEventListener("click", submit);

async function submit() {
  if (!localChecks()) return;
  state.events?.close();
  resetResult();
  $("#submit").disabled = true;
  setProgress(0, "Submitting…");
  state.submittedAt = performance.now();
  state.firstFrameMs = null;
  state.previewMs = null;
  state.status = "submitting";
  try {
    if (state.scene.status !== "ready") {
      setProgress(0, "Waiting for the scene to be ready…");
      await state.sceneReady;
      if (state.scene.status !== "ready") throw new ApiError(409, { detail: "The scene is not ready.", field: "scene" });
    }
    const job = await api.submitJob(request());
    state.job = job;
    state.status = job.status || "queued";
    setProgress(0.01, `Queued (job ${job.id.slice(0, 8)})`);
    $("#cancel").hidden = false;
    follow(job.id);
  } catch (err) {
    state.status = "idle";
    $("#submit").disabled = false;
    $("#progress").hidden = true;
    $("#status-chip").hidden = true;
    showError(err);
  }
}

function handleEvent(type, data) {
  if (!data || typeof data !== "object") return;
  const status = data.status || (TERMINAL.has(type) ? type : null);
  const preview = data.preview || data.key_joints;
  if (preview && state.previewMs === null) {
    viewer.setPreview(preview);
    state.previewMs = performance.now() - state.submittedAt;
  }
  const stage = data.stage;
  const frac = progressFraction(data, catalog.spans);
  if (frac !== null) {
    const label = stage ? `${stage === "stage1" ? "Stage 1: key joints" : stage === "stage2" ? "Stage 2: full body" : stage} · ${Math.round(frac * 100)}%` : `${Math.round(frac * 100)}%`;
    setProgress(frac, label);
  } else if (status === "running") {
    setProgress(0.02, "Running…");
  } else if (status === "queued" && type === "requeued") {
    setProgress(0.01, "Requeued (a worker stopped)…");
  }
  if (status && TERMINAL.has(status)) finish();
}

function follow(id) {
  const ctrl = new AbortController();
  state.events = { close: () => ctrl.abort() };
  const onEvent = (type, raw) => {
    let data = null;
    try {
      data = JSON.parse(raw);
    } catch {
      return;
    }
    handleEvent(type, data);
  };
  // the stream ends after the terminal event; if it is cut early, the poller below finishes
  streamEvents(api.eventsUrl(id), onEvent, { signal: ctrl.signal }).then(
    () => poll(id),
    () => poll(id),
  );
  // Belt and braces: also poll the job now and then (an SSE stream can be cut by proxies).
  state.poller = setInterval(() => poll(id), 2000);
}

async function poll(id) {
  if (!state.job || state.job.id !== id || TERMINAL.has(state.status)) return;
  try {
    const job = await api.getJob(id);
    if (TERMINAL.has(job.status)) finish(job);
    else if (job.status === "running" && job.progress) handleEvent("progress", job.progress);
  } catch {
    /* transient; SSE or the next poll will tell */
  }
}

let finishing = false;
async function finish(jobIn) {
  if (finishing || TERMINAL.has(state.status)) return;
  finishing = true;
  try {
    clearInterval(state.poller);
    state.events?.close();
    $("#cancel").hidden = true;
    const job = jobIn || (await api.getJob(state.job.id));
    state.job = job;
    state.status = job.status;
    $("#submit").disabled = false;
    if (job.status === "canceled") {
      setProgress(0, "Canceled");
      $("#status-chip").hidden = true;
      return;
    }
    if (job.status !== "succeeded") {
      setProgress(1, "Failed");
      $("#status-chip").hidden = true;
      $("#progress").classList.add("failed");
      showError(new ApiError(job.error?.status || 500, job.error || { detail: "The job failed." }));
      return;
    }
    setProgress(1, "Loading the motion…");
    await showSample(0);
    const samples = Array.isArray(job.samples) ? job.samples.length : Number(job.samples) || 1;
    const sel = $("#sample-select");
    sel.innerHTML = "";
    for (let i = 0; i < samples; i++) sel.add(new Option(`#${i + 1}${i === 0 ? " (best)" : ""}`, String(i)));
    $("#sample-field").hidden = samples <= 1;
  } catch (err) {
    showError(err);
  } finally {
    finishing = false;
  }
}

$("#cancel").addEventListener("click", async () => {
  if (!state.job || TERMINAL.has(state.status)) return;
  try {
    await api.cancelJob(state.job.id);
    setProgress(0, "Canceling…");
  } catch (err) {
    showError(err);
  }
});

$("#sample-select").addEventListener("change", (e) => showSample(Number(e.target.value)));

async function showSample(k) {
  const id = state.job.id;
  state.sample = k;
  const [motion] = await Promise.all([api.motionJson(id, k), viewer.setMotion(api.motionUrl(id, "glb", k))]);
  state.motion = motion;
  if (k === 0 && motion.positions) viewer.frameMotion(motion.positions, motion.goals?.[0]?.position);
  if (motion.key_joints) viewer.setPreview(motion.key_joints);
  viewer.previewGroup.visible = $("#show-paths").checked;
  viewer.invalidate();
  renderMetrics(motion);
  $("#dl-glb").href = api.motionUrl(id, "glb", k);
  $("#dl-bvh").href = api.motionUrl(id, "bvh", k);
  $("#dl-json").href = api.motionUrl(id, "json", k);
  $("#sec-result").hidden = false;
  $("#timeline").hidden = false;
  const frames = motion.frames || Math.round(viewer.duration() * FPS) + 1;
  $("#scrub").max = String(frames - 1);
  setPlaying(true);
}

function renderMetrics(motion) {
  const m = motion.metrics || {};
  const dist = Array.isArray(m.dist_to_goal_m) ? m.dist_to_goal_m : [m.dist_to_goal_m];
  const goals = motion.goals || [];
  const rows = [];
  dist.forEach((d, i) => rows.push([`${pretty(goals[i]?.joint ?? "goal")} to goal`, `${fmt(d * 100, 1)} cm`]));
  rows.push(["max penetration", `${fmt((m.max_penetration_m ?? NaN) * 100, 1)} cm`]);
  rows.push(["frames in collision", `${fmt((m.collision_frame_ratio ?? NaN) * 100, 1)} %`]);
  rows.push(["foot skating", `${fmt((m.foot_skating_ratio ?? NaN) * 100, 1)} %`]);
  const secs = m.seconds && typeof m.seconds === "object" ? m.seconds.total : m.seconds;
  if (typeof secs === "number") rows.push(["generation time", `${fmt(secs, 1)} s`]);
  if (state.firstFrameMs !== null) rows.push(["submit → first frame", `${fmt(state.firstFrameMs / 1000, 1)} s`]);
  $("#metrics").innerHTML = rows.map(([k, v]) => `<tr><th>${k}</th><td>${v}</td></tr>`).join("");
}

function resetResult() {
  viewer.clearMotion();
  viewer.setPreview({});
  $("#sec-result").hidden = true;
  $("#timeline").hidden = true;
  $("#progress").hidden = true;
  $("#progress").classList.remove("failed");
  $("#status-chip").hidden = true;
  state.motion = null;
}

viewer.onFirstCharacterFrame = () => {
  if (state.firstFrameMs === null && state.submittedAt) {
    state.firstFrameMs = performance.now() - state.submittedAt;
    $("#progress .label").textContent = `Done in ${(state.firstFrameMs / 1000).toFixed(1)} s`;
    $("#status-chip").hidden = true;
    if (state.motion) renderMetrics(state.motion);
  }
};

// ------------------------------------------------------------------ timeline
function setPlaying(on) {
  viewer.playing = on;
  viewer.invalidate();
  $("#play").textContent = on ? "❚❚" : "▶";
  $("#play").setAttribute("aria-label", on ? "Pause" : "Play");
}
$("#play").addEventListener("click", () => setPlaying(!viewer.playing));
window.addEventListener("keydown", (e) => {
  if (e.code === "Space" && viewer.action && !["INPUT", "SELECT", "TEXTAREA", "BUTTON"].includes(e.target.tagName)) {
    e.preventDefault();
    setPlaying(!viewer.playing);
  }
});
$("#scrub").addEventListener("input", (e) => {
  setPlaying(false);
  viewer.setTime(Number(e.target.value) / FPS);
});
$("#show-paths").addEventListener("change", (e) => {
  viewer.previewGroup.visible = e.target.checked;
  viewer.invalidate();
});
viewer.onFrame = (t, duration) => {
  const f = Math.round(t * FPS);
  if (document.activeElement !== $("#scrub")) $("#scrub").value = String(f);
  $("#time").textContent = `${t.toFixed(2)} / ${duration.toFixed(2)} s`;
};

// ------------------------------------------------------------------ legend + debug hook
function renderLegend() {
  $("#legend").innerHTML = [["start", "#2a7fff"], ...catalog.joints.map((j) => [pretty(j), `#${jointColor(j).toString(16).padStart(6, "0")}`])]
    .map(([n, c]) => `<span><i style="background:${c}"></i>${n}</span>`)
    .join("");
}
renderLegend();

// A small hook for tests and the curious (window.__goalmotion).
window.__goalmotion = {
  state: () => ({
    sceneId: state.scene?.id ?? null,
    sceneName: state.sceneName ?? null,
    task: state.task,
    active: state.active,
    start: state.start,
    goals: state.goals,
    jobId: state.job?.id ?? null,
    status: state.status,
    loaded: !!viewer.character,
    frames: state.motion?.frames ?? null,
    duration: viewer.duration(),
    firstFrameMs: state.firstFrameMs,
    previewMs: state.previewMs,
    previewPaths: viewer.previewGroup.children.length,
  }),
  sceneBox: () => (viewer.sceneBox ? { min: viewer.sceneBox.min.toArray(), max: viewer.sceneBox.max.toArray(), floorY: viewer.floorY } : null),
  worldToClient: (p) => viewer.worldToClient(p),
  setTime: (t) => {
    setPlaying(false);
    viewer.setTime(t);
  },
  play: () => setPlaying(true),
  time: () => (viewer.action ? viewer.action.time : null),
  jointWorldPosition: (name) => viewer.jointWorldPosition(name),
  frame: (center, radius) => {
    const c = center.map(Number);
    viewer.frame({ getCenter: (v) => v.set(...c), getSize: (v) => v.set(radius, radius, radius) });
  },
};

// ------------------------------------------------------------------ API key
$("#api-key").value = getApiKey();
$("#key-save").addEventListener("click", () => {
  setApiKey($("#api-key").value);
  clearErrors("key");
  loadTasks().finally(loadSampleList);
});
// downloads carry the key: fetched as a Blob, then saved under the link's file name
for (const sel of ["#dl-glb", "#dl-bvh", "#dl-json"]) {
  $(sel).addEventListener("click", async (ev) => {
    if (!getApiKey()) return; // an open server: the plain link works
    ev.preventDefault();
    const link = ev.currentTarget;
    try {
      const url = URL.createObjectURL(await api.blob(link.href));
      const a = document.createElement("a");
      a.href = url;
      a.download = link.getAttribute("download") || link.href.split("/").pop().split("?")[0];
      a.click();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    } catch (err) {
      showError(err);
    }
  });
}

renderPlacement();
// the task table first, so the form is complete by the time a scene can be picked
loadTasks().finally(loadSampleList);
