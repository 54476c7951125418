import { chromium } from "playwright-core";
const browser = await chromium.launch({ executablePath: "/usr/bin/chromium", headless: true, args: ["--headless","--no-sandbox","--disable-gpu","--enable-unsafe-swiftshader","--use-angle=swiftshader","--disable-background-networking"] });
const page = await browser.newPage({ viewport: { width: 1440, height: 880 } });
page.on("console", (m) => console.error("console:", m.type(), m.text()));
await page.goto("http://127.0.0.1:8765/");
await page.waitForTimeout(1500);
await page.screenshot({ path: "/work/main/artifacts/web/s0_initial.png" });
for (const name of ["drake_furnished_living_room_composite", "adept_kitchen", "habitat_simple_room"]) {
  await page.selectOption("#scene-select", name);
  await page.waitForFunction(() => window.__goalmotion.sceneBox() !== null && document.querySelector("#scene-info").textContent.includes("triangles") && !document.querySelector("#scene-info").textContent.includes("preparing"), null, { timeout: 60000 });
  await page.waitForTimeout(500);
  await page.screenshot({ path: `/work/main/artifacts/web/s_${name}.png` });
  console.log(name, await page.textContent("#scene-info"), JSON.stringify(await page.evaluate(() => window.__goalmotion.sceneBox())));
}
await browser.close();
