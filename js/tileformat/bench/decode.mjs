// Decode speed of the JS decoder: node bench/decode.mjs DIR [REPS]
// DIR holds *.smsk payloads; prints one JSON line: outdoor boundaries/s on one core (CPU time of this
// process, best of REPS), elevations only and elevations + distances. benchmarks/decode_js.py runs it
// beside the Python decoder on the same tiles.
import { readFileSync, readdirSync } from "node:fs";
import { join } from "node:path";

import { decodeTile } from "../src/index.js";

const dir = process.argv[2];
const reps = Number(process.argv[3] || 5);
const payloads = readdirSync(dir).filter((f) => f.endsWith(".smsk")).sort().map((f) => new Uint8Array(readFileSync(join(dir, f))));
const nOut = payloads.reduce((s, p) => s + decodeTile(p).nOutdoor, 0);

function cpuSeconds() {
  const u = process.cpuUsage();
  return (u.user + u.system) / 1e6;
}

function best(fn) {
  let b = Infinity;
  for (let r = 0; r < reps; r++) {
    const t = cpuSeconds();
    fn();
    b = Math.min(b, cpuSeconds() - t);
  }
  return nOut / b;
}

let sink = 0;
const fns = {
  el: () => { for (const p of payloads) sink += decodeTile(p).elDeg[0]; },
  all: () => { for (const p of payloads) { const d = decodeTile(p); sink += d.elDeg[0] + d.distM[0]; } },
  one: () => { for (const p of payloads) { const d = decodeTile(p); for (let k = 0; k < d.nOutdoor; k++) sink += d.boundary(k).elDeg[0]; } },
};
// warm-up of every path first: V8 compiles and optimises the shared hot loops before any is timed
for (let w = 0; w < 3; w++) for (const fn of Object.values(fns)) fn();
const el = best(fns.el);
const all = best(fns.all);
const one = best(fns.one);
console.log(JSON.stringify({ tiles: payloads.length, boundaries: nOut, el_per_s: el, el_dist_per_s: all, per_point_per_s: one,
  node: process.version, sink: Number.isFinite(sink) }));
