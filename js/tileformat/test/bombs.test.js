// Decompression bombs: a golden tile with its body replaced by a zstd frame that inflates far beyond the
// header's raw_len (2 GiB of RLE blocks in about 64 KB), the header and CRC made valid. Every kind must be
// refused with a TileFormatError before it is inflated, and the process stays small (≤ 400 MB peak RSS;
// fzstd allocates what a frame declares, 2 GiB for the first kind). The frames are built here by hand
// (RFC 8878 §3.1.1: frame header, 3-byte block headers, an RLE block regenerates one byte up to 128 KiB).
// tests/server/test_viewer.py sends the same kinds of tile to the viewer in Chromium.

import assert from "node:assert/strict";
import { readFileSync } from "node:fs";
import { dirname, join, resolve } from "node:path";
import { test } from "node:test";
import { fileURLToPath } from "node:url";

import { HEADER_SIZE, TileFormatError, crc32, decodeTile, readHeader, verifyTile } from "../src/index.js";

const here = dirname(fileURLToPath(import.meta.url));
const dir = process.env.SHADOWMATCH_VECTORS || resolve(here, "../../../tests/vectors");
const golden = new Uint8Array(readFileSync(join(dir, "street.smsk")));
const BLOCK = 128 * 1024;
const INFLATED = 2 ** 31; // 2 GiB

function le(n, width) {
  const out = [];
  for (let i = 0; i < width; i++) { out.push(n % 256); n = Math.floor(n / 256); }
  return out;
}

// One zstd frame of `inflated` zero bytes in RLE blocks. `declare`: the content size written in its header
// (null: none, with a 2 GiB window instead).
function rleFrame(inflated, declare) {
  const head = [0x28, 0xb5, 0x2f, 0xfd];
  if (declare === null) head.push(0x00, (21 << 3)); // no content size, window descriptor: 2^(10+21) bytes
  else head.push(0xc0, (17 << 3), ...le(declare, 8)); // 8-byte content size, a 128 KiB window
  const nBlocks = Math.ceil(inflated / BLOCK);
  const out = new Uint8Array(head.length + 4 * nBlocks);
  out.set(head);
  let at = head.length;
  for (let i = 0; i < nBlocks; i++) {
    const size = Math.min(BLOCK, inflated - i * BLOCK);
    const bh = ((size << 3) | (1 << 1) | (i === nBlocks - 1 ? 1 : 0)) >>> 0; // RLE
    out[at] = bh & 255; out[at + 1] = (bh >> 8) & 255; out[at + 2] = (bh >> 16) & 255; out[at + 3] = 0;
    at += 4;
  }
  return out;
}

function withBody(payload, body) {
  const out = new Uint8Array(HEADER_SIZE + body.length + 4);
  out.set(payload.subarray(0, HEADER_SIZE));
  out.set(body, HEADER_SIZE);
  const v = new DataView(out.buffer);
  v.setUint32(44, body.length, true);
  v.setUint32(HEADER_SIZE + body.length, crc32(out, 0, HEADER_SIZE + body.length), true);
  return out;
}

const rawLen = readHeader(golden).rawLen;
const goldenBody = golden.subarray(HEADER_SIZE, HEADER_SIZE + readHeader(golden).bodyLen);
const concat = (a, b) => { const o = new Uint8Array(a.length + b.length); o.set(a); o.set(b, a.length); return o; };
const BOMBS = {
  "declares its 2 GiB": rleFrame(INFLATED, INFLATED),
  "declares no size": rleFrame(INFLATED, null),
  "declares raw_len, inflates to 2 GiB": rleFrame(INFLATED, rawLen),
  "a good frame, then a 2 GiB one": concat(goldenBody, rleFrame(INFLATED, null)),
};

for (const [name, body] of Object.entries(BOMBS)) {
  test(`bomb (${name}) is refused before inflating`, () => {
    const bomb = withBody(golden, body);
    assert.ok(bomb.length < 80_000, `${bomb.length} bytes`);
    const t0 = process.hrtime.bigint();
    assert.throws(() => decodeTile(bomb), TileFormatError);
    // what the frame declares is checked without inflating; a frame lying about its size only fails on decoding
    if (!name.startsWith("declares raw_len")) assert.throws(() => verifyTile(bomb), TileFormatError);
    const ms = Number(process.hrtime.bigint() - t0) / 1e6;
    const peakMb = process.resourceUsage().maxRSS / 1024;
    assert.ok(peakMb <= 400, `peak RSS ${peakMb.toFixed(0)} MB`);
    assert.ok(ms < 2000, `${ms.toFixed(0)} ms`);
  });
}

test("the golden tile still decodes after the frame checks", () => {
  assert.equal(decodeTile(golden).nOutdoor, readHeader(golden).nOutdoor);
});
