// Building outlines from the tiles themselves: every tile carries the 3D building edges its boundaries were
// computed from (the edge table, docs/tile-format.md), in the tile's local east/north/up frame about its
// centre. Drawn in plan view they are the walls' top edges and roof lines, exactly where the model has them.
// Vertical edges (a point in plan) are left out, and an edge that two tiles both carry is drawn once.

import { geodeticToEnu, TileScheme } from "@shadowmatch/tileformat";

const EARTH_A_M = 6378137.0;
const MIN_PLAN_LENGTH_M = 0.05;

/** (east, north) [m] in the frame about (lat0, lon0) → [lon, lat] [deg] (two Newton steps on the decoder's own ENU). */
function enuToLonLat(eastM, northM, hM, lat0, lon0) {
  const mPerDegLat = (Math.PI / 180) * EARTH_A_M;
  const mPerDegLon = mPerDegLat * Math.cos((lat0 * Math.PI) / 180);
  let lat = lat0 + northM / mPerDegLat, lon = lon0 + eastM / mPerDegLon;
  for (let i = 0; i < 2; i++) {
    const [e, n] = geodeticToEnu(lat, lon, hM, lat0, lon0, 0.0);
    lat += (northM - n) / mPerDegLat;
    lon += (eastM - e) / mPerDegLon;
  }
  return [lon, lat];
}

/** The plan-view line segments of a decoded tile's edge table: [[lon, lat], [lon, lat]] pairs. */
export function tileEdgeLines(tile) {
  const edges = tile.boundaries.edgesM;
  const n = edges.length / 6;
  const [lon0, lat0] = new TileScheme(tile.z, tile.pointsPerSide).tileCenter(tile.x, tile.y);
  const out = [];
  for (let i = 0; i < n; i++) {
    const [x1, y1, z1, x2, y2, z2] = edges.subarray(6 * i, 6 * i + 6);
    if (Math.hypot(x2 - x1, y2 - y1) < MIN_PLAN_LENGTH_M) continue; // vertical: a point in plan
    out.push([enuToLonLat(x1, y1, z1, lat0, lon0), enuToLonLat(x2, y2, z2, lat0, lon0)]);
  }
  return out;
}

const key = ([a, b]) => {
  const p = (c) => `${c[0].toFixed(7)},${c[1].toFixed(7)}`;
  const [s, t] = [p(a), p(b)];
  return s < t ? `${s};${t}` : `${t};${s}`;
};

/** A GeoJSON FeatureCollection of the outlines of several tiles' line lists, each edge once. */
export function outlineFeatures(lineLists) {
  const seen = new Set();
  const features = [];
  for (const lines of lineLists) {
    for (const seg of lines) {
      const k = key(seg);
      if (seen.has(k)) continue;
      seen.add(k);
      features.push({ type: "Feature", properties: {}, geometry: { type: "LineString", coordinates: seg } });
    }
  }
  return { type: "FeatureCollection", features };
}
