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

// --- NMEA 0183 → epochs with satellites (for the sky plot; matching sends the raw log to the server) -------

/** Constellation letter of a GSV talker (GP GPS, GL GLONASS, GA Galileo, GB/BD BeiDou, GQ QZSS, GI NavIC). */
const TALKER_SYSTEM = { GP: "G", GL: "R", GA: "E", GB: "C", BD: "C", GQ: "J", GI: "I" };

function nmeaChecksumOk(line) {
  const star = line.lastIndexOf("*");
  if (!line.startsWith("$") || star < 0) return false;
  let c = 0;
  for (let i = 1; i < star; i++) c ^= line.charCodeAt(i);
  return c === parseInt(line.slice(star + 1, star + 3), 16);
}

function nmeaDeg(v, hemi, degDigits) {
  if (!v) return null;
  const d = Number(v.slice(0, degDigits)), m = Number(v.slice(degDigits));
  if (!Number.isFinite(d) || !Number.isFinite(m)) return null;
  const x = d + m / 60;
  return hemi === "S" || hemi === "W" ? -x : x;
}

/** (system, PRN) of a GSV satellite number, as NMEA numbers them (GLONASS 65–96, QZSS 193–202, SBAS 33–64). */
function gsvSatellite(talker, n) {
  let sys = TALKER_SYSTEM[talker];
  if (!sys) { // GN: the number tells
    if (n >= 1 && n <= 32) sys = "G";
    else if (n >= 65 && n <= 96) sys = "R";
    else if (n >= 193 && n <= 202) sys = "J";
    else if (n >= 33 && n <= 64) sys = "S";
    else return null;
  }
  if (sys === "R" && n >= 65) n -= 64;
  if (sys === "J" && n >= 193) n -= 192;
  if (sys === "C" && n > 200) n -= 200;
  if (sys === "G" && n >= 33 && n <= 64) sys = "S";
  return { constellation: sys, prn: n };
}

/**
 * Epochs of an NMEA log: a new epoch at each new time of a GGA/RMC/GNS sentence; the GSV satellites that follow
 * belong to it (tracked when they have an SNR, not tracked when listed without one; the strongest signal of a
 * satellite kept). Sentences with a wrong checksum are skipped and counted. → {epochs, skipped, sentences}
 */
export function parseNmeaEpochs(text) {
  const epochs = [];
  let cur = null, date = null, skipped = 0, sentences = 0;
  const sats = new Map();
  const startEpoch = (hhmmss) => {
    if (cur && cur.time === hhmmss) return;
    cur = { time: hhmmss, utc: null, fix: null, satellites: [] };
    sats.clear();
    epochs.push(cur);
  };
  for (const raw of text.split(/\r?\n/)) {
    const line = raw.trim();
    if (!line.startsWith("$")) continue;
    sentences++;
    if (!nmeaChecksumOk(line)) { skipped++; continue; }
    const f = line.slice(1, line.lastIndexOf("*")).split(",");
    const talker = f[0].slice(0, 2), type = f[0].slice(2);
    if (type === "RMC" && f[9] && f[9].length === 6) date = `20${f[9].slice(4, 6)}-${f[9].slice(2, 4)}-${f[9].slice(0, 2)}`;
    if ((type === "GGA" || type === "RMC" || type === "GNS") && f[1]) {
      startEpoch(f[1]);
      const [la, ns, lo, ew] = type === "RMC" ? [f[3], f[4], f[5], f[6]] : [f[2], f[3], f[4], f[5]];
      const valid = type === "RMC" ? f[2] === "A" : type === "GGA" ? Number(f[6]) > 0 : !!la;
      const lat = nmeaDeg(la, ns, 2), lon = nmeaDeg(lo, ew, 3);
      if (valid && lat !== null && lon !== null && !cur.fix) cur.fix = { lat_deg: lat, lon_deg: lon };
      if (date) cur.utc = `${date}T${f[1].slice(0, 2)}:${f[1].slice(2, 4)}:${f[1].slice(4)}Z`;
      else cur.utc = `${f[1].slice(0, 2)}:${f[1].slice(2, 4)}:${f[1].slice(4)}`;
    } else if (type === "GSV") {
      if (!cur) startEpoch(null);
      const n = f.length - 4, groups = Math.floor(n / 4);
      for (let g = 0; g < groups; g++) {
        const [prn, el, az, snr] = f.slice(4 + 4 * g, 8 + 4 * g);
        const id = gsvSatellite(talker, Number(prn));
        if (!id || el === "" || az === "") continue;
        const key = `${id.constellation}${id.prn}`;
        const cn0 = snr === "" ? null : Number(snr);
        const s = { ...id, az_deg: Number(az), el_deg: Number(el), cn0_dbhz: cn0, tracked: cn0 !== null && cn0 > 0 };
        const old = sats.get(key);
        if (!old) { sats.set(key, s); cur.satellites.push(s); }
        else if ((s.cn0_dbhz ?? -1) > (old.cn0_dbhz ?? -1)) Object.assign(old, s);
      }
    }
  }
  return { epochs: epochs.filter((e) => e.satellites.length || e.fix), skipped, sentences };
}
