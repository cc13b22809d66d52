// End-to-end test of `artcg serve` in headless Debian Chromium, driven by playwright-core.
//   node tests/browser/e2e.mjs URL OUT_DIR [MOVES]
// Loads the page, moves the mouse across the manifold image, reads what the page decoded,
// clicks to keep (the page POSTs the activity log), saves a screenshot; writes OUT_DIR/e2e.json.
import { join } from "node:path";

import { drive } from "./chromium.mjs";

const [url, out, movesArg] = process.argv.slice(2);
const moves = parseInt(movesArg || "60", 10);

await drive(join(out, "e2e.json"), { viewport: { width: 1200, height: 640 } }, async (page, result) => {
  await page.goto(url);
  await page.waitForFunction(() => window.artcg && window.artcg.ready, null, { timeout: 60000 });
  const box = await page.locator("#manifold").boundingBox();
  for (let i = 0; i < moves; i++) {
    const t = i / (moves - 1);
    await page.mouse.move(box.x + box.width * (0.2 + 0.6 * t), box.y + box.height * (0.5 + 0.3 * Math.sin(6.28 * t)));
  }
  await page.waitForFunction(() => window.artcg.idle === true, null, { timeout: 60000 });
  result.state = await page.evaluate(() => ({
    latent: window.artcg.latent, strands: Array.from(window.artcg.strands), likelihood: window.artcg.likelihood,
    variance: window.artcg.variance, stats: window.artcg.stats, path: window.artcg.path.length,
    cards: { vertices: window.artcg.cards.positions.length / 3, quads: window.artcg.cards.quads.length },
    repaired: Array.from(window.artcg.repaired),
    card_arrays: { positions: Array.from(window.artcg.cards.positions), normals: Array.from(window.artcg.cards.normals),
                   uv: Array.from(window.artcg.cards.uv), quads: window.artcg.cards.quads,
                   colors: Array.from(window.artcg.cards.colors), tangents: Array.from(window.artcg.cards.tangents) },
    obj_lines: window.artcg.objText().split("\n").length,
    readout: document.getElementById("readout").textContent,
  }));
  await page.locator("#manifold").click({ position: { x: box.width * 0.8, y: box.height * 0.5 } });
  await page.waitForFunction(() => window.artcg.posts.length > 0, null, { timeout: 30000 });
  result.posts = await page.evaluate(() => window.artcg.posts);
  result.kept_latent = await page.evaluate(() => window.artcg.records[0].latent);
  result.status = await page.locator("#status").textContent();
  const [download] = await Promise.all([page.waitForEvent("download"), page.click("#glb")]);
  result.glb_name = download.suggestedFilename();
  await download.saveAs(join(out, "hair.glb"));
  await page.screenshot({ path: join(out, "browser.png") });
});
