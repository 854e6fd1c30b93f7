// Types of @shadowmatch/tileformat (src/index.js). The format: docs/tile-format.md.

export const MAGIC: "SMSK";
export const FORMAT_VERSION: 1;
/** The versions this decoder reads: 2 stores run ends predicted from the edges (docs/tile-format.md §7). */
export const FORMAT_VERSIONS: number[];
export const INTERLEAVED_IDS_MIN_EDGES: number;
export const HEADER_SIZE: 52;

/** What went wrong, as named by the shared test vectors (tests/vectors/manifest.json). */
export type TileErrorKind = "truncated" | "bad_magic" | "unsupported_version" | "checksum" | "format";

export class TileFormatError extends Error {
  constructor(message: string, kind?: TileErrorKind);
  readonly kind: TileErrorKind;
}
export class TruncatedTileError extends TileFormatError { readonly kind: "truncated"; }
export class BadMagicError extends TileFormatError { readonly kind: "bad_magic"; }
export class UnsupportedVersionError extends TileFormatError { readonly kind: "unsupported_version"; }
export class ChecksumError extends TileFormatError { readonly kind: "checksum"; }

export type Payload = Uint8Array | ArrayBuffer | ArrayBufferView;

/** The 52-byte header (docs/tile-format.md, table 1), plus the quantum and point height in metres. */
export interface TileHeader {
  version: number;
  flags: number;
  z: number;
  x: number;
  y: number;
  pointsPerSide: number;
  nAz: number;
  quantumUm: number;
  quantumM: number;
  heightAboveGroundQ: number;
  heightAboveGroundM: number;
  nOutdoor: number;
  nEdges: number;
  nRuns: number;
  bodyLen: number;
  rawLen: number;
}

/** The stored arrays of a tile. Edge ids in `runEdges` are 0-based, -1 for open sky. */
export interface TileBoundaries {
  header: TileHeader;
  /** N*N, 1 = outdoor, row-major from the north-west corner. */
  outdoor: Uint8Array;
  /** nOutdoor row-major grid indices of the outdoor points, ascending. */
  pointIndex: Int32Array;
  /** nOutdoor ground heights [m] (the archive's height datum). */
  groundHM: Float64Array;
  /** nEdges × 6, row-major: x1 y1 z1 x2 y2 z2 [m] in the tile frame. */
  edgesM: Float64Array;
  runCounts: Int32Array;
  runLengths: Int32Array;
  runEdges: Int32Array;
  /** nOutdoor + 1 offsets: point k's runs are runStart[k] .. runStart[k+1]-1. */
  runStart: Int32Array;
}

export interface Boundary {
  /** nAz elevations [deg] at the bin centres, 0 for open sky. */
  elDeg: Float32Array;
  /** nAz horizontal distances [m] to the boundary's edge, Infinity for open sky. */
  distM: Float32Array;
}

export interface DecodedTile {
  readonly header: TileHeader;
  readonly boundaries: TileBoundaries;
  readonly z: number;
  readonly x: number;
  readonly y: number;
  readonly nAz: number;
  readonly nOutdoor: number;
  readonly pointsPerSide: number;
  readonly pointIndex: Int32Array;
  readonly groundHM: Float64Array;
  readonly lonDeg: Float64Array;
  readonly latDeg: Float64Array;
  readonly eastM: Float64Array;
  readonly northM: Float64Array;
  /** nOutdoor × nAz, row-major; evaluated on first access. */
  readonly elDeg: Float32Array;
  /** nOutdoor × nAz, row-major; evaluated on first access. */
  readonly distM: Float32Array;
  /** One outdoor point's boundary (evaluates that point only). */
  boundary(k: number): Boundary;
  /** Outdoor index of a row-major grid index, -1 if that point is indoors. */
  outdoorIndex(gridIndex: number): number;
  /** The outdoor point nearest to (lon, lat) and its horizontal distance [m]; k = -1 without outdoor points. */
  nearestOutdoor(lonDeg: number, latDeg: number): { k: number; distanceM: number };
}

export function crc32(bytes: Uint8Array, start?: number, end?: number): number;
export function readHeader(payload: Payload): TileHeader;
export function verifyTile(payload: Payload, expect?: { z: number; x: number; y: number }): TileHeader;
export function readBoundaries(payload: Payload): TileBoundaries;
export function decodeTile(payload: Payload): DecodedTile;
export function binCentersDeg(nAz: number): Float64Array;
/** sin θ and cos θ of the bin centres as tile format 3 specifies them (docs/tile-format.md §9). */
export function binSinCos(nAz: number): { sin: Float64Array; cos: Float64Array };
export function geodeticToEnu(
  latDeg: number, lonDeg: number, hM: number, lat0Deg: number, lon0Deg: number, h0M: number,
): [number, number, number];

export class TileScheme {
  constructor(zoom: number, pointsPerSide: number);
  readonly zoom: number;
  readonly pointsPerSide: number;
  readonly worldPixels: number;
  lonlatToPixel(lonDeg: number, latDeg: number): [number, number];
  pixelToLonlat(px: number, py: number): [number, number];
  tileBounds(x: number, y: number): [number, number, number, number];
  tileCenter(x: number, y: number): [number, number];
  tilesForBbox(minLon: number, minLat: number, maxLon: number, maxLat: number): Array<[number, number]>;
  pointPositions(x: number, y: number): { lon: Float64Array; lat: Float64Array; east: Float64Array; north: Float64Array };
  nearestPoint(lonDeg: number, latDeg: number): { z: number; x: number; y: number; index: number };
}
