// Render a GLB in headless Debian Chromium with three.js (tests/browser/glb_view.html), driven by playwright-core.
//   node tests/browser/glb.mjs URL OUT_DIR
// URL is the view page with ?glb=...; writes OUT_DIR/glb.json (what three.js loaded) and OUT_DIR/glb.png.
import { writeFileSync } from "node:fs";
import { join } from "node:path";

import { launch } from "./chromium.mjs";

const [url, out] = process.argv.slice(2);
const browser = await launch();
const result = { console: [], errors: [] };
try {
  const page = await browser.newPage({ viewport: { width: 640, height: 640 } });
  page.on("console", (m) => result.console.push(`${m.type()}: ${m.text()}`));
  page.on("pageerror", (e) => result.errors.push(String(e)));
  await page.goto(url);
  await page.waitForFunction(() => window.view && window.view.done, null, { timeout: 60000 });
  result.view = await page.evaluate(() => window.view);
  await page.locator("canvas").screenshot({ path: join(out, "glb.png") });
} catch (e) {
  result.failure = String(e && e.stack || e);
} finally {
  await browser.close();
}
writeFileSync(join(out, "glb.json"), JSON.stringify(result));
if (result.failure) { console.error(result.failure); process.exit(1); }
