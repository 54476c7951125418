// End-to-end browser test of the web client against a running service (Debian chromium driven
// by playwright-core; no browser download). Usage:
//   node tests/e2e.mjs --url http://127.0.0.1:8000 --out ../../artifacts/web [--scene NAME]
// Prints one JSON object (the measurements) on stdout; exits 1 when a check fails.
import { mkdir, writeFile } from "node:fs/promises";
import fs from "node:fs";
import path from "node:path";
import { chromium } from "playwright-core";

const args = Object.fromEntries(
  process.argv.slice(2).reduce((acc, a, i, all) => (a.startsWith("--") ? [...acc, [a.slice(2), all[i + 1]]] : acc), []),
);
const url = args.url || "http://127.0.0.1:8000";
const out = path.resolve(args.out || "artifacts/web");
const sceneName = args.scene || "polyhaven_painted_wooden_cabinet";
const timeoutMs = Number(args.timeout || 120000);
const executablePath = process.env.CHROMIUM || "/usr/bin/chromium";
// the test's own API reads (not the page's) carry the key of a keyed server
const authed = args.key ? { Authorization: `Bearer ${args.key}` } : {};

const failures = [];
const check = (ok, what) => {
  if (!ok) failures.push(what);
  return ok;
};
const dist = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);

await mkdir(out, { recursive: true });
const browser = await chromium.launch({
  executablePath,
  headless: true,
  args: [
    "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
    "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
    "--disable-sync",
  ],
});
const result = { url, scene: sceneName, phases: {} };
const tStart = Date.now();
const mark = (name) => (result.phases[name] = (Date.now() - tStart) / 1000);
try {
  mark("launched");
  const page = await browser.newPage({ viewport: { width: 1440, height: 880 }, deviceScaleFactor: 1 });
  const consoleErrors = [];
  // (the deliberate 422 below logs "Failed to load resource": not an error of the page)
  page.on("console", (m) => m.type() === "error" && !m.text().startsWith("Failed to load resource") && consoleErrors.push(m.text()));
  page.on("pageerror", (e) => consoleErrors.push(String(e)));
  const gm = (expr, arg) => page.evaluate(expr, arg);

  await page.goto(url, { waitUntil: "load" });
  if (args.key) {
    // a server with API keys: the page says it needs one (401) and opens the key box; the key
    // typed there is sent on every request from then on (SSE, glTF loads, downloads included)
    await page.waitForFunction(() => document.querySelector('[data-error="key"]')?.textContent.length > 0, null, { timeout: 20000 });
    check(await page.evaluate(() => document.querySelector("#key-box").open), "the API key box did not open on a 401");
    await page.fill("#api-key", args.key);
    await page.click("#key-save");
  }
  await page.waitForSelector(`#scene-select option[value="${sceneName}"]`, { state: "attached", timeout: 20000 });

  mark("loaded");
  // 0. upload: a refused file shows its error next to the scene field; a small OBJ loads
  await writeFile(path.join(out, "notes.txt"), "not a mesh");
  await page.click("#upload-box summary");
  await page.setInputFiles("#scene-file", path.join(out, "notes.txt"));
  await page.click("#scene-upload");
  await page.waitForFunction(() => document.querySelector('[data-error="scene"]').textContent.length > 0, null, { timeout: 20000 });
  result.uploadError = await page.textContent('[data-error="scene"]');
  const quads = [[1, 2, 3, 4], [5, 6, 8, 7], [9, 11, 12, 10], [5, 9, 10, 6], [7, 8, 12, 11], [5, 7, 11, 9], [6, 10, 12, 8]];
  const verts = [[-2, 0, -2], [-2, 0, 2], [2, 0, 2], [2, 0, -2]];
  for (const x of [0.5, 1.5]) for (const y of [0, 1]) for (const z of [0.5, 1.5]) verts.push([x, y, z]);
  const obj = verts.map((v) => `v ${v.join(" ")}`).concat(quads.map((q) => `f ${q.join(" ")}`)).join("\n");
  await writeFile(path.join(out, "box_room.obj"), obj + "\n");
  await page.setInputFiles("#scene-file", path.join(out, "box_room.obj"));
  await page.click("#scene-upload");
  await page.waitForFunction(() => /box_room\.obj.*14 triangles/.test(document.querySelector("#scene-info").textContent), null, { timeout: 30000 });
  check((await page.textContent('[data-error="scene"]')) === "", "the upload error stayed after a good upload");
  await page.click("#upload-box summary"); // fold the upload box again

  mark("uploaded");
  // 1. pick the scene; wait until its mesh is drawn and the service has built it
  await page.selectOption("#scene-select", sceneName);
  await page.waitForFunction((n) => window.__goalmotion.sceneBox() !== null && window.__goalmotion.state().sceneName === n, sceneName, { timeout: 30000 });
  mark("scene");
  const box = await gm(() => window.__goalmotion.sceneBox());
  result.sceneBox = box;
  const floorY = box.floorY;
  const top = box.max[1];
  const cx = (box.min[0] + box.max[0]) / 2;
  const cz = (box.min[2] + box.max[2]) / 2;
  const depth = box.max[2] - box.min[2];

  // 2. start on the floor in front of the furniture (+Z side), dragged to face it (-Z)
  const startW = [cx, floorY, box.max[2] + 0.55];
  const aimW = [cx, floorY, cz];
  const s = await gm((p) => window.__goalmotion.worldToClient(p), startW);
  const a = await gm((p) => window.__goalmotion.worldToClient(p), aimW);
  await page.mouse.move(s.x, s.y);
  await page.mouse.down();
  for (let k = 1; k <= 6; k++) await page.mouse.move(s.x + ((a.x - s.x) * k) / 6, s.y + ((a.y - s.y) * k) / 6);
  await page.mouse.up();
  let st = await gm(() => window.__goalmotion.state());
  check(st.start !== null, "clicking the floor placed no start");
  check(st.start && Math.abs(Math.abs(st.start.facing_deg) - 180) < 30, `dragging did not face the furniture (facing ${st.start?.facing_deg})`);

  // 3. the goal: click the top a little in front of its centre
  const goalW = [cx + 0.1, top, cz + depth * 0.25];
  const g = await gm((p) => window.__goalmotion.worldToClient(p), goalW);
  await page.mouse.click(g.x, g.y);
  st = await gm(() => window.__goalmotion.state());
  check(st.goals.length === 1 && st.goals[0].joint === "right_wrist", "clicking the top placed no right_wrist goal");
  // a goal sphere is draggable: drag it across the top, then click it back
  const moved = [goalW[0] - 0.25, top, goalW[2]];
  const m = await gm((p) => window.__goalmotion.worldToClient(p), moved);
  const gp = await gm((p) => window.__goalmotion.worldToClient(p), st.goals[0].position);
  await page.mouse.move(gp.x, gp.y);
  await page.mouse.down();
  for (let k = 1; k <= 5; k++) await page.mouse.move(gp.x + ((m.x - gp.x) * k) / 5, gp.y + ((m.y - gp.y) * k) / 5);
  await page.mouse.up();
  const dragged = (await gm(() => window.__goalmotion.state())).goals[0].position;
  check(Math.abs(dragged[0] - moved[0]) < 0.05 && Math.abs(dragged[1] - top) < 0.1, `dragging the goal moved it to ${dragged}, not near ${moved}`);
  await page.mouse.click(g.x, g.y); // clicking again re-places the same joint's goal
  st = await gm(() => window.__goalmotion.state());
  check(st.goals.length === 1, "re-placing the goal added a second one");
  const goal = st.goals[0]?.position;
  check(goal && Math.abs(goal[1] - top) < 0.1, `the goal is not on the top (${goal})`);
  result.start = st.start;
  result.goal = goal;

  // 4. an API error is shown next to its field: a height the API refuses
  await page.fill("#duration", "3");
  await page.fill("#seed", String(args.seed || 0));
  await page.fill("#height", "3.5");
  await page.click("#submit");
  await page.waitForFunction(() => document.querySelector('[data-error="body"]').textContent.length > 0, null, { timeout: 20000 });
  result.heightError = await page.textContent('[data-error="body"]');
  check(/height|2\.2|less/i.test(result.heightError), `height error not in words: ${result.heightError}`);
  await page.fill("#height", "1.70");

  mark("placed");
  // 5. submit and wait for the motion to be drawn
  const t0 = Date.now();
  await page.click("#submit");
  await page.waitForFunction(() => {
    const s = window.__goalmotion.state();
    return s.status === "failed" || (s.status === "succeeded" && s.firstFrameMs !== null);
  }, null, { timeout: timeoutMs, polling: 100 });
  result.wallSeconds = (Date.now() - t0) / 1000;
  mark("done");
  st = await gm(() => window.__goalmotion.state());
  result.status = st.status;
  result.firstFrameMs = st.firstFrameMs;
  result.previewMs = st.previewMs;
  result.previewPaths = st.previewPaths;
  if (check(st.status === "succeeded", `job ${st.status}: ${await page.textContent('[data-error="general"]')}`)) {
    check(st.previewPaths > 0, "no Stage-1 key-joint paths were drawn");
    // 6. the animation plays: mixer time advances
    const t1 = await gm(() => window.__goalmotion.time());
    await page.waitForTimeout(400);
    const t2 = await gm(() => window.__goalmotion.time());
    check(t1 !== t2, "the animation does not play (time did not advance)");
    // 7. the wrist in the three.js scene graph ends near the goal
    const end = await gm(() => {
      const h = window.__goalmotion;
      const d = h.state().duration;
      h.setTime(0);
      const w0 = h.jointWorldPosition("right_wrist");
      h.setTime(d);
      return { w0, w1: h.jointWorldPosition("right_wrist"), duration: d };
    });
    const motion = await gm(async ([id, headers]) => (await fetch(`/v1/jobs/${id}/motion.json`, { headers })).json(), [st.jobId, authed]);
    const jsonEnd = motion.positions[motion.positions.length - 1][21];
    result.wristEnd = end.w1;
    result.wristStart = end.w0;
    result.wristToGoal = dist(end.w1, goal);
    result.wristToJson = dist(end.w1, jsonEnd);
    result.metrics = motion.metrics;
    check(result.wristToJson < 0.02, `three.js wrist ${end.w1} is ${result.wristToJson} m from the motion's ${jsonEnd}`);
    check(dist(end.w0, end.w1) > 0.1, "the wrist did not move");
    const reported = Array.isArray(motion.metrics?.dist_to_goal_m) ? motion.metrics.dist_to_goal_m[0] : motion.metrics?.dist_to_goal_m;
    result.reportedDistToGoal = reported;
    check(Math.abs(result.wristToGoal - reported) < 0.03, `the wrist ends ${result.wristToGoal.toFixed(3)} m from the goal, the service says ${reported}`);
    check(result.wristToGoal < dist(end.w0, goal), "the wrist did not get closer to the goal");
    check(result.wristToGoal < 0.15, `the wrist ends ${result.wristToGoal.toFixed(3)} m from the goal (over 0.15 m)`);
    check(await page.isVisible("#timeline"), "no timeline");
    check((await page.textContent("#metrics")).includes("to goal"), "no metrics shown");
    const hrefs = await page.$$eval(".downloads a", (as) => as.map((x) => x.getAttribute("href")));
    check(hrefs.every((h) => h && h.includes(st.jobId)), `download links ${hrefs}`);
    if (args.key) {
      // a download carries the key (fetched, then saved): the BVH arrives as a file
      const [download] = await Promise.all([page.waitForEvent("download", { timeout: 20000 }), page.click("#dl-bvh")]);
      const saved = path.join(out, "motion.bvh");
      await download.saveAs(saved);
      check(fs.readFileSync(saved, "utf8").startsWith("HIERARCHY"), "the keyed BVH download is not a BVH file");
    }
    // 8. the screenshot: a moment near the end of the reach
    await gm((t) => window.__goalmotion.setTime(t), end.duration * 0.97);
    await page.waitForTimeout(300);
    result.screenshot = path.join(out, "web_client.png");
    await page.screenshot({ path: result.screenshot });
  }

  // The other tasks (when the service has their models): a contact job with a goal's frame set
  // on its slider, then a climb on the climbing-wall sample with all eight holds clicked.
  const tasks = await gm(async (headers) => (await (await fetch("/v1/tasks", { headers })).json()).tasks, authed);
  const available = new Set(tasks.filter((t) => t.available !== false).map((t) => t.name));
  const submitAndWait = async (prevJob) => {
    await page.click("#submit");
    await page.waitForFunction((prev) => {
      const s = window.__goalmotion.state();
      return s.jobId !== prev && (s.status === "failed" || (s.status === "succeeded" && s.firstFrameMs !== null));
    }, prevJob, { timeout: timeoutMs, polling: 100 });
    const s = await gm(() => window.__goalmotion.state());
    const motion = s.status === "succeeded" ? await gm(async ([id, headers]) => (await fetch(`/v1/jobs/${id}/motion.json`, { headers })).json(), [s.jobId, authed]) : null;
    return { s, motion, error: await page.textContent('[data-error="general"]') };
  };
  const clickWorld = async (p) => {
    const c = await gm((q) => window.__goalmotion.worldToClient(q), p);
    await page.mouse.click(c.x, c.y);
  };
  if (available.has("contact") && result.status === "succeeded") {
    await page.selectOption("#task", "contact");
    st = await gm(() => window.__goalmotion.state());
    check(st.goals.length === 1 && st.goals[0].joint === "right_wrist", "the right-wrist goal did not carry over to contact");
    // the right hand's goal at frame 60, set on its slider
    await page.$eval("#goal-list li[data-goal='0'] input.frame-slider", (el) => {
      el.value = "60";
      el.dispatchEvent(new Event("input", { bubbles: true }));
    });
    check((await page.textContent("#goal-list li[data-goal='0'] output")) === "60", "the frame slider shows no 60");
    // the left foot planted beside the start, on the floor (at the last frame)
    await page.click('#place-tools [data-place="left_foot"]');
    const footW = [result.start.position[0] + 0.2, floorY, result.start.position[2] - 0.25];
    await clickWorld(footW);
    st = await gm(() => window.__goalmotion.state());
    check(st.goals.length === 2 && st.goals[1].joint === "left_foot", "clicking the floor placed no left-foot goal");
    const prev = st.jobId;
    const { s: cs, motion: cm, error } = await submitAndWait(prev);
    result.contact = { status: cs.status, goals: cm?.goals, dist: cm?.metrics?.dist_to_goal_m };
    if (check(cs.status === "succeeded", `contact job ${cs.status}: ${error}`)) {
      check(cm.goals[0].frame === 60 && cm.goals[1].frame === 89, `contact goal frames ${JSON.stringify(cm.goals.map((g) => g.frame))}`);
      check(cm.metrics.dist_to_goal_m.every((d) => d < 0.15), `contact goals missed: ${cm.metrics.dist_to_goal_m}`);
    }
  }
  if (available.has("climb") && (await page.$('#scene-select option[value="climbing_wall"]'))) {
    await page.selectOption("#scene-select", "climbing_wall");
    await page.waitForFunction(() => window.__goalmotion.state().sceneName === "climbing_wall" && window.__goalmotion.sceneBox() !== null, null, { timeout: 60000 });
    await page.selectOption("#task", "climb");
    st = await gm(() => window.__goalmotion.state());
    check(st.active === "left_wrist@start", `climb starts placing ${st.active}`);
    check(!(await page.isVisible("#facing-field")), "a climb shows a facing field (its start is solved)");
    await gm(() => window.__goalmotion.frame([0, 1.2, 0], 1.6));
    await page.waitForTimeout(600); // the camera settles before points are projected
    // hold tops of the wall (models/scene/climbing_wall.py, seed 0): start, then end holds
    const holds = [
      [-0.49, 1.57, 0.05], [0.22, 1.62, 0.05], [-0.45, 0.37, 0.05], [0.24, 0.37, 0.05],
      [-0.3, 1.92, 0.05], [0.46, 1.92, 0.05], [-0.32, 0.64, 0.05], [0.44, 0.66, 0.05],
    ];
    for (const [k, h] of holds.entries()) {
      // a click that lands while the page is busy is tried once more
      for (let attempt = 0; attempt < 2; attempt++) {
        await clickWorld(h);
        const placed = await page
          .waitForFunction((n) => window.__goalmotion.state().goals.length === n, k + 1, { timeout: 3000 })
          .then(() => true, () => false);
        if (placed) break;
        result.climbRetries = (result.climbRetries || 0) + 1;
      }
      if (k === 6) result.climbMissingText = await page.textContent("#missing-goals");
    }
    st = await gm(() => window.__goalmotion.state());
    check(st.goals.length === 8, `8 climb goals placed, not ${st.goals.length}`);
    check(/1 of 8/.test(result.climbMissingText || ""), `the missing-goals line said ${result.climbMissingText}`);
    check(/All 8/.test(await page.textContent("#missing-goals")), "the missing-goals line does not say all are placed");
    const placed = st.goals.map((g) => g.position);
    const { s: ks, motion: km, error } = await submitAndWait(st.jobId);
    result.climb = { status: ks.status, dist: km?.metrics?.dist_to_goal_m, goals: placed };
    if (check(ks.status === "succeeded", `climb job ${ks.status}: ${error}`)) {
      check(km.metrics.dist_to_goal_m.length === 8 && km.metrics.dist_to_goal_m.every((d) => d <= 0.2), `climb goals missed: ${km.metrics.dist_to_goal_m}`);
      const ends = await gm(() => {
        const h = window.__goalmotion;
        h.setTime(0);
        const a = h.jointWorldPosition("left_wrist");
        h.setTime(h.state().duration);
        return { a, b: h.jointWorldPosition("left_wrist") };
      });
      check(dist(ends.a, placed[0]) < 0.2 && dist(ends.b, placed[4]) < 0.2, `three.js left wrist ${ends.a} / ${ends.b} not on its holds`);
      await gm((t) => window.__goalmotion.setTime(t), (await gm(() => window.__goalmotion.state())).duration * 0.6);
      await page.waitForTimeout(300);
      await page.screenshot({ path: path.join(out, "web_client_climb.png") });
    }
  }
  mark("checked");
  result.consoleErrors = consoleErrors;
  check(consoleErrors.length === 0, `console errors: ${consoleErrors.join(" | ")}`);
} catch (err) {
  failures.push(String(err?.stack || err));
} finally {
  await browser.close();
}
result.failures = failures;
console.log(JSON.stringify(result));
process.exit(failures.length ? 1 : 0);
