// End-to-end browser test of the web client against a running service (Debian chromium driven
// by playwright-core; no browser download). Usage:
//   node tests/e2e.mjs --url http://127.0.0.1:8000 --out ../../artifacts/web [--scene NAME]
// Prints one JSON object (the measurements) on stdout; exits 1 when a check fails.
import { mkdir } from "node:fs/promises";
import path from "node:path";
import { chromium } from "playwright-core";

const args = Object.fromEntries(
  process.argv.slice(2).reduce((acc, a, i, all) => (a.startsWith("--") ? [...acc, [a.slice(2), all[i + 1]]] : acc), []),
);
const url = args.url || "http://127.0.0.1:8000";
const out = path.resolve(args.out || "artifacts/web");
const sceneName = args.scene || "polyhaven_wooden_table_02";
const timeoutMs = Number(args.timeout || 120000);
const executablePath = process.env.CHROMIUM || "/usr/bin/chromium";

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
const result = { url, scene: sceneName };
try {
  const page = await browser.newPage({ viewport: { width: 1440, height: 880 }, deviceScaleFactor: 1 });
  const consoleErrors = [];
  // (the deliberate 422 below logs "Failed to load resource": not an error of the page)
  page.on("console", (m) => m.type() === "error" && !m.text().startsWith("Failed to load resource") && consoleErrors.push(m.text()));
  page.on("pageerror", (e) => consoleErrors.push(String(e)));
  const gm = (expr, arg) => page.evaluate(expr, arg);

  await page.goto(url, { waitUntil: "load" });
  await page.waitForSelector(`#scene-select option[value="${sceneName}"]`, { state: "attached", timeout: 20000 });

  // 1. pick the scene; wait until its mesh is drawn and the service has built it
  await page.selectOption("#scene-select", sceneName);
  await page.waitForFunction(() => window.__goalmotion.sceneBox() !== null, null, { timeout: 30000 });
  const box = await gm(() => window.__goalmotion.sceneBox());
  result.sceneBox = box;
  const floorY = box.floorY;
  const top = box.max[1];
  const cx = (box.min[0] + box.max[0]) / 2;
  const cz = (box.min[2] + box.max[2]) / 2;
  const depth = box.max[2] - box.min[2];

  // 2. start on the floor in front of the table (+Z side), dragged to face it (-Z)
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
  check(st.start && Math.abs(Math.abs(st.start.facing_deg) - 180) < 30, `dragging did not face the table (facing ${st.start?.facing_deg})`);

  // 3. the goal: click the table top a little in front of its centre
  const goalW = [cx + 0.1, top, cz + depth * 0.25];
  const g = await gm((p) => window.__goalmotion.worldToClient(p), goalW);
  await page.mouse.click(g.x, g.y);
  st = await gm(() => window.__goalmotion.state());
  check(st.goals.length === 1 && st.goals[0].joint === "right_wrist", "clicking the table placed no right_wrist goal");
  const goal = st.goals[0]?.position;
  check(goal && Math.abs(goal[1] - top) < 0.1, `the goal is not on the table top (${goal})`);
  result.start = st.start;
  result.goal = goal;

  // 4. an API error is shown next to its field: a height the API refuses
  await page.fill("#duration", "3");
  await page.fill("#height", "3.5");
  await page.click("#submit");
  await page.waitForFunction(() => document.querySelector('[data-error="body"]').textContent.length > 0, null, { timeout: 20000 });
  result.heightError = await page.textContent('[data-error="body"]');
  check(/height|2\.2|less/i.test(result.heightError), `height error not in words: ${result.heightError}`);
  await page.fill("#height", "1.70");

  // 5. submit and wait for the motion to be drawn
  const t0 = Date.now();
  await page.click("#submit");
  await page.waitForFunction(() => {
    const s = window.__goalmotion.state();
    return s.status === "failed" || (s.status === "succeeded" && s.firstFrameMs !== null);
  }, null, { timeout: timeoutMs, polling: 100 });
  result.wallSeconds = (Date.now() - t0) / 1000;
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
    const motion = await gm(async (id) => (await fetch(`/v1/jobs/${id}/motion.json`)).json(), st.jobId);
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
    check(result.wristToGoal < Math.max(0.15, (reported ?? 0) + 0.03), `the wrist ends ${result.wristToGoal.toFixed(3)} m from the goal`);
    check(await page.isVisible("#timeline"), "no timeline");
    check((await page.textContent("#metrics")).includes("to goal"), "no metrics shown");
    const hrefs = await page.$$eval(".downloads a", (as) => as.map((x) => x.getAttribute("href")));
    check(hrefs.every((h) => h && h.includes(st.jobId)), `download links ${hrefs}`);
    // 8. the screenshot: a moment near the end of the reach
    await gm((t) => window.__goalmotion.setTime(t), end.duration * 0.97);
    await page.waitForTimeout(300);
    result.screenshot = path.join(out, "web_client.png");
    await page.screenshot({ path: result.screenshot });
  }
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
