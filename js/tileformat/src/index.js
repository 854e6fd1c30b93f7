// Decoder of shadowmatch skymask tiles, format versions 1, 2 and 3 (docs/tile-format.md is the spec;
// core/shadowmatch/core/tileformat.py is the reference codec). Bytes in, typed arrays out; no I/O.
//
//   import { decodeTile } from "@shadowmatch/tileformat";
//   const tile = decodeTile(new Uint8Array(await (await fetch(url)).arrayBuffer()));
//   tile.elDeg        // Float32Array, nOutdoor × nAz, row-major: boundary elevation [deg]
//   tile.boundary(k)  // { elDeg, distM } of outdoor point k only (cheap: one point's runs)
//
// Errors are thrown as TileFormatError subclasses with a `kind` the shared test vectors name:
// "truncated", "bad_magic", "unsupported_version", "checksum", "format".

import { decompress } from "fzstd";

export const MAGIC = "SMSK";
export const FORMAT_VERSION = 1;
export const FORMAT_VERSIONS = [1, 2, 3];
// A version 2 tile with at least this many edges stores its run edges as whole 2-byte values, not byte planes
// (docs/tile-format.md §7).
export const INTERLEAVED_IDS_MIN_EDGES = 256;
export const HEADER_SIZE = 52;
const CRC_SIZE = 4;
const MAX_RAW = 256 * 1024 * 1024;
const MAX_BINS = 2 ** 28; // n_outdoor · n_az: a GiB of float32 elevations (tile-format.md §4)

// --- errors ---------------------------------------------------------------------------------------

export class TileFormatError extends Error {
  constructor(message, kind = "format") {
    super(message);
    this.name = "TileFormatError";
    this.kind = kind;
  }
}
export class TruncatedTileError extends TileFormatError {
  constructor(message) { super(message, "truncated"); this.name = "TruncatedTileError"; }
}
export class BadMagicError extends TileFormatError {
  constructor(message) { super(message, "bad_magic"); this.name = "BadMagicError"; }
}
export class UnsupportedVersionError extends TileFormatError {
  constructor(message) { super(message, "unsupported_version"); this.name = "UnsupportedVersionError"; }
}
export class ChecksumError extends TileFormatError {
  constructor(message) { super(message, "checksum"); this.name = "ChecksumError"; }
}

// --- CRC-32 (ISO-HDLC, as zlib's crc32) -------------------------------------------------------------

const CRC_TABLE = (() => {
  const t = new Uint32Array(256);
  for (let n = 0; n < 256; n++) {
    let c = n;
    for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
    t[n] = c >>> 0;
  }
  return t;
})();

/** CRC-32 of bytes[start, end) as an unsigned 32-bit number. */
export function crc32(bytes, start = 0, end = bytes.length) {
  let c = 0xffffffff;
  for (let i = start; i < end; i++) c = CRC_TABLE[(c ^ bytes[i]) & 0xff] ^ (c >>> 8);
  return (c ^ 0xffffffff) >>> 0;
}

// --- header ---------------------------------------------------------------------------------------

function asBytes(payload) {
  if (payload instanceof Uint8Array) return payload;
  if (payload instanceof ArrayBuffer) return new Uint8Array(payload);
  if (ArrayBuffer.isView(payload)) return new Uint8Array(payload.buffer, payload.byteOffset, payload.byteLength);
  throw new TypeError("a tile payload must be a Uint8Array, an ArrayBuffer or a typed-array view");
}

// The body's length; for version 3 its fixed part (the rest: 2 bytes per new edge, 6 per exception).
function rawLength(nSide, nOutdoor, nEdges, nRuns, version) {
  if (version === 3) return Math.ceil((nSide * nSide) / 8) + 4 * nOutdoor + 24 * nEdges + 48 + 4 * nOutdoor;
  const common = Math.ceil((nSide * nSide) / 8) + 4 * nOutdoor + 24 * nEdges + 2 * nOutdoor + 2 * nRuns;
  return version === 1 ? common + 2 * nRuns : common + 48 + 2 * (nRuns - nOutdoor);
}

/**
 * Parse and check a payload's header and checksum (docs/tile-format.md §4, steps 1-4), in the order the
 * spec gives, without decompressing the body.
 */
export function readHeader(payload) {
  const b = asBytes(payload);
  if (b.length < 6) throw new TruncatedTileError(`payload of ${b.length} bytes is too short for a tile header`);
  const magic = String.fromCharCode(b[0], b[1], b[2], b[3]);
  if (magic !== MAGIC) throw new BadMagicError(`not a shadowmatch tile: magic is ${JSON.stringify(magic)}, expected "SMSK"`);
  const v = new DataView(b.buffer, b.byteOffset, b.byteLength);
  const version = v.getUint16(4, true);
  if (!FORMAT_VERSIONS.includes(version)) {
    throw new UnsupportedVersionError(
      `tile format version ${version} is not supported (this code reads versions ${FORMAT_VERSIONS.join(", ")})`);
  }
  if (b.length < HEADER_SIZE + CRC_SIZE) {
    throw new TruncatedTileError(`payload of ${b.length} bytes is shorter than the ${HEADER_SIZE}-byte header`);
  }
  const h = {
    version,
    flags: v.getUint16(6, true),
    z: v.getUint8(8),
    x: v.getUint32(12, true),
    y: v.getUint32(16, true),
    pointsPerSide: v.getUint16(20, true),
    nAz: v.getUint16(22, true),
    quantumUm: v.getUint32(24, true),
    heightAboveGroundQ: v.getInt32(28, true),
    nOutdoor: v.getUint32(32, true),
    nEdges: v.getUint32(36, true),
    nRuns: v.getUint32(40, true),
    bodyLen: v.getUint32(44, true),
    rawLen: v.getUint32(48, true),
  };
  const expected = HEADER_SIZE + h.bodyLen + CRC_SIZE;
  if (b.length < expected) throw new TruncatedTileError(`payload is ${b.length} bytes but its header says ${expected}`);
  if (b.length > expected) throw new TileFormatError(`payload has ${b.length - expected} trailing bytes after the checksum`);
  const tileName = `${h.z}/${h.x}/${h.y}`;
  if (crc32(b, 0, expected - CRC_SIZE) !== v.getUint32(expected - CRC_SIZE, true)) {
    throw new ChecksumError(`tile ${tileName}: checksum mismatch, the payload is corrupt`);
  }
  if (h.flags !== 0) throw new UnsupportedVersionError(`tile flags 0x${h.flags.toString(16)} are not supported by format version ${h.version}`);
  const lim = 2 ** h.z;
  if (h.z > 30 || h.x >= lim || h.y >= lim || h.pointsPerSide < 2 || h.nAz < 1 || h.quantumUm < 1) {
    throw new TileFormatError(`header values out of range (z=${h.z}, x=${h.x}, y=${h.y}, N=${h.pointsPerSide}, n_az=${h.nAz})`);
  }
  const fixed = rawLength(h.pointsPerSide, h.nOutdoor, h.nEdges, h.nRuns, h.version);
  if (h.nOutdoor * h.nAz > MAX_BINS) {
    throw new TileFormatError(`header: ${h.nOutdoor} outdoor points × ${h.nAz} bins is more than the ${MAX_BINS} bins a tile may hold`);
  }
  if (h.nOutdoor > h.pointsPerSide * h.pointsPerSide || h.rawLen > MAX_RAW || (h.version >= 2 && h.nRuns < h.nOutdoor)
      || (h.version === 3 && h.nRuns > h.nOutdoor * h.nAz)
      || (h.version < 3 ? h.rawLen !== fixed : h.rawLen < fixed || (h.rawLen - fixed) % 2 !== 0)) {
    throw new TileFormatError("header counts are inconsistent with each other");
  }
  checkFrame(b, HEADER_SIZE, HEADER_SIZE + h.bodyLen, h.rawLen, tileName);
  h.quantumM = h.quantumUm * 1e-6;
  h.heightAboveGroundM = h.heightAboveGroundQ * h.quantumM;
  return h;
}

// The body must be exactly one zstd frame that declares rawLen as its content size (docs/tile-format.md §3),
// read without inflating anything (RFC 8878 §3.1.1: the frame header, then each block's 3-byte header): a
// frame that declares more (a decompression bomb) or nothing, or bytes after the frame, are refused here. So
// fzstd, which allocates what the frame declares and decodes every frame it is given, allocates rawLen.
function checkFrame(b, start, end, rawLen, name) {
  const bad = (what) => new TileFormatError(`tile ${name}: ${what}`);
  if (end - start < 6 || b[start] !== 0x28 || b[start + 1] !== 0xb5 || b[start + 2] !== 0x2f || b[start + 3] !== 0xfd) {
    throw bad("the body is not a zstd frame");
  }
  const fhd = b[start + 4];
  if (fhd & 8) throw bad("the zstd frame header has its reserved bit set");
  const single = (fhd >> 5) & 1;
  let at = start + 5 + (single ? 0 : 1) + [0, 1, 2, 4][fhd & 3];
  const fcsBytes = [single, 2, 4, 8][fhd >> 6];
  let declared = -1;
  if (fcsBytes) {
    if (at + fcsBytes > end) throw bad("the zstd frame header is truncated");
    declared = 0;
    for (let i = fcsBytes - 1; i >= 0; i--) declared = declared * 256 + b[at + i];
    if (fcsBytes === 2) declared += 256;
  }
  at += fcsBytes;
  if (declared !== rawLen) {
    const said = declared < 0 ? "no content size" : `a content size of ${declared} bytes`;
    throw bad(`its zstd frame declares ${said}, the header raw_len ${rawLen}: refused before inflating`);
  }
  for (;;) { // Last_Block (1 bit), Block_Type (2), Block_Size (21); an RLE block holds one byte
    if (at + 3 > end) throw bad("the zstd frame ends inside a block");
    const bh = b[at] | (b[at + 1] << 8) | (b[at + 2] << 16);
    const kind = (bh >> 1) & 3;
    if (kind === 3) throw bad("the zstd frame has a block of the reserved type");
    at += 3 + (kind === 1 ? 1 : bh >>> 3);
    if (bh & 1) break;
  }
  at += 4 * ((fhd >> 2) & 1); // the content checksum, when the frame has one
  if (at > end) throw bad(`the zstd frame is truncated (${at - start} bytes, the body ${end - start})`);
  if (at < end) throw bad(`the body has ${end - at} bytes after its zstd frame (one frame only)`);
}

/** Header and checksum check; with `expect` ({z, x, y}), also that the payload is that tile. */
export function verifyTile(payload, expect) {
  const h = readHeader(payload);
  if (expect && (h.z !== expect.z || h.x !== expect.x || h.y !== expect.y)) {
    throw new TileFormatError(`payload is for tile ${h.z}/${h.x}/${h.y}, not ${expect.z}/${expect.x}/${expect.y}`);
  }
  return h;
}

// --- body -----------------------------------------------------------------------------------------

// Planes of `width`-byte unsigned little-endian values: all lowest bytes first, then the next, ...
function unplanes2(raw, off, count, out) {
  for (let i = 0; i < count; i++) out[i] = raw[off + i] | (raw[off + count + i] << 8);
  return out;
}

// Whole little-endian 2-byte values, one after another (a version 2 tile's run edges when it has at least
// INTERLEAVED_IDS_MIN_EDGES edges).
function unpack2(raw, off, count, out) {
  for (let i = 0; i < count; i++) out[i] = raw[off + 2 * i] | (raw[off + 2 * i + 1] << 8);
  return out;
}

// Planes of 4-byte values, each a zigzag-coded delta: returns the running sums times `scale`.
function unplanesDeltaZigzag(raw, off, count, scale, out, stride = 1, col = 0) {
  const c2 = 2 * count;
  const c3 = 3 * count;
  let acc = 0;
  for (let i = 0; i < count; i++) {
    const o = off + i;
    const u = (raw[o] | (raw[o + count] << 8) | (raw[o + c2] << 16) | (raw[o + c3] << 24)) >>> 0;
    acc += (u >>> 1) ^ -(u & 1);
    out[i * stride + col] = acc * scale;
  }
  return out;
}

/**
 * The stored arrays of a tile: outdoor mask, ground heights, edge table and runs, checked for
 * consistency (spec §4 steps 5-6). Edge indices are 0-based, -1 for open sky.
 */
export function readBoundaries(payload) {
  const b = asBytes(payload);
  const h = readHeader(b);
  const name = `${h.z}/${h.x}/${h.y}`;
  let raw;
  try {
    // (fzstd allocates the output from the frame's content size, checked to be rawLen by readHeader; passing a
    // buffer of rawLen is slower)
    raw = decompress(b.subarray(HEADER_SIZE, HEADER_SIZE + h.bodyLen));
  } catch (exc) {
    throw new TileFormatError(`tile ${name}: compressed body does not decode: ${exc && exc.message}`);
  }
  if (raw.length !== h.rawLen) {
    throw new TileFormatError(`tile ${name}: body decodes to ${raw.length} bytes, header says ${h.rawLen}`);
  }
  const n = h.pointsPerSide;
  const nPoints = n * n;
  const outdoor = new Uint8Array(nPoints);
  const pointIndex = new Int32Array(h.nOutdoor);
  let nOut = 0;
  for (let i = 0; i < nPoints; i++) {
    const bit = (raw[i >> 3] >> (7 - (i & 7))) & 1; // most significant bit first
    outdoor[i] = bit;
    if (bit) {
      if (nOut < h.nOutdoor) pointIndex[nOut] = i;
      nOut++;
    }
  }
  if (nOut !== h.nOutdoor) {
    throw new TileFormatError(`tile ${name}: inconsistent contents: outdoor mask has ${nOut} points, header says ${h.nOutdoor}`);
  }
  const q = h.quantumM;
  let off = Math.ceil(nPoints / 8);
  const groundHM = unplanesDeltaZigzag(raw, off, h.nOutdoor, q, new Float64Array(h.nOutdoor));
  off += 4 * h.nOutdoor;
  const edgesM = new Float64Array(6 * h.nEdges); // row-major (nEdges, 6): x1 y1 z1 x2 y2 z2
  for (let c = 0; c < 6; c++) {
    unplanesDeltaZigzag(raw, off, h.nEdges, q, edgesM, 6, c);
    off += 4 * h.nEdges;
  }
  let runCounts, runLengths, runEdges;
  if (h.version === 3) {
    ({ runCounts, runLengths, runEdges } = envelopeRuns(h, name, raw, off, pointIndex, groundHM, edgesM));
  } else if (h.version === 1) {
    runCounts = unplanes2(raw, off, h.nOutdoor, new Int32Array(h.nOutdoor));
    off += 2 * h.nOutdoor;
    runLengths = unplanes2(raw, off, h.nRuns, new Int32Array(h.nRuns));
    off += 2 * h.nRuns;
    runEdges = unplanes2(raw, off, h.nRuns, new Int32Array(h.nRuns));
  } else {
    runCounts = unplanes2(raw, off, h.nOutdoor, new Int32Array(h.nOutdoor));
    off += 2 * h.nOutdoor;
    const dv = new DataView(raw.buffer, raw.byteOffset, raw.byteLength);
    const frame = new Float64Array(6);
    for (let i = 0; i < 6; i++) frame[i] = dv.getFloat64(off + 8 * i, true);
    off += 48;
    const nRes = h.nRuns - h.nOutdoor;
    const res = unplanes2(raw, off, nRes, new Int32Array(nRes));
    for (let i = 0; i < nRes; i++) res[i] = (res[i] >>> 1) ^ -(res[i] & 1);
    off += 2 * nRes;
    const read = h.nEdges >= INTERLEAVED_IDS_MIN_EDGES ? unpack2 : unplanes2;
    runEdges = read(raw, off, h.nRuns, new Int32Array(h.nRuns));
    runLengths = predictedLengths(h, name, pointIndex, groundHM, edgesM, runCounts, runEdges, frame, res);
  }
  // consistency: counts sum to nRuns, each point's runs cover nAz bins, edge ids within the table
  const runStart = new Int32Array(h.nOutdoor + 1);
  let r = 0;
  for (let k = 0; k < h.nOutdoor; k++) {
    const cnt = runCounts[k];
    if (cnt < 1) throw new TileFormatError(`tile ${name}: inconsistent contents: outdoor point ${k} has no run`);
    runStart[k] = r;
    if (r + cnt > h.nRuns) throw new TileFormatError(`tile ${name}: inconsistent contents: run counts add up to more than ${h.nRuns}`);
    let bins = 0;
    for (let j = r; j < r + cnt; j++) {
      if (runLengths[j] < 1) throw new TileFormatError(`tile ${name}: inconsistent contents: a run of 0 bins`);
      bins += runLengths[j];
      const e = runEdges[j] - 1;
      if (e >= h.nEdges) throw new TileFormatError(`tile ${name}: inconsistent contents: edge ${e} beyond the table of ${h.nEdges}`);
      runEdges[j] = e;
    }
    if (bins !== h.nAz) {
      throw new TileFormatError(`tile ${name}: inconsistent contents: point ${k}'s runs cover ${bins} bins, not n_az = ${h.nAz}`);
    }
    r += cnt;
  }
  runStart[h.nOutdoor] = r;
  if (r !== h.nRuns) throw new TileFormatError(`tile ${name}: inconsistent contents: run counts add up to ${r}, header says ${h.nRuns}`);
  return { header: h, outdoor, pointIndex, groundHM, edgesM, runCounts, runLengths, runEdges, runStart };
}

// --- format 2: run ends predicted from the edges (docs/tile-format.md §7, core/tiles/runpredict.py) ------------
// Every operation as the spec states it: the same bits as the Python decoders. The arctangent runs in float32:
// each operation is rounded to float32 (Math.fround; an operation on float32 values done in float64 and then
// rounded is the correctly rounded float32 result), the rest in float64.

const PI = Math.PI;
const TWO_PI = 2.0 * Math.PI;
const f32 = Math.fround;
const PI32 = f32(Math.PI);
const HALF_PI32 = f32(0.5 * Math.PI);
const C0 = f32(0.99999934), C1 = f32(-0.33329861), C2 = f32(0.19946564), C3 = f32(-0.13908623);
const C4 = f32(0.0964218), C5 = f32(-0.05591209), C6 = f32(0.0218628), C7 = f32(-0.00405452);

function atan2Poly(y64, x64) {
  const x = f32(x64), y = f32(y64);
  const ax = Math.abs(x), ay = Math.abs(y);
  const mx = ax > ay ? ax : ay;
  if (mx === 0) return 0.0;
  const a = f32((ax < ay ? ax : ay) / mx);
  const z = f32(a * a);
  let r = f32(C7 * z);
  r = f32(f32(r + C6) * z);
  r = f32(f32(r + C5) * z);
  r = f32(f32(r + C4) * z);
  r = f32(f32(r + C3) * z);
  r = f32(f32(r + C2) * z);
  r = f32(f32(r + C1) * z);
  r = f32(f32(r + C0) * a);
  if (ay > ax) r = f32(HALF_PI32 - r);
  if (x < 0) r = f32(PI32 - r);
  if (y < 0) r = -r;
  return r;
}

function wrap(d, lo) {
  while (d >= lo + TWO_PI) d -= TWO_PI;
  while (d < lo) d += TWO_PI;
  return d;
}

// The run lengths of a format-2 tile: each run's end (but each point's last) is its predicted end plus its
// residual, modulo nAz. Checks first what keeps the prediction inside the arrays.
function predictedLengths(h, name, pointIndex, groundHM, edgesM, runCounts, runEdges, frame, res) {
  const bad = (what) => new TileFormatError(`tile ${name}: ${what}`);
  for (let i = 0; i < 6; i++) {
    if (!Number.isFinite(frame[i]) || Math.abs(frame[i]) > 1e12) throw bad("its prediction frame is not finite or out of range");
  }
  let total = 0;
  for (let k = 0; k < h.nOutdoor; k++) {
    if (runCounts[k] < 1) throw bad(`inconsistent contents: outdoor point ${k} has no run`);
    total += runCounts[k];
  }
  if (total !== h.nRuns) throw bad(`inconsistent contents: run counts add up to ${total}, header says ${h.nRuns}`);
  for (let j = 0; j < h.nRuns; j++) {
    if (runEdges[j] - 1 >= h.nEdges) throw bad(`inconsistent contents: edge ${runEdges[j] - 1} beyond the table of ${h.nEdges}`);
  }
  const nAz = h.nAz;
  const hiRes = Math.floor(nAz / 2), loRes = -Math.floor((nAz - 1) / 2);
  for (let i = 0; i < res.length; i++) {
    if (res[i] > hiRes || res[i] < loRes) throw bad("a run-end residual lies outside (-n_az/2, n_az/2]");
  }
  const q = h.quantumM;
  const eq = new Float64Array(edgesM.length);
  for (let i = 0; i < edgesM.length; i++) eq[i] = Math.round(edgesM[i] / q);
  const n = h.pointsPerSide;
  const [e0, n0, ce, cn, re, rn] = frame;
  const inv = nAz / TWO_PI;
  const out = new Int32Array(h.nRuns);
  // per run: near and far end azimuths (clockwise) and the line's α, β
  const near = new Float64Array(h.nRuns), far = new Float64Array(h.nRuns);
  const al = new Float64Array(h.nRuns), be = new Float64Array(h.nRuns);
  let r = 0, qi = 0;
  for (let k = 0; k < h.nOutdoor; k++) {
    const gi = pointIndex[k];
    const row = Math.floor(gi / n), col = gi - row * n;
    const px = (e0 + col * ce) + row * re;
    const py = (n0 + col * cn) + row * rn;
    const pz = Math.round(groundHM[k] / q) + h.heightAboveGroundQ;
    const cnt = runCounts[k];
    for (let j = r; j < r + cnt; j++) {
      const e = runEdges[j] - 1;
      if (e < 0) { near[j] = 0; far[j] = 0; al[j] = 0; be[j] = 0; continue; }
      const o = 6 * e;
      const ax = eq[o] - px, ay = eq[o + 1] - py, ha = eq[o + 2] - pz;
      const ex = eq[o + 3] - eq[o], ey = eq[o + 4] - eq[o + 1], dz = eq[o + 5] - eq[o + 2];
      const p0 = atan2Poly(ax, ay);
      const p1 = atan2Poly(eq[o + 3] - px, eq[o + 4] - py);
      const cw = wrap(p1 - p0, -PI) >= 0.0;
      near[j] = cw ? p0 : p1;
      far[j] = cw ? p1 : p0;
      const cross = ax * ey - ay * ex;
      if (Math.abs(cross) < 1e-12) { al[j] = 0; be[j] = 0; continue; }
      const rr = 1.0 / cross;
      al[j] = (ha * ey - dz * ay) * rr;
      be[j] = (dz * ax - ha * ex) * rr;
    }
    let prev = 0;
    for (let j = r; j < r + cnt - 1; j++) {
      const a = runEdges[j] - 1, b = runEdges[j + 1] - 1;
      const fa = far[j], nb = near[j + 1], fb = far[j + 1];
      const endA = Math.floor(fa * inv - 0.5) + 1;
      const startB = Math.ceil(nb * inv - 0.5);
      let pred;
      if (a < 0) pred = b < 0 ? 0 : startB;
      else if (b < 0) pred = endA;
      else {
        const s = wrap(fa - nb, -PI);
        const chi = -atan2Poly(be[j + 1] - be[j], al[j + 1] - al[j]);
        const c = wrap(chi - nb, 0.0);
        if (s < 0.0) pred = endA;
        else if (c > PI) pred = startB;
        else if (c < s && c <= wrap(fb - nb, -PI)) pred = Math.floor(chi * inv - 0.5) + 1;
        else pred = endA;
      }
      const end = ((((pred + res[qi++]) % nAz) + nAz) % nAz);
      out[j] = end - prev;
      prev = end;
    }
    out[r + cnt - 1] = nAz - prev;
    r += cnt;
  }
  return out;
}

// --- format 3: each boundary predicted from the point north of it (docs/tile-format.md §9, core/tiles/envelope.py)
// The bins' sines and cosines from the spec's polynomial (not Math.sin: its last bit differs between engines),
// the candidates' lines and arctangents as format 2's, the same bits as the Python decoders.

const SIN_P = [-1 / 6, 1 / 120, -1 / 5040, 1 / 362880, -1 / 39916800, 1 / 6227020800, -1 / 1307674368000,
  1 / 355687428096000];
const COS_P = [-1 / 2, 1 / 24, -1 / 720, 1 / 40320, -1 / 3628800, 1 / 479001600, -1 / 87178291200,
  1 / 20922789888000, -1 / 6402373705728000];

/** sin θ and cos θ of the bin centres θ_k = (k + 1/2)·2π/nAz, as docs/tile-format.md §9 specifies them. */
export function binSinCos(nAz) {
  const sin = new Float64Array(nAz), cos = new Float64Array(nAz);
  for (let k = 0; k < nAz; k++) {
    const w = 8 * k + 4; // θ in units of π/(4·nAz)
    const q = Math.floor((w + nAz) / (2 * nAz)); // (exact: integers far below 2^53)
    const d = ((w - 2 * nAz * q) / nAz) * (Math.PI / 4);
    const z = d * d;
    let ps = SIN_P[SIN_P.length - 1];
    for (let i = SIN_P.length - 2; i >= 0; i--) ps = ps * z + SIN_P[i];
    const sd = d + (d * z) * ps;
    let pc = COS_P[COS_P.length - 1];
    for (let i = COS_P.length - 2; i >= 0; i--) pc = pc * z + COS_P[i];
    const cd = 1.0 + z * pc;
    const quad = q % 4;
    sin[k] = quad === 0 ? sd : quad === 1 ? cd : quad === 2 ? -sd : -cd;
    cos[k] = quad === 0 ? cd : quad === 1 ? -sd : quad === 2 ? -cd : sd;
  }
  return { sin, cos };
}

// A version 3 tile's runs (edges +1, 0 = open sky, as the other versions read them) from its streams.
function envelopeRuns(h, name, raw, off, pointIndex, groundHM, edgesM) {
  const bad = (what) => new TileFormatError(`tile ${name}: ${what}`);
  const dv = new DataView(raw.buffer, raw.byteOffset, raw.byteLength);
  const frame = new Float64Array(6);
  for (let i = 0; i < 6; i++) frame[i] = dv.getFloat64(off + 8 * i, true);
  off += 48;
  for (let i = 0; i < 6; i++) {
    if (!Number.isFinite(frame[i]) || Math.abs(frame[i]) > 1e12) throw bad("its prediction frame is not finite or out of range");
  }
  const nOut = h.nOutdoor, nAz = h.nAz, nE = h.nEdges;
  const fixed = rawLength(h.pointsPerSide, nOut, nE, h.nRuns, 3);
  const readIds = nE >= INTERLEAVED_IDS_MIN_EDGES ? unpack2 : unplanes2;
  const newCounts = unplanes2(raw, off, nOut, new Int32Array(nOut));
  off += 2 * nOut;
  let nNew = 0;
  for (let k = 0; k < nOut; k++) nNew += newCounts[k];
  if (fixed + 2 * nNew > h.rawLen) throw bad("its new-edge counts add up to more than the body holds");
  const newEdges = readIds(raw, off, nNew, new Int32Array(nNew));
  off += 2 * nNew;
  const excCounts = unplanes2(raw, off, nOut, new Int32Array(nOut));
  off += 2 * nOut;
  let nExc = 0;
  for (let k = 0; k < nOut; k++) nExc += excCounts[k];
  if (fixed + 2 * nNew + 6 * nExc !== h.rawLen) throw bad("its new-edge and exception counts do not match raw_len");
  const excBin = unplanes2(raw, off, nExc, new Int32Array(nExc));
  const excLen = unplanes2(raw, off + 2 * nExc, nExc, new Int32Array(nExc));
  const excEdge = readIds(raw, off + 4 * nExc, nExc, new Int32Array(nExc));
  for (let w = 0; w < nNew; w++) {
    if (newEdges[w] >= nE) throw bad("inconsistent contents: a new edge is not in the edge table");
  }
  for (let k = 0, w = 0; k < nOut; k++) {
    for (let end = w + excCounts[k], prevEnd = 0; w < end; w++) {
      excEdge[w] -= 1;
      if (excEdge[w] >= nE) throw bad("inconsistent contents: an exception's edge is not in the edge table");
      if (excLen[w] < 1 || excBin[w] + excLen[w] > nAz) throw bad("inconsistent contents: an exception is empty or reaches past bin n_az");
      if (excBin[w] < prevEnd) throw bad("inconsistent contents: a point's exceptions overlap or are out of order");
      prevEnd = excBin[w] + excLen[w];
    }
  }
  const q = h.quantumM;
  const eq = new Float64Array(edgesM.length);
  for (let i = 0; i < edgesM.length; i++) eq[i] = Math.round(edgesM[i] / q);
  const { sin: S, cos: C } = binSinCos(nAz);
  const n = h.pointsPerSide;
  const [e0, n0, ce, cn, re, rn] = frame;
  const inv = nAz / TWO_PI;
  let maxNew = 0;
  for (let k = 0; k < nOut; k++) maxNew = Math.max(maxNew, newCounts[k]);
  const cand = new Int32Array(nAz + maxNew);
  const best = new Float64Array(nAz), idx = new Int32Array(nAz), fe = new Int32Array(nAz);
  const won = new Uint8Array(nAz + maxNew);
  const colWin = new Int32Array(n * nAz), colCnt = new Int32Array(n), colRow = new Int32Array(n).fill(-2);
  const mark = new Int32Array(Math.max(nE, 1)).fill(-1);
  const runCounts = new Int32Array(nOut);
  let lengths = new Int32Array(Math.min(h.nRuns, 128 * nOut + 64)), edges = new Int32Array(lengths.length);
  let nRuns = 0;
  for (let i = 0, w0 = 0, x0 = 0; i < nOut; i++) {
    const gi = pointIndex[i];
    const row = Math.floor(gi / n), col = gi - row * n;
    const px = (e0 + col * ce) + row * re;
    const py = (n0 + col * cn) + row * rn;
    const pz = Math.round(groundHM[i] / q) + h.heightAboveGroundQ;
    let nc = 0;
    if (colRow[col] === row - 1) for (let w = 0; w < colCnt[col]; w++) cand[nc++] = colWin[col * nAz + w];
    for (let w = w0; w < w0 + newCounts[i]; w++) cand[nc++] = newEdges[w];
    w0 += newCounts[i];
    best.fill(0);
    idx.fill(-1);
    for (let j = 0; j < nc; j++) { // each candidate's line over the bins between its ends' azimuths
      const o = 6 * cand[j];
      const ax = eq[o] - px, ay = eq[o + 1] - py, ha = eq[o + 2] - pz, hb = eq[o + 5] - pz;
      const ex = eq[o + 3] - eq[o], ey = eq[o + 4] - eq[o + 1], dz = eq[o + 5] - eq[o + 2];
      const c = ax * ey - ay * ex;
      if (!(Math.abs(c) >= 1e-12 && (ha > 0.0 || hb > 0.0))) continue;
      const rr = 1.0 / c;
      const a = (ha * ey - dz * ay) * rr, b = (dz * ax - ha * ex) * rr;
      if (a === 0 && b === 0) continue;
      const p0 = atan2Poly(ax, ay), p1 = atan2Poly(eq[o + 3] - px, eq[o + 4] - py);
      const wv = wrap(p1 - p0, -PI);
      const nu = wv >= 0.0 ? p0 : p1;
      const k0 = Math.ceil(nu * inv - 0.5), k1 = Math.floor((nu + Math.abs(wv)) * inv - 0.5);
      if (k1 < k0) continue;
      // the bins k0..k1 (at most one turn) in at most two pieces, without a wrap-around test per bin
      const lo = k0 < 0 ? k0 + nAz : k0;
      const hi = k1 < 0 ? k1 + nAz : k1 >= nAz ? k1 - nAz : k1;
      for (let bi = lo, end = lo <= hi ? hi : nAz - 1; bi <= end; bi++) {
        const t = a * S[bi] + b * C[bi];
        if (t > best[bi]) { best[bi] = t; idx[bi] = j; }
      }
      if (lo > hi) {
        for (let bi = 0; bi <= hi; bi++) {
          const t = a * S[bi] + b * C[bi];
          if (t > best[bi]) { best[bi] = t; idx[bi] = j; }
        }
      }
    }
    for (let k = 0; k < nAz; k++) fe[k] = idx[k] >= 0 ? cand[idx[k]] : -1;
    const xEnd = x0 + excCounts[i];
    for (let w = x0; w < xEnd; w++) {
      for (let k = excBin[w]; k < excBin[w] + excLen[w]; k++) { fe[k] = excEdge[w]; idx[k] = -1; }
    }
    const first = nRuns;
    for (let k = 0, start = 0; k < nAz; k++) {
      if (k + 1 === nAz || fe[k + 1] !== fe[k]) {
        if (nRuns >= h.nRuns) throw bad(`inconsistent contents: its boundaries have more than n_runs = ${h.nRuns} runs`);
        if (nRuns === lengths.length) { // (the header's n_runs is allocated as the runs come, not trusted at once)
          const size = Math.min(h.nRuns, 2 * lengths.length);
          const l2 = new Int32Array(size), e2 = new Int32Array(size);
          l2.set(lengths);
          e2.set(edges);
          lengths = l2;
          edges = e2;
        }
        lengths[nRuns] = k + 1 - start;
        edges[nRuns++] = fe[k] + 1;
        start = k + 1;
      }
    }
    runCounts[i] = nRuns - first;
    // the point's winners, for the point south of it: candidates that keep a bin, then the exceptions' edges
    won.fill(0, 0, nc);
    for (let k = 0; k < nAz; k++) if (idx[k] >= 0) won[idx[k]] = 1;
    let m = 0;
    for (let j = 0; j < nc; j++) if (won[j]) { mark[cand[j]] = i; colWin[col * nAz + m++] = cand[j]; }
    for (let w = x0; w < xEnd; w++) {
      const e = excEdge[w];
      if (e >= 0 && mark[e] !== i) { mark[e] = i; colWin[col * nAz + m++] = e; }
    }
    colCnt[col] = m;
    colRow[col] = row;
    x0 = xEnd;
  }
  if (nRuns !== h.nRuns) throw bad(`inconsistent contents: its boundaries do not have n_runs = ${h.nRuns} runs`);
  return { runCounts, runLengths: lengths.subarray(0, nRuns), runEdges: edges.subarray(0, nRuns) };
}

// --- geodesy and the tile grid (core/geodesy.py, core/tiles.py) ------------------------------------

const WGS84_A_M = 6378137.0;
const WGS84_F = 1.0 / 298.257223563;
const WGS84_E2 = WGS84_F * (2.0 - WGS84_F);
const DEG = Math.PI / 180.0;
const RAD = 180.0 / Math.PI;

function geodeticToEcef(latDeg, lonDeg, hM) {
  const lat = latDeg * DEG;
  const lon = lonDeg * DEG;
  const sl = Math.sin(lat);
  const cl = Math.cos(lat);
  const n = WGS84_A_M / Math.sqrt(1.0 - WGS84_E2 * sl * sl);
  return [(n + hM) * cl * Math.cos(lon), (n + hM) * cl * Math.sin(lon), (n * (1.0 - WGS84_E2) + hM) * sl];
}

// ECEF → ENU about (lat0, lon0, h0): returns (lat, lon, h) → [e, n, u] (core/geodesy.py ecef_to_enu).
function enuFrame(lat0Deg, lon0Deg, h0M) {
  const [x0, y0, z0] = geodeticToEcef(lat0Deg, lon0Deg, h0M);
  const lat = lat0Deg * DEG;
  const lon = lon0Deg * DEG;
  const sl = Math.sin(lat), cl = Math.cos(lat), so = Math.sin(lon), co = Math.cos(lon);
  return (latDeg, lonDeg, hM) => {
    const [x, y, z] = geodeticToEcef(latDeg, lonDeg, hM);
    const dx = x - x0, dy = y - y0, dz = z - z0;
    return [
      -so * dx + co * dy,
      -sl * co * dx + -sl * so * dy + cl * dz,
      cl * co * dx + cl * so * dy + sl * dz,
    ];
  };
}

/** East, north, up [m] of a geodetic point about the origin (lat0, lon0, h0). */
export function geodeticToEnu(latDeg, lonDeg, hM, lat0Deg, lon0Deg, h0M) {
  return enuFrame(lat0Deg, lon0Deg, h0M)(latDeg, lonDeg, hM);
}

/** The grid of one archive: Web Mercator `zoom`, `pointsPerSide` points per tile side (core/tiles.py). */
export class TileScheme {
  constructor(zoom, pointsPerSide) {
    this.zoom = zoom;
    this.pointsPerSide = pointsPerSide;
    this.worldPixels = 2 ** zoom * pointsPerSide;
  }

  lonlatToPixel(lonDeg, latDeg) {
    const w = this.worldPixels;
    const lat = latDeg * DEG;
    return [((lonDeg + 180.0) / 360.0) * w, ((1.0 - Math.log(Math.tan(lat) + 1.0 / Math.cos(lat)) / Math.PI) / 2.0) * w];
  }

  pixelToLonlat(px, py) {
    const w = this.worldPixels;
    const t = Math.PI * (1.0 - (2.0 * py) / w);
    return [(px / w) * 360.0 - 180.0, Math.atan(Math.sinh(t)) * RAD];
  }

  /** [minLon, minLat, maxLon, maxLat] of tile (x, y). */
  tileBounds(x, y) {
    const n = this.pointsPerSide;
    const [lon0, lat1] = this.pixelToLonlat(x * n, y * n);
    const [lon1, lat0] = this.pixelToLonlat((x + 1) * n, (y + 1) * n);
    return [lon0, lat0, lon1, lat1];
  }

  /** [lon, lat] of the tile's centre: the origin of its local frame. */
  tileCenter(x, y) {
    const n = this.pointsPerSide;
    return this.pixelToLonlat((x + 0.5) * n, (y + 0.5) * n);
  }

  /** Tiles [x, y] whose area intersects the box, sorted by (y, x). */
  tilesForBbox(minLon, minLat, maxLon, maxLat) {
    const n = this.pointsPerSide;
    const last = 2 ** this.zoom - 1;
    const [px0, py0] = this.lonlatToPixel(minLon, maxLat);
    const [px1, py1] = this.lonlatToPixel(maxLon, minLat);
    const x0 = Math.min(last, Math.floor(px0 / n)), x1 = Math.min(last, Math.floor(px1 / n));
    const y0 = Math.min(last, Math.floor(py0 / n)), y1 = Math.min(last, Math.floor(py1 / n));
    const out = [];
    for (let y = y0; y <= y1; y++) for (let x = x0; x <= x1; x++) out.push([x, y]);
    return out;
  }

  /** Lon, lat [deg] and east, north [m] in the tile frame of every grid point (row-major from the NW). */
  pointPositions(x, y) {
    const n = this.pointsPerSide;
    const count = n * n;
    const lon = new Float64Array(count), lat = new Float64Array(count);
    const east = new Float64Array(count), north = new Float64Array(count);
    const [lonC, latC] = this.tileCenter(x, y);
    const toEnu = enuFrame(latC, lonC, 0.0);
    for (let row = 0; row < n; row++) {
      for (let col = 0; col < n; col++) {
        const i = row * n + col;
        const [lo, la] = this.pixelToLonlat(x * n + col + 0.5, y * n + row + 0.5);
        lon[i] = lo;
        lat[i] = la;
        const [e, nn] = toEnu(la, lo, 0.0);
        east[i] = e;
        north[i] = nn;
      }
    }
    return { lon, lat, east, north };
  }

  /** The tile and the row-major point index of the grid point nearest to (lon, lat). */
  nearestPoint(lonDeg, latDeg) {
    const [px, py] = this.lonlatToPixel(lonDeg, latDeg);
    const n = this.pointsPerSide;
    const last = this.worldPixels - 1;
    const gx = Math.min(last, Math.floor(px));
    const gy = Math.min(last, Math.floor(py));
    return { z: this.zoom, x: Math.floor(gx / n), y: Math.floor(gy / n), index: (gy % n) * n + (gx % n) };
  }
}

/** Centre azimuths [deg] of the nAz bins: (k + 1/2)·360/nAz. */
export function binCentersDeg(nAz) {
  const out = new Float64Array(nAz);
  for (let k = 0; k < nAz; k++) out[k] = (k + 0.5) * (360.0 / nAz);
  return out;
}

// --- evaluation (core/edges.py run_coefficients, tileformat.py DecodedTile) ------------------------

// Per run: tan el = α sin θ + β cos θ, 1/d = γ sin θ + δ cos θ. Zeros for open sky and edge-on edges.
function runCoefficients(tb, east, north) {
  const { header: h, pointIndex, groundHM, edgesM, runCounts, runEdges } = tb;
  const coef = new Float64Array(4 * h.nRuns);
  const hag = h.heightAboveGroundM;
  let r = 0;
  for (let k = 0; k < h.nOutdoor; k++) {
    const i = pointIndex[k];
    const px = east[i], py = north[i], pz = groundHM[k] + hag;
    for (let j = 0; j < runCounts[k]; j++, r++) {
      const e = runEdges[r];
      if (e < 0) continue;
      const o = 6 * e;
      const ex = edgesM[o + 3] - edgesM[o];
      const ey = edgesM[o + 4] - edgesM[o + 1];
      const dz = edgesM[o + 5] - edgesM[o + 2];
      const ax = edgesM[o] - px;
      const ay = edgesM[o + 1] - py;
      const ha = edgesM[o + 2] - pz;
      const cross = ax * ey - ay * ex;
      if (Math.abs(cross) < 1e-12) continue;
      const inv = 1.0 / cross;
      const gamma = ey * inv;
      const delta = -(ex * inv);
      coef[4 * r] = ha * gamma - dz * ay * inv;
      coef[4 * r + 1] = dz * ax * inv + ha * delta;
      coef[4 * r + 2] = gamma;
      coef[4 * r + 3] = delta;
    }
  }
  return coef;
}

// atan u ≈ u·P(u²) on [−1, 1], within 2.4e-6° (the polynomial of core/tiles/fastatan.py, in degrees)
const A0 = 0.99999934 * RAD, A1 = -0.33329861 * RAD, A2 = 0.19946564 * RAD, A3 = -0.13908623 * RAD;
const A4 = 0.0964218 * RAD, A5 = -0.05591209 * RAD, A6 = 0.0218628 * RAD, A7 = -0.00405452 * RAD;

// One run's bins [b0, b1): tan el = a·sin θ + b·cos θ (0 below the horizon), written from out[pos]; the
// arctangent as atan t up to 45° and 90° − atan(1/t) above (Math.atan is about twice as slow here).
function evalElevations(a, b, s, c, b0, b1, out, pos) {
  if (a === 0 && b === 0) { out.fill(0, pos, pos + b1 - b0); return; }
  for (let q = b0; q < b1; q++, pos++) {
    const t = a * s[q] + b * c[q];
    if (!(t > 0)) { out[pos] = 0; continue; }
    const steep = t > 1;
    const u = steep ? 1 / t : t;
    const z = u * u;
    const v = u * (((((((A7 * z + A6) * z + A5) * z + A4) * z + A3) * z + A2) * z + A1) * z + A0);
    out[pos] = steep ? 90 - v : v;
  }
}

// One run's bins: 1/d = g·sin θ + d·cos θ, +Infinity where that is ≤ 0.
function evalDistances(g, d, s, c, b0, b1, out, pos) {
  if (g === 0 && d === 0) { out.fill(Infinity, pos, pos + b1 - b0); return; }
  for (let q = b0; q < b1; q++, pos++) {
    const inv = g * s[q] + d * c[q];
    out[pos] = inv > 0 ? 1.0 / inv : Infinity;
  }
}

class DecodedTile {
  constructor(tb, positions) {
    const h = tb.header;
    this.header = h;
    this.boundaries = tb;
    this.z = h.z;
    this.x = h.x;
    this.y = h.y;
    this.nAz = h.nAz;
    this.nOutdoor = h.nOutdoor;
    this.pointsPerSide = h.pointsPerSide;
    this.pointIndex = tb.pointIndex;
    this.groundHM = tb.groundHM;
    const pick = (a) => { const o = new Float64Array(h.nOutdoor); for (let k = 0; k < h.nOutdoor; k++) o[k] = a[tb.pointIndex[k]]; return o; };
    this.lonDeg = pick(positions.lon);
    this.latDeg = pick(positions.lat);
    this.eastM = pick(positions.east);
    this.northM = pick(positions.north);
    this._coef = runCoefficients(tb, positions.east, positions.north);
    const th = binCentersDeg(h.nAz);
    this._sin = new Float64Array(h.nAz);
    this._cos = new Float64Array(h.nAz);
    for (let k = 0; k < h.nAz; k++) { this._sin[k] = Math.sin(th[k] * DEG); this._cos[k] = Math.cos(th[k] * DEG); }
    this._el = null;
    this._dist = null;
  }

  // Rows [k0, k1) of outdoor points into `out` (row k at (k - k0)·nAz): elevations, or distances.
  _evaluate(k0, k1, out, distances) {
    const { runLengths, runStart } = this.boundaries;
    const coef = this._coef, s = this._sin, c = this._cos, nAz = this.nAz;
    let pos = 0;
    for (let r = runStart[k0], rEnd = runStart[k1], bin = 0; r < rEnd; r++) {
      const len = runLengths[r];
      const o = 4 * r + (distances ? 2 : 0);
      if (distances) evalDistances(coef[o], coef[o + 1], s, c, bin, bin + len, out, pos);
      else evalElevations(coef[o], coef[o + 1], s, c, bin, bin + len, out, pos);
      pos += len;
      bin += len;
      if (bin === nAz) bin = 0;
    }
  }

  /** Boundary elevation [deg], Float32Array of nOutdoor × nAz (row k = outdoor point k), computed once. */
  get elDeg() {
    if (!this._el) { this._el = new Float32Array(this.nOutdoor * this.nAz); this._evaluate(0, this.nOutdoor, this._el, false); }
    return this._el;
  }

  /** Horizontal distance [m] to the boundary's edge (Infinity for open sky), nOutdoor × nAz, computed once. */
  get distM() {
    if (!this._dist) { this._dist = new Float32Array(this.nOutdoor * this.nAz); this._evaluate(0, this.nOutdoor, this._dist, true); }
    return this._dist;
  }

  /** { elDeg, distM } (Float32Array of nAz each) of outdoor point k: evaluates that point only. */
  boundary(k) {
    if (!(k >= 0 && k < this.nOutdoor)) throw new RangeError(`outdoor point ${k} is not in [0, ${this.nOutdoor})`);
    const el = new Float32Array(this.nAz), dist = new Float32Array(this.nAz);
    this._evaluate(k, k + 1, el, false);
    this._evaluate(k, k + 1, dist, true);
    return { elDeg: el, distM: dist };
  }

  /** Outdoor index k of row-major grid index `gridIndex`, or -1 for an indoor point. */
  outdoorIndex(gridIndex) {
    const pi = this.pointIndex;
    let lo = 0, hi = pi.length - 1;
    while (lo <= hi) {
      const mid = (lo + hi) >> 1;
      if (pi[mid] === gridIndex) return mid;
      if (pi[mid] < gridIndex) lo = mid + 1; else hi = mid - 1;
    }
    return -1;
  }

  /** Outdoor index of the outdoor point nearest to (lon, lat) by local east/north distance, and that distance [m]. */
  nearestOutdoor(lonDeg, latDeg) {
    if (this.nOutdoor === 0) return { k: -1, distanceM: Infinity };
    const [lonC, latC] = new TileScheme(this.z, this.pointsPerSide).tileCenter(this.x, this.y);
    const [e, n] = geodeticToEnu(latDeg, lonDeg, 0.0, latC, lonC, 0.0);
    let best = -1, bestD = Infinity;
    for (let k = 0; k < this.nOutdoor; k++) {
      const d = Math.hypot(this.eastM[k] - e, this.northM[k] - n);
      if (d < bestD) { bestD = d; best = k; }
    }
    return { k: best, distanceM: bestD };
  }
}

/**
 * Decode a payload: checks everything the spec lists (§4) and throws a TileFormatError subclass on the
 * first problem; elevations and distances are evaluated on first access of `elDeg` / `distM`.
 */
export function decodeTile(payload) {
  const tb = readBoundaries(payload);
  const h = tb.header;
  const positions = new TileScheme(h.z, h.pointsPerSide).pointPositions(h.x, h.y);
  return new DecodedTile(tb, positions);
}
