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

function rate(fn) {
  fn(); // warm-up: let V8 compile the hot loops first
  let best = Infinity;
  for (let r = 0; r < reps; r++) {
    const t = cpuSeconds();
    fn();
    best = Math.min(best, cpuSeconds() - t);
  }
  return nOut / best;
}

let sink = 0;
const el = rate(() => { for (const p of payloads) sink += decodeTile(p).elDeg[0]; });
const all = rate(() => { for (const p of payloads) { const d = decodeTile(p); sink += d.elDeg[0] + d.distM[0]; } });
const one = rate(() => { for (const p of payloads) { const d = decodeTile(p); for (let k = 0; k < d.nOutdoor; k++) sink += d.boundary(k).elDeg[0]; } });
console.log(JSON.stringify({ tiles: payloads.length, boundaries: nOut, el_per_s: el, el_dist_per_s: all, per_point_per_s: one,
  node: process.version, sink: Number.isFinite(sink) }));
