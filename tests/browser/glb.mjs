// Render a GLB in headless Debian Chromium with three.js (tests/browser/glb_view.html), driven by playwright-core.
//   node tests/browser/glb.mjs URL OUT_DIR
// URL is the view page with ?glb=...; writes OUT_DIR/glb.json (what three.js loaded) and OUT_DIR/glb.png.
import { join } from "node:path";

import { drive } from "./chromium.mjs";

const [url, out] = process.argv.slice(2);
await drive(join(out, "glb.json"), { viewport: { width: 640, height: 640 } }, async (page, result) => {
  await page.goto(url);
  await page.waitForFunction(() => window.view && window.view.done, null, { timeout: 60000 });
  result.view = await page.evaluate(() => window.view);
  await page.locator("canvas").screenshot({ path: join(out, "glb.png") });
});
