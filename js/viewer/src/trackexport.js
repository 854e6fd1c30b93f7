// The matched track as a file: GeoJSON (RFC 7946: the fixes as Points with their fields, the track as a
// LineString, the 95 % ellipses as Polygons) or GPX 1.1 (a track point per fix; the uncertainty in
// <extensions>, as `shadowmatch match -o track.gpx` writes it: core/fixformats.py).

const GPX_NS = "urn:shadowmatch:gpx:1";

const xml = (s) => String(s).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;").replace(/"/g, "&quot;");
const hasPos = (f) => f.ok && Number.isFinite(f.lat_deg) && Number.isFinite(f.lon_deg);

/** GeoJSON text of the fixes (and their ellipse rings, from `ringOf(fix)` → [[lon, lat], …] or null). */
export function trackGeoJSON(fixes, ringOf) {
  const features = [];
  const line = [];
  fixes.forEach((f, i) => {
    const props = { index: i, kind: "fix" };
    for (const [k, v] of Object.entries(f)) if (k !== "lat_deg" && k !== "lon_deg") props[k] = v;
    const geom = hasPos(f) ? { type: "Point", coordinates: [f.lon_deg, f.lat_deg] } : null;
    features.push({ type: "Feature", properties: props, geometry: geom });
    if (hasPos(f)) line.push([f.lon_deg, f.lat_deg]);
  });
  if (line.length >= 2) features.push({ type: "Feature", properties: { kind: "track" }, geometry: { type: "LineString", coordinates: line } });
  fixes.forEach((f, i) => {
    const ring = hasPos(f) ? ringOf(f) : null;
    if (ring) features.push({ type: "Feature", properties: { index: i, kind: "ellipse95", utc: f.utc, radius95_m: f.radius95_m ?? null }, geometry: { type: "Polygon", coordinates: [ring] } });
  });
  return JSON.stringify({ type: "FeatureCollection", features }) + "\n";
}

/** GPX 1.1 text of the fixes: one segment per run of fixes with a position. */
export function trackGPX(fixes, name = "shadowmatch") {
  const out = ['<?xml version="1.0" encoding="UTF-8"?>',
    `<gpx version="1.1" creator="shadowmatch viewer" xmlns="http://www.topografix.com/GPX/1/1" xmlns:sm="${GPX_NS}">`,
    `<trk><name>${xml(name)}</name>`];
  let open = false;
  for (const f of fixes) {
    if (!hasPos(f)) { if (open) { out.push("</trkseg>"); open = false; } continue; }
    if (!open) { out.push("<trkseg>"); open = true; }
    const ext = ["radius95_m", "sigma_east_m", "sigma_north_m", "ellipse_semi_major_m", "ellipse_semi_minor_m", "ellipse_azimuth_deg"]
      .filter((k) => Number.isFinite(f[k])).map((k) => `<sm:${k}>${f[k].toFixed(3)}</sm:${k}>`).join("") +
      (f.quality ? `<sm:quality>${xml(f.quality)}</sm:quality>` : "");
    const ele = Number.isFinite(f.h_m) ? `<ele>${f.h_m.toFixed(3)}</ele>` : "";
    const time = f.utc ? `<time>${xml(f.utc)}</time>` : "";
    const sat = f.n_satellites ? `<sat>${f.n_satellites}</sat>` : "";
    out.push(`<trkpt lat="${f.lat_deg.toFixed(9)}" lon="${f.lon_deg.toFixed(9)}">${ele}${time}${sat}<extensions>${ext}</extensions></trkpt>`);
  }
  if (open) out.push("</trkseg>");
  out.push("</trk>", "</gpx>", "");
  return out.join("\n");
}

/** Offer `text` as a download named `filename`. */
export function download(text, filename, type) {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement("a");
  a.href = url;
  a.download = filename;
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}
