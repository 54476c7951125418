// Render gallery frames with the web viewer in headless Debian chromium (bench/gallery.py).
// Usage: node scripts/gallery.mjs JOBS.json   where JOBS.json is
//   {"base": "http://127.0.0.1:PORT", "width": W, "height": H,
//    "jobs": [{"query": "scene=...&motion=...", "times": [0, 0.5, ...], "out": ["a.png", ...]}]}
import { readFile } from "node:fs/promises";
import { chromium } from "playwright-core";

const spec = JSON.parse(await readFile(process.argv[2], "utf8"));
const browser = await chromium.launch({
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--use-angle=swiftshader"],
});
let failed = 0;
try {
  const page = await browser.newPage({ viewport: { width: spec.width, height: spec.height }, deviceScaleFactor: 1 });
  page.on("pageerror", (e) => console.error(String(e)));
  for (const job of spec.jobs) {
    await page.goto(`${spec.base}/gallery.html?${job.query}`, { waitUntil: "load" });
    await page.waitForFunction(() => window.__gallery.ready || window.__gallery.error, null, { timeout: 60000 });
    const error = await page.evaluate(() => window.__gallery.error);
    if (error) {
      console.error(`${job.query}: ${error}`);
      failed += 1;
      continue;
    }
    for (let k = 0; k < job.times.length; k++) {
      await page.evaluate((t) => window.__gallery.setTime(t), job.times[k]);
      await page.locator("canvas").screenshot({ path: job.out[k] });
    }
  }
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
