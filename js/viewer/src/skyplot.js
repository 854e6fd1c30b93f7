// The sky plot on a 2-D canvas: zenith in the centre, north up, azimuth clockwise, elevation linear in the
// radius (as tools/shadowmatch/evaluation/plots.py plot_skyplot draws it). The building boundary fills the
// sky between it and the horizon; satellites are coloured by what the receiver did with them.

export const COLORS = {
  background: "#ffffff",
  sky: "#eef5fb",
  grid: "#b8c4ce",
  buildings: "#8c8c8c",
  boundary: "#4d4d4d",
  strong: "#2ca02c",
  weak: "#ff7f0e",
  notTracked: "#d62728",
  text: "#333333",
};

/** Satellite class as the matcher's 3-class schemes see it (core/scoring.py observation_classes). */
export function satelliteClass(sat, thresholdDbhz) {
  if (!sat.tracked) return "not_tracked";
  const c = sat.cn0_dbhz;
  if (c === null || c === undefined || !Number.isFinite(c)) return "strong";
  return c < thresholdDbhz ? "weak" : "strong";
}

/** Elevations [deg] whose rings are labelled (0° is the horizon circle, 90° the zenith). */
export const RING_LABELS_DEG = [0, 30, 60];

const CLASS_COLOR = { strong: COLORS.strong, weak: COLORS.weak, not_tracked: COLORS.notTracked };

/** Canvas position of (azimuth, elevation) [deg]. */
export function skyXY(geom, azDeg, elDeg) {
  const r = (geom.radius * (90 - Math.max(0, Math.min(90, elDeg)))) / 90;
  const a = (azDeg * Math.PI) / 180;
  return [geom.cx + r * Math.sin(a), geom.cy - r * Math.cos(a)];
}

export function skyGeometry(canvas) {
  const w = canvas.width, h = canvas.height;
  return { cx: w / 2, cy: h / 2, radius: Math.min(w, h) / 2 - 22 };
}

/**
 * Draw the sky plot. `elDeg`: the boundary (nAz values, bin k at azimuth (k + ½)·360/nAz) or null;
 * `satellites`: [{az_deg, el_deg, tracked, cn0_dbhz, id}] or []. Returns what was drawn, per class.
 */
export function drawSkyplot(canvas, elDeg, satellites, thresholdDbhz) {
  const ctx = canvas.getContext("2d");
  const g = skyGeometry(canvas);
  const { cx, cy, radius } = g;
  ctx.save();
  ctx.fillStyle = COLORS.background;
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.beginPath();
  ctx.arc(cx, cy, radius, 0, 2 * Math.PI);
  ctx.fillStyle = COLORS.sky;
  ctx.fill();

  if (elDeg && elDeg.length) {
    // buildings: between the horizon circle and the stepped boundary (even-odd fill)
    const n = elDeg.length;
    ctx.beginPath();
    ctx.arc(cx, cy, radius, 0, 2 * Math.PI);
    const toCanvasAngle = (azDeg) => ((azDeg - 90) * Math.PI) / 180;
    for (let k = 0; k < n; k++) {
      const r = (radius * (90 - Math.max(0, elDeg[k]))) / 90;
      const a0 = toCanvasAngle((k * 360) / n), a1 = toCanvasAngle(((k + 1) * 360) / n);
      if (k === 0) ctx.moveTo(cx + r * Math.cos(a0), cy + r * Math.sin(a0));
      ctx.arc(cx, cy, r, a0, a1);
    }
    ctx.closePath();
    ctx.fillStyle = COLORS.buildings;
    ctx.fill("evenodd");
    ctx.strokeStyle = COLORS.boundary;
    ctx.lineWidth = 1;
    ctx.stroke();
  }

  // grid: elevation rings every 30°, spokes every 30°, cardinal labels
  ctx.strokeStyle = COLORS.grid;
  ctx.lineWidth = 0.8;
  for (const el of RING_LABELS_DEG) {
    ctx.beginPath();
    ctx.arc(cx, cy, (radius * (90 - el)) / 90, 0, 2 * Math.PI);
    ctx.stroke();
  }
  for (let az = 0; az < 360; az += 30) {
    const [x, y] = skyXY(g, az, 0);
    ctx.beginPath();
    ctx.moveTo(cx, cy);
    ctx.lineTo(x, y);
    ctx.stroke();
  }
  ctx.fillStyle = COLORS.text;
  ctx.font = "12px sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "middle";
  for (const [az, label] of [[0, "N"], [90, "E"], [180, "S"], [270, "W"]]) {
    const a = (az * Math.PI) / 180;
    ctx.fillText(label, cx + (radius + 12) * Math.sin(a), cy - (radius + 12) * Math.cos(a));
  }
  // elevation labels on the rings, between the spokes at 15° azimuth (a white halo keeps them legible on grey)
  ctx.font = "10px sans-serif";
  ctx.lineWidth = 3;
  ctx.strokeStyle = "rgba(255,255,255,0.85)";
  for (const el of RING_LABELS_DEG) {
    const [x, y] = skyXY(g, 15, el);
    const text = `${el}°`;
    ctx.strokeText(text, x, y);
    ctx.fillText(text, x, y);
  }

  const drawn = { strong: 0, weak: 0, not_tracked: 0, below_horizon: 0 };
  for (const s of satellites || []) {
    if (!(s.el_deg >= 0)) { drawn.below_horizon++; continue; }
    const cls = satelliteClass(s, thresholdDbhz);
    const [x, y] = skyXY(g, s.az_deg, s.el_deg);
    ctx.beginPath();
    ctx.arc(x, y, 6, 0, 2 * Math.PI);
    ctx.fillStyle = CLASS_COLOR[cls];
    ctx.fill();
    ctx.strokeStyle = "#000000";
    ctx.lineWidth = 0.7;
    ctx.stroke();
    if (s.id) {
      ctx.fillStyle = COLORS.text;
      ctx.font = "9px sans-serif";
      ctx.textAlign = "left";
      ctx.fillText(s.id, x + 7, y - 6);
    }
    drawn[cls]++;
  }
  ctx.restore();
  return drawn;
}
