// The shared test vectors (this package's copy in test/vectors/ of the repository's tests/vectors/, both written
// by `python -m tests.support.make_vectors`): every golden
// payload decodes to its expected arrays, every corrupt payload throws the error kind the manifest names.
// Run: `node --test test/` here (pytest runs it too: tests/core/test_vectors.py). $SHADOWMATCH_VECTORS
// points at another vectors folder.

import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join, resolve } from "node:path";
import { test } from "node:test";
import { fileURLToPath } from "node:url";

import {
  BadMagicError, ChecksumError, TileFormatError, TruncatedTileError, UnsupportedVersionError,
  decodeTile, readBoundaries, readHeader, verifyTile,
} from "../src/index.js";

const here = dirname(fileURLToPath(import.meta.url));
const dir = process.env.SHADOWMATCH_VECTORS || resolve(here, "vectors");
const manifest = JSON.parse(readFileSync(join(dir, "manifest.json"), "utf8"));
const tol = manifest.tolerance;
const bytes = (name) => new Uint8Array(readFileSync(join(dir, name)));

const HEADER_KEYS = {
  version: "version", flags: "flags", z: "z", x: "x", y: "y", points_per_side: "pointsPerSide", n_az: "nAz",
  quantum_um: "quantumUm", height_above_ground_q: "heightAboveGroundQ", n_outdoor: "nOutdoor", n_edges: "nEdges",
  n_runs: "nRuns", body_len: "bodyLen", raw_len: "rawLen",
};
const ERROR_CLASS = {
  truncated: TruncatedTileError, bad_magic: BadMagicError, unsupported_version: UnsupportedVersionError,
  checksum: ChecksumError, format: TileFormatError,
};

function close(what, got, want, absTol, relTol = 0) {
  assert.equal(got.length, want.length, `${what}: length`);
  for (let i = 0; i < want.length; i++) {
    const w = want[i] === null ? Infinity : want[i];
    const g = got[i];
    if (w === Infinity || g === Infinity) {
      assert.equal(g, w, `${what}[${i}]: got ${g}, want ${w}`);
      continue;
    }
    const bound = absTol + relTol * Math.abs(w);
    assert.ok(Math.abs(g - w) <= bound, `${what}[${i}]: got ${g}, want ${w} (tolerance ${bound})`);
  }
}

test("the manifest has golden and corrupt vectors of format 1", () => {
  assert.equal(manifest.format_version, 1);
  assert.ok(manifest.golden.length >= 3);
  assert.ok(manifest.corrupt.length >= 10);
  const kinds = new Set(manifest.corrupt.map((c) => c.error));
  for (const k of ["truncated", "bad_magic", "unsupported_version", "checksum", "format"]) assert.ok(kinds.has(k), k);
});

for (const g of manifest.golden) {
  test(`golden ${g.name}: ${g.about.slice(0, 60)}…`, () => {
    const want = JSON.parse(readFileSync(join(dir, g.expected), "utf8"));
    const payload = bytes(g.payload);
    const h = readHeader(payload);
    for (const [k, js] of Object.entries(HEADER_KEYS)) assert.equal(h[js], want.header[k], `header.${k}`);
    assert.deepEqual(verifyTile(payload, { z: h.z, x: h.x, y: h.y }), h);
    assert.throws(() => verifyTile(payload, { z: h.z, x: h.x + 1, y: h.y }), TileFormatError);

    const tb = readBoundaries(payload);
    assert.equal(Array.from(tb.outdoor).join(""), want.outdoor);
    assert.deepEqual(Array.from(tb.pointIndex), want.point_index);
    assert.deepEqual(Array.from(tb.runCounts), want.run_counts);
    assert.deepEqual(Array.from(tb.runLengths), want.run_lengths);
    assert.deepEqual(Array.from(tb.runEdges), want.run_edges);
    // inputs: integers times the quantum, the same double arithmetic as the Python codec
    close("ground_h_m", tb.groundHM, want.ground_h_m, 1e-12);
    close("edges_m", tb.edgesM, want.edges_m.flat(), 1e-9);

    const d = decodeTile(payload);
    assert.equal(d.nOutdoor, want.point_index.length);
    close("lon_deg", d.lonDeg, want.lon_deg, tol.lonlat_deg_abs);
    close("lat_deg", d.latDeg, want.lat_deg, tol.lonlat_deg_abs);
    close("east_m", d.eastM, want.east_m, tol.position_m_abs);
    close("north_m", d.northM, want.north_m, tol.position_m_abs);
    assert.ok(d.elDeg instanceof Float32Array && d.distM instanceof Float32Array);
    close("el_deg", d.elDeg, want.el_deg.flat(), tol.el_deg_abs);
    close("dist_m", d.distM, want.dist_m.flat(), 0, tol.dist_m_rel);
    // one point at a time gives the same rows
    for (let k = 0; k < d.nOutdoor; k++) {
      const one = d.boundary(k);
      assert.deepEqual(one.elDeg, d.elDeg.subarray(k * d.nAz, (k + 1) * d.nAz));
      assert.deepEqual(one.distM, d.distM.subarray(k * d.nAz, (k + 1) * d.nAz));
      assert.equal(d.outdoorIndex(d.pointIndex[k]), k);
    }
  });
}

for (const c of manifest.corrupt) {
  test(`corrupt ${c.name} → ${c.error}`, () => {
    const payload = bytes(c.payload);
    let caught = null;
    try {
      decodeTile(payload);
    } catch (exc) {
      caught = exc;
    }
    assert.ok(caught instanceof TileFormatError, `${c.about}: expected a TileFormatError, got ${caught}`);
    assert.equal(caught.kind, c.error, `${c.about}: ${caught.message}`);
    assert.ok(caught instanceof ERROR_CLASS[c.error]);
    if (c.error === "format") {
      for (const sub of [TruncatedTileError, BadMagicError, UnsupportedVersionError, ChecksumError]) {
        assert.ok(!(caught instanceof sub), `${c.name}: ${caught.name} is more specific than "format"`);
      }
    }
  });
}

test("payload types: ArrayBuffer and DataView decode like Uint8Array", () => {
  const p = bytes(manifest.golden[0].payload);
  const a = decodeTile(p).elDeg;
  assert.deepEqual(decodeTile(p.slice().buffer).elDeg, a);
  assert.deepEqual(decodeTile(new DataView(p.slice().buffer)).elDeg, a);
  assert.throws(() => decodeTile("SMSK"), TypeError);
});
