// What the observations panel accepts: a raw NMEA 0183 log (sent as text/plain to /v1/match/batch), or
// JSON: one Epoch, a list of epochs, JSON Lines of epochs, a BatchRequest ({"epochs": [...]}) or a
// MatchRequest ({"epoch": {...}}) (docs/observations.md, docs/api.md).

/** → {kind: "nmea", text} | {kind: "json", epochs} | {kind: "empty"}; throws Error with a message. */
export function parseObservations(text) {
  const t = (text || "").trim();
  if (!t) return { kind: "empty" };
  if (t.startsWith("$") || t.startsWith("!")) return { kind: "nmea", text: t + "\n" };
  let value;
  try {
    value = JSON.parse(t);
  } catch (whole) {
    // JSON Lines: one epoch per line
    const lines = t.split(/\r?\n/).filter((l) => l.trim());
    try {
      value = lines.map((l) => JSON.parse(l));
    } catch (exc) {
      if (lines.some((l) => l.trim().startsWith("$"))) return { kind: "nmea", text: t + "\n" };
      throw new Error(`not NMEA and not JSON: ${whole.message}`);
    }
  }
  let epochs;
  if (Array.isArray(value)) epochs = value;
  else if (value && Array.isArray(value.epochs)) epochs = value.epochs;
  else if (value && value.epoch && typeof value.epoch === "object") epochs = [value.epoch];
  else if (value && Array.isArray(value.satellites)) epochs = [value];
  else throw new Error("JSON must be an epoch, a list of epochs, {\"epochs\": [...]} or {\"epoch\": {...}}");
  epochs.forEach((e, i) => {
    if (!e || typeof e !== "object" || !Array.isArray(e.satellites)) throw new Error(`epoch ${i} has no "satellites" list`);
  });
  return { kind: "json", epochs };
}

/** Satellite label as the core writes it: constellation letter and two-digit PRN (G05). */
export function satelliteId(s) {
  const prn = Number.isFinite(s.prn) ? String(s.prn).padStart(2, "0") : "?";
  return `${s.constellation || "?"}${prn}`;
}
