// The experiment end to end in headless Debian Chromium: `artcg serve --experiment N` shows targets one at a
// time; for each, the mouse moves along a scripted path over the manifold image and clicks.
//   node tests/browser/experiment.mjs URL OUT_DIR PATHS.json
// PATHS.json: one list of [u, v] manifold-image pixels per trial (integers). Writes OUT_DIR/experiment.json
// (the page's records and what it showed) and OUT_DIR/experiment.png (the page during the first trial).
import { readFileSync } from "node:fs";
import { join } from "node:path";

import { drive } from "./chromium.mjs";

const [url, out, pathsFile] = process.argv.slice(2);
const paths = JSON.parse(readFileSync(pathsFile, "utf8"));
await drive(join(out, "experiment.json"), { viewport: { width: 1200, height: 900 } }, async (page, result) => {
  result.trials = [];
  await page.goto(url);
  await page.waitForFunction(() => window.artcg && window.artcg.ready, null, { timeout: 60000 });
  const box = await page.locator("#manifold").boundingBox();
  result.box = box;
  for (const [i, path] of paths.entries()) {
    result.trials.push({ shown: await page.locator("#trial").textContent(),
                         target_src: await page.locator("#target").getAttribute("src") });
    for (const [u, v] of path) await page.mouse.move(box.x + u, box.y + v);
    await page.waitForFunction(() => window.artcg.idle === true, null, { timeout: 60000 });
    if (i === 0) await page.screenshot({ path: join(out, "experiment.png") });
    await page.mouse.down();  // a click where the path ends: no move of its own
    await page.mouse.up();
    await page.waitForFunction((n) => window.artcg.posts.length === n, i + 1, { timeout: 30000 });
  }
  result.posts = await page.evaluate(() => window.artcg.posts);
  result.records = await page.evaluate(() => window.artcg.records.map((r) => ({ ...r, generative_input: null })));
  result.experiment = await page.evaluate(() => window.artcg.experiment);
  result.final_text = await page.locator("#trial").textContent();
});
