// The shadowmatch viewer (served at / by `shadowmatch serve`; docs/viewer.md). Everything it loads comes
// from the server that serves it, no CDN; a basemap only when one is configured (viewer.json). It
//  * draws each dataset's coverage (its tiles, from the TileJSON and the tile manifest) on the map, and the
//    buildings' outlines from the tiles' own edge tables when zoomed in (outlines.js),
//  * on a click, fetches that tile from the tile route, decodes it here (@shadowmatch/tileformat) and draws
//    the sky plot of the nearest outdoor grid point, with the satellites of the chosen pasted epoch,
//  * matches pasted NMEA or JSON epochs with POST /v1/match/batch and draws conventional fixes, matched
//    fixes and their 95 % ellipses,
//  * draws the satellites of pasted JSON epochs or NMEA GSV sentences on the sky plot,
//  * exports the matched track as GeoJSON or GPX (trackexport.js),
//  * opens a local .pmtiles archive in the browser (the pmtiles library) and reads its tiles from the file.
// State for tests and curious users: window.shadowmatchViewer.

import "maplibre-gl/dist/maplibre-gl.css";
import "./style.css";

import { decodeTile, TileScheme } from "@shadowmatch/tileformat";
import * as maplibregl from "maplibre-gl";
import { FileSource, PMTiles, Protocol } from "pmtiles";

import { parseNmeaEpochs, parseObservations, satelliteId } from "./observations.js";
import { outlineFeatures, tileEdgeLines } from "./outlines.js";
import { drawSkyplot, satelliteClass } from "./skyplot.js";
import { download, trackGeoJSON, trackGPX } from "./trackexport.js";

const PALETTE = ["#1f77b4", "#9467bd", "#8c564b", "#17becf", "#e377c2", "#bcbd22"];
const ELLIPSE_95 = Math.sqrt(-2 * Math.log(0.05)); // 1-σ → 95 % for a 2-D Gaussian: 2.448
const EARTH_R_M = 6378137.0;
const OUTLINE_MAX_TILES = 64; // building outlines are drawn when the view holds at most this many tiles
const OUTLINE_MIN_ZOOM_BELOW = 4; // … and the map zoom is at least the tiles' zoom minus this

/** Colours of everything drawn on the map (the legend is made from this too). */
export const MAP_COLORS = {
  buildings: "#5b3a29", conventional: "#e4002b", matched: "#0050ff", track: "#0a2a80", link: "#555555",
  ellipse: "#0050ff", outdoor: "#333333", indoor: "#bbbbbb", selected: "#ffd400",
};

const $ = (id) => document.getElementById(id);

const state = {
  ready: false,
  datasets: [], // {id, name, color, zoom, pointsPerSide, nAz, tileUrl, tiles: Set("x/y"), bounds, source: "server"|"file", pmtiles?}
  selection: null,
  epochs: [],
  epochIndex: 0,
  match: null,
  errors: [],
  requests: [],
  config: {},
  basemap: null,
  outlines: { tiles: 0, edges: 0, note: "" },
  cursor: null,
  ellipsesVisible: true,
};
window.shadowmatchViewer = { state, selectPoint, decodeTile, exportTrack, refreshOutlines };

function apiHeaders(extra = {}) {
  const key = $("api-key").value.trim();
  return key ? { ...extra, "X-API-Key": key } : extra;
}

async function api(path, init = {}) {
  state.requests.push(path);
  const r = await fetch(path, { ...init, headers: apiHeaders(init.headers || {}) });
  if (!r.ok) {
    let msg = `${r.status}`;
    try { const b = await r.json(); msg = `${r.status} ${b.error || b.title}: ${b.detail || b.message}`; } catch { /* not JSON */ }
    throw new Error(`${path.split("?")[0]}: ${msg}`);
  }
  return r;
}

function report(where, exc) {
  const text = `${where}: ${exc.message || exc}`;
  state.errors.push(text);
  $("status").textContent = text;
  $("status").className = "status error";
  console.error(text);
}

function setStatus(text) {
  $("status").textContent = text;
  $("status").className = "status";
}

// --- map ---------------------------------------------------------------------------------------------

maplibregl.setWorkerUrl(new URL("maplibre-gl-worker.mjs", import.meta.url).href);
const pmtilesProtocol = new Protocol();
maplibregl.addProtocol("pmtiles", pmtilesProtocol.tile);

let map = null;

/**
 * The map's style: a plain background, or the configured basemap (viewer.json's `basemap`, or `?basemap=` in
 * the page's URL): a MapLibre style URL (*.json; its sources may be pmtiles:// archives), a raster tile URL
 * template ({z}/{x}/{y}), or a raster PMTiles archive (pmtiles://URL or *.pmtiles).
 */
function baseStyle(basemap, attribution) {
  const plain = { version: 8, sources: {}, layers: [{ id: "background", type: "background", paint: { "background-color": "#f3f1ec" } }] };
  if (!basemap) return { style: plain, kind: "none" };
  const abs = (u) => new URL(u, location.href).href;
  if (/\.json(\?|$)/i.test(basemap)) return { style: abs(basemap), kind: "style" };
  const src = { type: "raster", tileSize: 256, attribution: attribution || undefined, maxzoom: 22 };
  if (/^pmtiles:\/\//i.test(basemap) || /\.pmtiles(\?|$)/i.test(basemap)) {
    src.url = basemap.startsWith("pmtiles://") ? basemap : `pmtiles://${abs(basemap)}`;
  } else if (basemap.includes("{z}")) {
    src.tiles = [basemap.startsWith("http") ? basemap : decodeURI(abs(basemap))];
  } else {
    throw new Error(`basemap ${basemap}: not a style (*.json), a tile URL template ({z}/{x}/{y}) or a PMTiles archive`);
  }
  return { style: { ...plain, sources: { basemap: src }, layers: [...plain.layers, { id: "basemap", type: "raster", source: "basemap" }] }, kind: src.url ? "pmtiles" : "raster" };
}

function createMap(cfg) {
  const basemap = new URLSearchParams(location.search).get("basemap") || cfg.basemap || null;
  let chosen;
  try {
    chosen = baseStyle(basemap, cfg.basemap_attribution);
  } catch (exc) {
    report("basemap", exc);
    chosen = baseStyle(null);
  }
  state.basemap = basemap ? { url: basemap, kind: chosen.kind } : null;
  map = new maplibregl.Map({
    container: "map",
    style: chosen.style,
    center: [0, 0],
    zoom: 1,
    attributionControl: false,
    fadeDuration: 0,
    preserveDrawingBuffer: true, // screenshots of the canvas (tests) see what is drawn
  });
  map.addControl(new maplibregl.NavigationControl({ showCompass: false }), "top-right");
  map.addControl(new maplibregl.ScaleControl({ unit: "metric" }), "bottom-left");
  if (basemap) map.addControl(new maplibregl.AttributionControl({ compact: true, customAttribution: cfg.basemap_attribution || undefined }), "bottom-right");
  map.on("error", (e) => { if (basemap) report("basemap", e.error || e); });
  map.on("mousemove", (e) => showCursor(e.lngLat.lng, e.lngLat.lat));
  map.getCanvas().addEventListener("mouseleave", () => { $("cursor").textContent = ""; });
  window.shadowmatchViewer.map = map;
}

function showCursor(lon, lat) {
  state.cursor = [lon, lat];
  $("cursor").textContent = `${lat.toFixed(6)}, ${lon.toFixed(6)}`;
}

const emptyFC = () => ({ type: "FeatureCollection", features: [] });

function polygon(b, props) {
  const [w, s, e, n] = b;
  return { type: "Feature", properties: props, geometry: { type: "Polygon", coordinates: [[[w, s], [e, s], [e, n], [w, n], [w, s]]] } };
}

function setData(id, fc) {
  const src = map.getSource(id);
  if (src) src.setData(fc);
}

function addOverlayLayers() {
  const C = MAP_COLORS;
  map.addSource("coverage", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "coverage-fill", type: "fill", source: "coverage", paint: { "fill-color": ["get", "color"], "fill-opacity": 0.16 } });
  map.addLayer({ id: "coverage-line", type: "line", source: "coverage", paint: { "line-color": ["get", "color"], "line-width": 1 } });
  map.addSource("bounds", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "bounds-line", type: "line", source: "bounds", paint: { "line-color": ["get", "color"], "line-width": 2, "line-dasharray": [3, 2] } });
  map.addSource("buildings", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "buildings", type: "line", source: "buildings", paint: { "line-color": C.buildings, "line-width": 2 } });
  map.addSource("grid-points", { type: "geojson", data: emptyFC() });
  map.addLayer({
    id: "grid-points", type: "circle", source: "grid-points",
    paint: { "circle-radius": 2, "circle-color": ["case", ["get", "outdoor"], C.outdoor, C.indoor] },
  });
  map.addSource("fix-links", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "fix-links", type: "line", source: "fix-links", paint: { "line-color": C.link, "line-width": 1 } });
  map.addSource("ellipses", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "ellipses-fill", type: "fill", source: "ellipses", paint: { "fill-color": C.ellipse, "fill-opacity": 0.12 } });
  map.addLayer({ id: "ellipses-line", type: "line", source: "ellipses", paint: { "line-color": C.ellipse, "line-width": 1.5 } });
  map.addSource("track", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "track", type: "line", source: "track", paint: { "line-color": C.track, "line-width": 2.5 } });
  map.addSource("conventional", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "conventional", type: "circle", source: "conventional", paint: { "circle-radius": 5, "circle-color": C.conventional, "circle-stroke-color": "#ffffff", "circle-stroke-width": 1 } });
  map.addSource("matched", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "matched", type: "circle", source: "matched", paint: { "circle-radius": 5, "circle-color": C.matched, "circle-stroke-color": "#ffffff", "circle-stroke-width": 1 } });
  map.addSource("selected", { type: "geojson", data: emptyFC() });
  map.addLayer({ id: "selected", type: "circle", source: "selected", paint: { "circle-radius": 7, "circle-color": C.selected, "circle-stroke-color": "#000000", "circle-stroke-width": 1.5 } });
}

function setEllipsesVisible(on) {
  state.ellipsesVisible = on;
  for (const id of ["ellipses-fill", "ellipses-line"]) map.setLayoutProperty(id, "visibility", on ? "visible" : "none");
}

// --- building outlines from the tiles in view ----------------------------------------------------------

const outlineLines = new Map(); // dataset/z/x/y → plan-view segments of that tile's edge table
let outlineRun = 0;

/** Fetch (once) and decode the tiles in view, and draw their edge tables' outlines. Resolves when drawn. */
async function refreshOutlines() {
  if (!map || !map.getSource("buildings")) return state.outlines;
  const run = ++outlineRun;
  const b = map.getBounds();
  const view = [b.getWest(), b.getSouth(), b.getEast(), b.getNorth()];
  const wanted = [];
  let tooMany = false;
  for (const ds of state.datasets) {
    if (map.getZoom() < ds.zoom - OUTLINE_MIN_ZOOM_BELOW) { tooMany = true; continue; }
    const scheme = new TileScheme(ds.zoom, ds.pointsPerSide);
    const inView = scheme.tilesForBbox(Math.max(view[0], ds.bounds[0]), Math.max(view[1], ds.bounds[1]),
      Math.min(view[2], ds.bounds[2]), Math.min(view[3], ds.bounds[3]));
    const present = view[0] < ds.bounds[2] && view[2] > ds.bounds[0] && view[1] < ds.bounds[3] && view[3] > ds.bounds[1]
      ? inView.filter(([x, y]) => ds.tiles.has(`${x}/${y}`)) : [];
    if (wanted.length + present.length > OUTLINE_MAX_TILES) { tooMany = true; continue; }
    for (const [x, y] of present) wanted.push([ds, x, y]);
  }
  await Promise.all(wanted.map(async ([ds, x, y]) => {
    const k = `${ds.id}/${ds.zoom}/${x}/${y}`;
    if (outlineLines.has(k)) return;
    try {
      outlineLines.set(k, tileEdgeLines(await fetchTile(ds, ds.zoom, x, y)));
    } catch (exc) {
      outlineLines.set(k, []);
      report(`outlines of tile ${k}`, exc);
    }
  }));
  if (run !== outlineRun) return state.outlines; // a newer view superseded this one
  const fc = outlineFeatures(wanted.map(([ds, x, y]) => outlineLines.get(`${ds.id}/${ds.zoom}/${x}/${y}`) || []));
  setData("buildings", fc);
  state.outlines = { tiles: wanted.length, edges: fc.features.length, note: tooMany ? "zoom in to see the building outlines of every dataset" : "" };
  $("outline-note").textContent = state.outlines.note;
  return state.outlines;
}

let outlineTimer = null;
function scheduleOutlines() {
  clearTimeout(outlineTimer);
  outlineTimer = setTimeout(() => refreshOutlines().catch((exc) => report("outlines", exc)), 150);
}

function redrawCoverage() {
  const tiles = [], bounds = [];
  for (const ds of state.datasets) {
    const scheme = new TileScheme(ds.zoom, ds.pointsPerSide);
    for (const key of ds.tiles) {
      const [x, y] = key.split("/").map(Number);
      tiles.push(polygon(scheme.tileBounds(x, y), { dataset: ds.id, color: ds.color, tile: `${ds.zoom}/${key}` }));
    }
    bounds.push(polygon(ds.bounds, { dataset: ds.id, color: ds.color }));
  }
  setData("coverage", { type: "FeatureCollection", features: tiles });
  setData("bounds", { type: "FeatureCollection", features: bounds });
  const list = $("datasets");
  list.replaceChildren(...state.datasets.map((ds) => {
    const li = document.createElement("li");
    li.dataset.dataset = ds.id;
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = ds.color;
    li.append(sw, `${ds.name} (${ds.id}${ds.source === "file" ? ", local file" : ""}): ${ds.tiles.size} tiles, z${ds.zoom}, ${ds.pointsPerSide}² points, ${ds.nAz} bins`);
    li.addEventListener("click", () => fitTo([ds.bounds]));
    return li;
  }));
  const sel = $("match-dataset");
  const cur = sel.value;
  sel.replaceChildren(...state.datasets.filter((d) => d.source === "server").map((d) => new Option(d.id, d.id)));
  if (cur) sel.value = cur;
}

function fitTo(boxes, minSpanM = 0) {
  if (!boxes.length) return;
  let w = Math.min(...boxes.map((b) => b[0])), s = Math.min(...boxes.map((b) => b[1]));
  let e = Math.max(...boxes.map((b) => b[2])), n = Math.max(...boxes.map((b) => b[3]));
  const mPerDeg = (Math.PI / 180) * EARTH_R_M;
  const padLat = Math.max(0, minSpanM / mPerDeg - (n - s)) / 2;
  const padLon = Math.max(0, minSpanM / (mPerDeg * Math.cos((((s + n) / 2) * Math.PI) / 180)) - (e - w)) / 2;
  w -= padLon; e += padLon; s -= padLat; n += padLat;
  map.fitBounds([[w, s], [e, n]], { padding: 40, duration: 0, maxZoom: 21 });
}

// --- datasets from the server -------------------------------------------------------------------------

async function loadServerDatasets() {
  const list = await (await api("v1/datasets")).json();
  let i = 0;
  for (const d of list.datasets) {
    const tj = await (await api(`v1/datasets/${encodeURIComponent(d.id)}`)).json();
    const ds = {
      id: d.id, name: tj.name || d.id, color: PALETTE[i++ % PALETTE.length], zoom: tj.maxzoom,
      pointsPerSide: tj.points_per_side, nAz: tj.n_az, tileUrl: tj.tiles[0], bounds: tj.bounds, tiles: new Set(),
      source: "server", buildId: tj.build_id,
    };
    try {
      const m = await (await api(`v1/datasets/${encodeURIComponent(d.id)}/tiles?bbox=${tj.bounds.join(",")}`)).json();
      for (const t of m.tiles) ds.tiles.add(`${t.x}/${t.y}`);
    } catch (exc) {
      // too many tiles for one manifest: draw the tile grid of the bounds instead
      for (const [x, y] of new TileScheme(ds.zoom, ds.pointsPerSide).tilesForBbox(...tj.bounds).slice(0, 20000)) ds.tiles.add(`${x}/${y}`);
      report(`manifest of ${d.id} (drawing the bounds' tile grid)`, exc);
    }
    state.datasets.push(ds);
  }
}

// --- a local archive, read in the browser ------------------------------------------------------------

async function openLocalArchive(file) {
  const p = new PMTiles(new FileSource(file));
  const header = await p.getHeader();
  const meta = (await p.getMetadata()) || {};
  const zoom = meta.zoom ?? header.maxZoom;
  const bounds = meta.bounds || [header.minLon, header.minLat, header.maxLon, header.maxLat];
  const pps = meta.points_per_side;
  if (!pps) throw new Error(`${file.name}: no points_per_side in its metadata: not a shadowmatch archive?`);
  const ds = {
    id: `file:${file.name}`, name: meta.name || file.name, color: PALETTE[state.datasets.length % PALETTE.length],
    zoom, pointsPerSide: pps, nAz: meta.n_az, bounds, tiles: new Set(), source: "file", pmtiles: p,
  };
  const scheme = new TileScheme(zoom, pps);
  const cand = scheme.tilesForBbox(...bounds);
  if (cand.length <= 4096) {
    for (const [x, y] of cand) if (await p.getZxy(zoom, x, y)) ds.tiles.add(`${x}/${y}`);
  } else {
    for (const [x, y] of cand.slice(0, 20000)) ds.tiles.add(`${x}/${y}`);
  }
  state.datasets = state.datasets.filter((d) => d.id !== ds.id).concat([ds]);
  redrawCoverage();
  fitTo([ds.bounds]);
  setStatus(`opened ${file.name}: ${ds.tiles.size} tiles (read in the browser)`);
  return ds;
}

// --- a click: fetch, decode, sky plot -----------------------------------------------------------------

const tileCache = new Map();

async function fetchTile(ds, z, x, y) {
  const key = `${ds.id}/${z}/${x}/${y}`;
  if (tileCache.has(key)) return tileCache.get(key);
  let bytes;
  if (ds.source === "file") {
    const r = await ds.pmtiles.getZxy(z, x, y);
    if (!r) throw new Error(`tile ${z}/${x}/${y} is not in ${ds.id}`);
    bytes = new Uint8Array(r.data);
  } else {
    const url = ds.tileUrl.replace("{z}", z).replace("{x}", x).replace("{y}", y);
    bytes = new Uint8Array(await (await api(url)).arrayBuffer());
  }
  const tile = decodeTile(bytes);
  tile.payloadBytes = bytes.length;
  tileCache.set(key, tile);
  return tile;
}

/** The first dataset (optionally of one source) with a tile at (lon, lat), and the nearest grid point there. */
function datasetAt(lon, lat, source = null) {
  for (const d of state.datasets) {
    if (source && d.source !== source) continue;
    const p = new TileScheme(d.zoom, d.pointsPerSide).nearestPoint(lon, lat);
    if (d.tiles.has(`${p.x}/${p.y}`)) return { ds: d, np: p };
  }
  return { ds: null, np: null };
}

async function selectPoint(lon, lat) {
  const { ds, np } = datasetAt(lon, lat);
  if (!ds) {
    setStatus(`no dataset has a tile at ${lat.toFixed(6)}, ${lon.toFixed(6)}`);
    return null;
  }
  if (ds.source === "server") $("match-dataset").value = ds.id;
  const tile = await fetchTile(ds, np.z, np.x, np.y);
  let k = tile.outdoorIndex(np.index);
  let note = "the nearest grid point";
  if (k < 0) {
    k = tile.nearestOutdoor(lon, lat).k;
    note = "the nearest grid point is indoors: the nearest outdoor point";
  }
  const scheme = new TileScheme(tile.z, tile.pointsPerSide);
  const pos = scheme.pointPositions(tile.x, tile.y);
  setData("grid-points", {
    type: "FeatureCollection",
    features: Array.from(tile.boundaries.outdoor, (o, i) => ({
      type: "Feature", properties: { outdoor: o === 1 }, geometry: { type: "Point", coordinates: [pos.lon[i], pos.lat[i]] },
    })),
  });
  if (k < 0) {
    state.selection = { dataset: ds.id, z: tile.z, x: tile.x, y: tile.y, gridIndex: np.index, outdoorIndex: -1 };
    setData("selected", emptyFC());
    $("sky-info").textContent = `tile ${tile.z}/${tile.x}/${tile.y} of ${ds.id}: no outdoor point`;
    drawSky(null);
    return state.selection;
  }
  const b = tile.boundary(k);
  const pLon = tile.lonDeg[k], pLat = tile.latDeg[k];
  const dx = (pLon - lon) * Math.cos((lat * Math.PI) / 180) * (Math.PI / 180) * EARTH_R_M;
  const dy = (pLat - lat) * (Math.PI / 180) * EARTH_R_M;
  state.selection = {
    dataset: ds.id, source: ds.source, z: tile.z, x: tile.x, y: tile.y, gridIndex: tile.pointIndex[k], outdoorIndex: k,
    clickedLonLat: [lon, lat], pointLonLat: [pLon, pLat], distanceM: Math.hypot(dx, dy), nAz: tile.nAz,
    groundHM: tile.groundHM[k], elDeg: Array.from(b.elDeg), distM: Array.from(b.distM, (v) => (Number.isFinite(v) ? v : null)),
    payloadBytes: tile.payloadBytes, nOutdoor: tile.nOutdoor,
  };
  setData("selected", { type: "FeatureCollection", features: [{ type: "Feature", properties: {}, geometry: { type: "Point", coordinates: [pLon, pLat] } }] });
  const maxEl = Math.max(...b.elDeg);
  $("sky-info").textContent =
    `${ds.id} tile ${tile.z}/${tile.x}/${tile.y} (${tile.payloadBytes} B, ${tile.nOutdoor} outdoor points), ` +
    `point ${tile.pointIndex[k]} (${note}, ${state.selection.distanceM.toFixed(1)} m from the click): ` +
    `${pLat.toFixed(6)}, ${pLon.toFixed(6)}, ground ${tile.groundHM[k].toFixed(2)} m; ${tile.nAz} bins, highest ${maxEl.toFixed(1)}°`;
  drawSky(b.elDeg);
  setStatus(`decoded tile ${tile.z}/${tile.x}/${tile.y} in the browser`);
  return state.selection;
}

function currentEpoch() {
  return state.epochs[state.epochIndex] || null;
}

function drawSky(elDeg) {
  const ep = currentEpoch();
  const sats = ep ? ep.satellites.map((s) => ({ ...s, id: satelliteId(s) })) : [];
  const thr = Number($("cn0-threshold").value) || 40;
  const drawn = drawSkyplot($("skyplot"), elDeg, sats, thr);
  state.sky = { boundary: !!elDeg, satellites: sats.map((s) => ({ id: s.id, az_deg: s.az_deg, el_deg: s.el_deg, class: satelliteClass(s, thr) })), drawn };
  $("sky-legend-counts").textContent = ep
    ? `epoch ${state.epochIndex + 1}/${state.epochs.length} ${ep.utc || ""}: ${drawn.strong} strong, ${drawn.weak} weak, ${drawn.not_tracked} not tracked`
    : "paste JSON epochs or an NMEA log (GSV) to see their satellites";
}

// --- observations and matching ------------------------------------------------------------------------

function onObservationsChanged() {
  let parsed;
  try {
    parsed = parseObservations($("obs-input").value);
  } catch (exc) {
    state.epochs = [];
    $("obs-kind").textContent = exc.message;
    drawSky(state.selection && state.selection.elDeg);
    return;
  }
  state.parsed = parsed;
  let nmea = null;
  if (parsed.kind === "nmea") nmea = parseNmeaEpochs(parsed.text);
  state.epochs = parsed.kind === "json" ? parsed.epochs : nmea ? nmea.epochs : [];
  state.epochIndex = 0;
  const first = state.epochs.find((e) => e.fix && Number.isFinite(e.fix.lat_deg) && Number.isFinite(e.fix.lon_deg));
  if (first) {
    const { ds } = datasetAt(first.fix.lon_deg, first.fix.lat_deg, "server");
    if (ds) $("match-dataset").value = ds.id; // match against the dataset under the first fix
  }
  const sel = $("epoch-select");
  sel.replaceChildren(...state.epochs.map((e, i) => new Option(`${i + 1}: ${e.utc || "?"} (${e.satellites.length} satellites)`, String(i))));
  $("obs-kind").textContent = parsed.kind === "nmea"
    ? `NMEA log, ${nmea.sentences} sentences, ${state.epochs.length} epoch(s) with satellites from GSV` +
      (nmea.skipped ? ` (${nmea.skipped} with a bad checksum skipped)` : "")
    : parsed.kind === "json" ? `${state.epochs.length} JSON epoch(s)` : "";
  drawSky(state.selection && state.selection.elDeg);
}

function ellipseRing(lon, lat, fix) {
  let a, b, az;
  if (fix.ellipse_semi_major_m && fix.ellipse_semi_minor_m !== null && fix.ellipse_semi_minor_m !== undefined) {
    a = fix.ellipse_semi_major_m * ELLIPSE_95;
    b = fix.ellipse_semi_minor_m * ELLIPSE_95;
    az = ((fix.ellipse_azimuth_deg || 0) * Math.PI) / 180;
  } else if (fix.radius95_m) {
    a = b = fix.radius95_m;
    az = 0;
  } else return null;
  const mPerDegLat = (Math.PI / 180) * EARTH_R_M;
  const mPerDegLon = mPerDegLat * Math.cos((lat * Math.PI) / 180);
  const ring = [];
  for (let i = 0; i <= 64; i++) {
    const t = (i / 64) * 2 * Math.PI;
    const u = a * Math.cos(t), v = b * Math.sin(t); // along the major axis, along the minor axis
    const east = u * Math.sin(az) + v * Math.cos(az);
    const north = u * Math.cos(az) - v * Math.sin(az);
    ring.push([lon + east / mPerDegLon, lat + north / mPerDegLat]);
  }
  return ring;
}

async function runMatch() {
  const btn = $("match-btn");
  let parsed;
  try {
    parsed = parseObservations($("obs-input").value);
  } catch (exc) {
    report("observations", exc);
    return null;
  }
  if (parsed.kind === "empty") { report("match", new Error("paste an NMEA log or JSON epochs first")); return null; }
  const dataset = $("match-dataset").value;
  btn.disabled = true;
  $("match-status").textContent = "matching…";
  try {
    let r;
    if (parsed.kind === "nmea") {
      const q = new URLSearchParams();
      if (dataset) q.set("dataset", dataset);
      if ($("nmea-date").value) q.set("date", $("nmea-date").value);
      r = await api(`v1/match/batch?${q}`, { method: "POST", headers: { "Content-Type": "text/plain" }, body: parsed.text });
    } else {
      const body = { epochs: parsed.epochs };
      if (dataset) body.dataset = dataset;
      r = await api("v1/match/batch", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
    }
    const res = await r.json();
    state.match = res;
    drawFixes(res.fixes);
    $("match-status").textContent = `${res.dataset}: ${res.n_epochs} epochs, ${res.n_ok} matched` +
      (res.nmea_stats ? ` (NMEA: ${res.nmea_stats.lines} lines)` : "");
    $("match-status").dataset.nEpochs = res.n_epochs;
    $("match-status").dataset.nOk = res.n_ok;
    return res;
  } catch (exc) {
    $("match-status").textContent = "";
    report("match", exc);
    return null;
  } finally {
    btn.disabled = false;
  }
}

function drawFixes(fixes) {
  const conv = [], matched = [], links = [], ellipses = [], boxes = [], line = [];
  const rows = [];
  fixes.forEach((f, i) => {
    const hasInit = Number.isFinite(f.init_lat_deg) && Number.isFinite(f.init_lon_deg);
    if (hasInit) conv.push({ type: "Feature", properties: { i }, geometry: { type: "Point", coordinates: [f.init_lon_deg, f.init_lat_deg] } });
    if (f.ok && Number.isFinite(f.lat_deg)) {
      matched.push({ type: "Feature", properties: { i }, geometry: { type: "Point", coordinates: [f.lon_deg, f.lat_deg] } });
      line.push([f.lon_deg, f.lat_deg]);
      const ring = ellipseRing(f.lon_deg, f.lat_deg, f);
      if (ring) ellipses.push({ type: "Feature", properties: { i }, geometry: { type: "Polygon", coordinates: [ring] } });
      if (hasInit) links.push({ type: "Feature", properties: { i }, geometry: { type: "LineString", coordinates: [[f.init_lon_deg, f.init_lat_deg], [f.lon_deg, f.lat_deg]] } });
      boxes.push([f.lon_deg, f.lat_deg, f.lon_deg, f.lat_deg]);
    }
    if (hasInit) boxes.push([f.init_lon_deg, f.init_lat_deg, f.init_lon_deg, f.init_lat_deg]);
    const tr = document.createElement("tr");
    tr.dataset.index = String(i);
    tr.className = f.ok ? "ok" : "no-fix";
    const cells = [
      String(i + 1), (f.utc || "").replace("T", " ").replace("Z", ""),
      hasInit ? `${f.init_lat_deg.toFixed(6)}, ${f.init_lon_deg.toFixed(6)}` : "–",
      f.ok ? `${f.lat_deg.toFixed(6)}, ${f.lon_deg.toFixed(6)}` : (f.reason || "no fix"),
      f.ok && f.radius95_m ? f.radius95_m.toFixed(1) : "–", f.quality || "",
    ];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.append(td); }
    tr.addEventListener("click", async () => {
      const k = epochIndexFor(f, i);
      if (k >= 0) { state.epochIndex = k; $("epoch-select").value = String(k); }
      if (f.ok) await selectPoint(f.lon_deg, f.lat_deg).catch((exc) => report("sky plot", exc));
    });
    rows.push(tr);
  });
  $("fix-rows").replaceChildren(...rows);
  setData("conventional", { type: "FeatureCollection", features: conv });
  setData("matched", { type: "FeatureCollection", features: matched });
  setData("fix-links", { type: "FeatureCollection", features: links });
  setData("ellipses", { type: "FeatureCollection", features: ellipses });
  setData("track", { type: "FeatureCollection", features: line.length >= 2 ? [{ type: "Feature", properties: {}, geometry: { type: "LineString", coordinates: line } }] : [] });
  state.drawnFixes = { conventional: conv.length, matched: matched.length, ellipses: ellipses.length, track: line.length };
  for (const id of ["export-geojson", "export-gpx"]) $(id).disabled = matched.length === 0;
  if (boxes.length) {
    for (const e of ellipses) for (const [x, y] of e.geometry.coordinates[0]) boxes.push([x, y, x, y]);
    fitTo(boxes, 80);
  }
}

/** The pasted epoch of a fix: the same index when its time agrees (or has none), else the one with its time. */
function epochIndexFor(fix, i) {
  const hms = (u) => (u || "").replace(/^.*T/, "").slice(0, 8);
  const t = hms(fix.utc);
  const e = state.epochs[i];
  if (e && (!e.utc || !t || hms(e.utc) === t)) return i;
  return t ? state.epochs.findIndex((x) => hms(x.utc) === t) : -1;
}

/** The matched track as text ("geojson" or "gpx"); `save` also offers it as a download. */
function exportTrack(fmt, save = false) {
  const fixes = (state.match && state.match.fixes) || [];
  const name = `shadowmatch-${(state.match && state.match.dataset) || "track"}`;
  const ring = (f) => { const r = ellipseRing(f.lon_deg, f.lat_deg, f); return r; };
  const text = fmt === "gpx" ? trackGPX(fixes, name) : trackGeoJSON(fixes, ring);
  if (save) download(text, `${name}.${fmt}`, fmt === "gpx" ? "application/gpx+xml" : "application/geo+json");
  return text;
}

function drawLegend() {
  const C = MAP_COLORS;
  const items = [
    ["line", C.buildings, "building outlines (the tiles' edges)"],
    ["fill", "#1f77b4", "a dataset's tiles (its colour in the list)"],
    ["dash", "#1f77b4", "a dataset's bounds"],
    ["dot", C.outdoor, "grid point, outdoor"], ["dot", C.indoor, "grid point, indoor"],
    ["dot", C.selected, "sky plot point"],
    ["dot", C.conventional, "conventional fix"], ["dot", C.matched, "shadow-matching fix"],
    ["line", C.track, "matched track"], ["line", C.link, "conventional → matched"],
    ["ring", C.ellipse, "95 % ellipse"],
  ];
  $("map-legend-items").replaceChildren(...items.map(([kind, color, label]) => {
    const li = document.createElement("li");
    const sw = document.createElement("i");
    sw.className = `sw ${kind}`;
    sw.style.setProperty("--c", color);
    li.append(sw, label);
    return li;
  }));
}

// --- start ---------------------------------------------------------------------------------------------

async function loadConfig() {
  try {
    const r = await fetch("viewer.json");
    if (r.ok) return await r.json();
  } catch { /* an older server: no configuration */ }
  return {};
}

async function start() {
  $("obs-input").addEventListener("input", onObservationsChanged);
  $("epoch-select").addEventListener("change", (e) => { state.epochIndex = Number(e.target.value); drawSky(state.selection && state.selection.elDeg); });
  $("cn0-threshold").addEventListener("change", () => drawSky(state.selection && state.selection.elDeg));
  $("match-btn").addEventListener("click", runMatch);
  $("reload-btn").addEventListener("click", () => location.reload());
  $("show-ellipses").addEventListener("change", (e) => setEllipsesVisible(e.target.checked));
  $("export-geojson").addEventListener("click", () => exportTrack("geojson", true));
  $("export-gpx").addEventListener("click", () => exportTrack("gpx", true));
  $("pmtiles-file").addEventListener("change", async (e) => {
    const f = e.target.files && e.target.files[0];
    if (f) await openLocalArchive(f).then(() => refreshOutlines()).catch((exc) => report("local archive", exc));
  });
  drawLegend();
  drawSky(null);
  state.config = await loadConfig();
  createMap(state.config);
  await new Promise((resolve) => (map.loaded() ? resolve() : map.once("load", resolve)));
  addOverlayLayers();
  map.on("click", (e) => selectPoint(e.lngLat.lng, e.lngLat.lat).catch((exc) => report("sky plot", exc)));
  map.on("moveend", scheduleOutlines);
  try {
    await loadServerDatasets();
    redrawCoverage();
    const wanted = new URLSearchParams(location.search).get("dataset");
    const only = state.datasets.filter((d) => d.id === wanted);
    if (wanted && !only.length) report("dataset", new Error(`no dataset ${wanted} here; this server has ${state.datasets.map((d) => d.id).join(", ")}`));
    fitTo((only.length ? only : state.datasets).map((d) => d.bounds));
    await refreshOutlines();
    setStatus(state.datasets.length ? `${state.datasets.length} dataset(s); click the map for a sky plot` : "this server serves no dataset");
  } catch (exc) {
    report("datasets", exc);
  }
  await new Promise((resolve) => (map.loaded() ? resolve() : map.once("idle", resolve)));
  state.ready = true;
  document.body.dataset.ready = "1";
}

start().catch((exc) => report("start", exc));
