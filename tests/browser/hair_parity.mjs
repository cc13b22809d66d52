// Run artcg/hosts/web/hair.js (the page's scalp repair and cards) in Node on cases written by tests/test_browser.py.
//   node tests/browser/hair_parity.mjs IN.json OUT.json
import { readFileSync, writeFileSync } from "node:fs";
import { cardMesh, hairCards, pushOutside } from "../../artcg/hosts/web/hair.js";

const [input, output] = process.argv.slice(2);
const { S, P, C, R, strands, cases } = JSON.parse(readFileSync(input, "utf8"));
const out = cases.map(({ margin, smooth, refine, cards, min_length, plans, lod }) => {
  const { strands: repaired, report } = pushOutside(Float64Array.from(strands), S, P, C, R, margin, smooth, refine);
  // a case with cards.cap is the whole card mesh (Generator.card_mesh: the layers' cards in the atlas, the
  // base cap), with the layers' plans (Generator.card_plan, the children's places) from Python
  const c = cards.cap === undefined ? hairCards(repaired, S, P, C, R, cards, min_length)
    : cardMesh(repaired, S, P, C, R, cards, min_length, plans, undefined, lod);
  return { repaired: Array.from(repaired), report, positions: Array.from(c.positions), normals: Array.from(c.normals),
           uv: Array.from(c.uv), quads: c.quads, colors: c.colors && Array.from(c.colors),
           tangents: c.tangents && Array.from(c.tangents) };
});
writeFileSync(output, JSON.stringify(out));
