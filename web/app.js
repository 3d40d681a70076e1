// soarguide dashboard: state over a WebSocket (polling /api/state as a fallback),
// the annotated frame refreshed by URL, a polar sky map on a canvas.
"use strict";
const $ = (id) => document.getElementById(id);
let lastState = null, ws = null, lastMsg = 0;

function fmt(v, digits = 0, unit = "") {
  return v === null || v === undefined || Number.isNaN(v) ? "-" : `${Number(v).toFixed(digits)}${unit}`;
}

function badge(el, ok, text) { el.textContent = text; el.className = "badge " + (ok ? "ok" : "down"); }

function drawSky(s) {
  const c = $("sky"), g = c.getContext("2d"), W = c.width, R = W / 2 - 14, cx = W / 2, cy = W / 2;
  g.clearRect(0, 0, W, W);
  const map = s.skymap, bands = map.elevation_bands_deg, ev = map.evidence, bin = map.azimuth_bin_deg;
  const r = (el) => R * (1 - Math.max(0, Math.min(90, el)) / 90);
  let max = 1; ev.forEach((row) => row.forEach((v) => { if (v > max) max = v; }));
  for (let b = 0; b < ev.length; b++) {
    for (let a = 0; a < ev[b].length; a++) {
      const v = ev[b][a]; if (v <= 0.01) continue;
      const a0 = (a * bin - 90) * Math.PI / 180, a1 = ((a + 1) * bin - 90) * Math.PI / 180;
      g.beginPath(); g.arc(cx, cy, r(bands[b]), a0, a1); g.arc(cx, cy, r(bands[b + 1]), a1, a0, true); g.closePath();
      const t = Math.min(1, v / max); g.fillStyle = `rgba(${Math.round(80 + 175 * t)},${Math.round(200 * t)},60,${0.25 + 0.75 * t})`; g.fill();
    }
  }
  g.strokeStyle = "#33475b"; g.lineWidth = 1;
  [0, 30, 60].forEach((el) => { g.beginPath(); g.arc(cx, cy, r(el), 0, 2 * Math.PI); g.stroke(); });
  g.fillStyle = "#8aa0b4"; g.font = "12px sans-serif"; g.textAlign = "center";
  [["N", 0], ["E", 90], ["S", 180], ["W", 270]].forEach(([n, d]) => {
    const t = (d - 90) * Math.PI / 180; g.fillText(n, cx + (R + 8) * Math.cos(t), cy + (R + 8) * Math.sin(t) + 4);
  });
  const hd = s.vehicle.heading_deg;
  if (hd !== null) {
    const t = (hd - 90) * Math.PI / 180; g.strokeStyle = "#58a6ff"; g.lineWidth = 3;
    g.beginPath(); g.moveTo(cx, cy); g.lineTo(cx + R * Math.cos(t), cy + R * Math.sin(t)); g.stroke();
  }
  const tg = s.guidance && s.guidance.target;
  if (tg) {
    const t = (tg.bearing_deg - 90) * Math.PI / 180, rr = r(tg.elevation_deg);
    g.fillStyle = "#f0b429"; g.beginPath(); g.arc(cx + rr * Math.cos(t), cy + rr * Math.sin(t), 7, 0, 2 * Math.PI); g.fill();
  }
}

// Cloud tracks in plan view: each at its estimated ground position with its 2-sigma error ellipse, the aircraft
// at the centre, the scale fitted to the farthest track (at least 2 km across).
function drawTracks(s) {
  const c = $("tracks"), g = c.getContext("2d"), W = c.width, cx = W / 2, cy = W / 2;
  g.clearRect(0, 0, W, W);
  const tracks = (s.skymap && s.skymap.tracks) || [], v = s.vehicle;
  const n0 = v.north_m || 0, e0 = v.east_m || 0;
  let span = 1000;
  tracks.forEach((t) => { span = Math.max(span, Math.abs(t.north_m - n0) + 2 * t.sigma_major_m, Math.abs(t.east_m - e0) + 2 * t.sigma_major_m); });
  span = Math.min(span * 1.1, 20000);
  const k = (W / 2 - 12) / span, X = (east) => cx + (east - e0) * k, Y = (north) => cy - (north - n0) * k;
  g.strokeStyle = "#33475b"; g.lineWidth = 1;
  g.beginPath(); g.arc(cx, cy, 1000 * k, 0, 2 * Math.PI); g.stroke();
  g.fillStyle = "#8aa0b4"; g.font = "11px sans-serif"; g.textAlign = "left";
  g.fillText("1 km", cx + 1000 * k * 0.72, cy - 1000 * k * 0.72);
  const tg = s.guidance && s.guidance.target;
  tracks.forEach((t) => {
    // The ellipse's major axis bearing is clockwise from north; the canvas turns clockwise from east (x).
    const rot = (t.major_axis_deg - 90) * Math.PI / 180;
    g.setLineDash(t.confirmed ? [] : [4, 3]);
    g.strokeStyle = tg && tg.track_id === t.id ? "#f0b429" : "#8fd694"; g.lineWidth = 1.5;
    g.beginPath();
    g.ellipse(X(t.east_m), Y(t.north_m), Math.max(2, 2 * t.sigma_major_m * k), Math.max(2, 2 * t.sigma_minor_m * k), rot, 0, 2 * Math.PI);
    g.stroke();
    g.setLineDash([]);
    g.fillStyle = "#e6edf3"; g.fillText(`${t.id}`, X(t.east_m) + 4, Y(t.north_m) - 4);
  });
  if (tg && tg.north_m !== null && tg.north_m !== undefined) {
    g.fillStyle = "#f0b429"; g.beginPath(); g.arc(X(tg.east_m), Y(tg.north_m), 5, 0, 2 * Math.PI); g.fill();
  }
  const hd = v.heading_deg === null || v.heading_deg === undefined ? 0 : v.heading_deg, a = hd * Math.PI / 180;
  const tip = (d, off) => [cx + d * Math.sin(a + off), cy - d * Math.cos(a + off)];
  g.fillStyle = "#58a6ff"; g.beginPath();
  [tip(9, 0), tip(7, 2.5), tip(7, -2.5)].forEach(([x, y], i) => (i ? g.lineTo(x, y) : g.moveTo(x, y)));
  g.closePath(); g.fill();
  const confirmed = tracks.filter((t) => t.confirmed).length;
  $("track-count").textContent = `${confirmed} confirmed, ${tracks.length - confirmed} tentative`;
}

// The last frame's tiles as a grid of numbers (row 0 at the top): the detector's score per tile, marked when
// cumuliform; the excluded (ground) row greyed.
function drawTiles(quads) {
  const body = $("tiles").querySelector("tbody");
  const rows = Math.max(0, ...quads.map((q) => q.row + 1)), cols = Math.max(0, ...quads.map((q) => q.col + 1));
  body.replaceChildren();
  for (let r = 0; r < rows; r++) {
    const tr = document.createElement("tr");
    for (let c = 0; c < cols; c++) {
      const q = quads.find((x) => x.row === r && x.col === c) || {};
      const td = document.createElement("td");
      td.textContent = q.excluded ? "-" : (typeof q.score === "number" ? q.score.toFixed(2) : "?");
      td.className = q.excluded ? "ex" : (q.cumuliform ? "cu" : "");
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
}

function render(s) {
  lastState = s;
  const v = s.vehicle, d = s.detector, gd = s.guidance;
  const au = s.authority || {};
  controlsState(gd || {}, au);
  badge($("vlink"), v.link_ok && !au.override,
    "vehicle: " + (v.link_ok ? (au.firmware_mode || v.flight_mode) : "link down") +
    (au.override ? " — operator override: hands off (Re-enable diverting to take it back)" : ""));
  badge($("cam"), d.camera_ok, "camera: " + (d.camera_ok ? "ok" : "down"));
  const method = {tile_classifier: "tile classifier", tile_cnn: "tile CNN", pretrained: "pretrained features",
    canny_hough: "paper's Canny + Hough"}[d.method] || d.method;
  $("fps").textContent = `${method}${d.fallback_reason ? " (learned model unusable: fallback)" : ""}, ` +
    `${fmt(d.fps, 1)} fps, latency ${fmt(d.latency_ms_p50, 0)} ms, dropped ${d.dropped_frames}`;
  $("fps").title = d.fallback_reason || "";
  drawTiles(d.last_quadrants || []);
  $("coverage").textContent = `coverage ${fmt(100 * s.skymap.coverage, 0)} %`;
  const rows = [["mode", au.firmware_mode || v.flight_mode], ["stage", v.soaring_stage],
    ["altitude above home", fmt(v.alt_rel_m, 0, " m")], ["climb", fmt(v.climb_mps, 2, " m/s")],
    ["airspeed", fmt(v.airspeed_mps, 1, " m/s")], ["in the air", v.in_air ? "yes" : "no"],
    ["heading", fmt(v.heading_deg, 0, "\u00b0")],
    ["wind", v.wind ? `from ${fmt(v.wind.from_deg, 0, "\u00b0")} at ${fmt(v.wind.speed_mps, 1, " m/s")} (${v.wind.source})`
      : "none from the autopilot: aiming at clouds"],
    ["position", v.lat_deg === null ? "-" : `${fmt(v.lat_deg, 5)}, ${fmt(v.lon_deg, 5)}`],
    ["flight time", fmt(s.time.flight_s, 0, " s")], ["commands", `${v.commands_acked}/${v.commands_sent} acked`]];
  $("vehicle").innerHTML = rows.map(([k, x]) => `<dt>${k}</dt><dd>${x}</dd>`).join("");
  const tr = gd.transitions && gd.transitions.length ? gd.transitions[gd.transitions.length - 1] : null;
  const tg = gd.target, ct = s.control || {};
  $("decision").textContent = `${gd.state}${gd.enabled ? "" : " (diverting paused)"}` +
    (au.may_divert && au.may_divert !== "yes" ? ` (not commanding: ${au.may_divert})` : "") +
    (tr ? ` \u2014 ${tr.reason}` : "") +
    (tg ? ` | target ${fmt(tg.bearing_deg, 0, "\u00b0")}, ${fmt(tg.distance_m / 1000, 2, " km")}` : "") +
    (ct.owner ? ` | the vehicle flies ${ct.owner}'s command` : "") +
    (ct.handback_owed ? ` | hand-back not yet taken, sending again: ${ct.handback_owed}` : "") +
    (ct.restore_owed ? ` | ${ct.restore_owed}` : "");
  const body = $("ranked").querySelector("tbody"), cands = gd.candidates || [];
  // An empty table looks like a broken page; say why there is nothing to rank (in the demo it happens in
  // most circles while thermalling, when a frame looking at the distant cloud scores it low).
  body.innerHTML = cands.length === 0 ? `<tr class="none"><td colspan="6">no heading to rank: no cloud in the ` +
    `sky map above the evidence floor (coverage ${fmt(100 * s.skymap.coverage, 0)} %)</td></tr>` : cands.map((c) =>
    `<tr class="${c.chosen ? "chosen" : ""} ${c.reachable ? "" : "unreach"}"><td>${fmt(c.bearing_deg, 0, "\u00b0")}</td>` +
    `<td>${fmt(c.elevation_deg, 1, "\u00b0")}</td><td>${fmt(c.distance_m / 1000, 2, " km")}</td>` +
    `<td>${c.reachable ? "yes" : "no"}</td><td>${fmt(c.score, 1)}</td><td>${c.reason}</td></tr>`).join("");
  $("events").innerHTML = s.events.slice().reverse().map((e) => `<li>t=${fmt(e.t, 0)} s ${e.kind}: ${e.message}</li>`).join("");
  drawSky(s);
  drawTracks(s);
}

function connect() {
  ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/ws`);
  ws.onmessage = (m) => { lastMsg = Date.now(); badge($("link"), true, "app: live"); try { render(JSON.parse(m.data)); } catch (e) { console.error(e); } };
  ws.onclose = () => { badge($("link"), false, "app: down"); setTimeout(connect, 1500); };
}

setInterval(() => {  // frame refresh, and stale-connection indicator
  $("frame").src = "/api/frame.jpg?t=" + Date.now();
  if (Date.now() - lastMsg > 3000) badge($("link"), false, "app: down");
}, 700);

async function control(path, body) {
  const token = $("token").value;
  const r = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json", ...(token ? { Authorization: "Bearer " + token } : {}) }, body: JSON.stringify(body || {}) });
  $("control-msg").textContent = r.ok ? `${path}: done` : `${path}: refused (${r.status}${r.status === 401 ? ", read-only without a valid token" : ""})`;
}
// One button for diverting, saying what pressing it does now; both controls look disabled without a token
// (read-only), rather than answering 401 after a click.
let divertingOn = true, overridden = false;
// After an operator override the one action is to re-enable (a person takes responsibility again).
$("toggle").onclick = () => control("/api/guidance", { enabled: overridden || !divertingOn });
$("scan").onclick = () => control("/api/scan");
function controlsState(gd, au) {
  divertingOn = gd.enabled !== false;
  overridden = !!(au && au.override);
  $("toggle").textContent = overridden ? "Re-enable diverting" : (divertingOn ? "Pause diverting" : "Enable diverting");
  $("diverting-state").textContent = `diverting: ${overridden ? "hands off (operator override)" : (divertingOn ? "on" : "paused")}`;
  const sc = gd.scan || {};
  $("scan-state").textContent = `360\u00b0 scan: ${sc.state || "none"}${sc.note ? " \u2014 " + sc.note : ""}`;
  const readOnly = !$("token").value;
  for (const b of document.querySelectorAll("button.control")) {
    b.disabled = readOnly;
    b.title = readOnly ? "read-only: enter the control token" : "";
  }
}
$("token").addEventListener("input", () => { if (lastState) controlsState(lastState.guidance || {}, lastState.authority); });
// A demo link carries its control token in the fragment (#token=...), which never reaches the server logs.
function tokenFromLink() {
  const fromLink = new URLSearchParams(location.hash.slice(1)).get("token");
  if (fromLink) { $("token").value = fromLink; $("control-msg").textContent = "Control token from the link."; }
  if (lastState) controlsState(lastState.guidance || {}, lastState.authority);   // live at once, not at the next message
}
tokenFromLink();
window.addEventListener("hashchange", tokenFromLink);
connect();
