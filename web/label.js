// soarguide label: one frame at a time, its grid of tiles over it; clicks go to POST /api/labels.
"use strict";
const $ = (id) => document.getElementById(id);
let info = null, index = 0, current = null;

async function getJSON(url) { const r = await fetch(url); if (!r.ok) throw new Error(`${url}: ${r.status}`); return r.json(); }
async function post(url, body) {
  const r = await fetch(url, { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  const doc = await r.json();
  if (!r.ok) throw new Error(doc.error || r.status);
  return doc;
}

function drawGrid() {
  const grid = $("grid");
  grid.style.gridTemplateColumns = `repeat(${info.cols}, 1fr)`;
  grid.style.gridTemplateRows = `repeat(${info.rows}, 1fr)`;
  // The grid covers the analysed rows only (a full frame's ground row is not labelled).
  grid.style.height = `${100 * current.grid_height}%`;
  grid.innerHTML = "";
  current.labels.forEach((row, r) => row.forEach((v, c) => {
    const cell = document.createElement("button");
    cell.className = "tile" + (v ? " yes" : "");
    cell.dataset.row = r; cell.dataset.col = c;
    cell.setAttribute("aria-label", `tile row ${r} column ${c}: ${v ? "cumuliform" : "not cumuliform"}`);
    cell.onclick = () => toggle(r, c);
    grid.appendChild(cell);
  }));
}

function status(text) { $("msg").textContent = text; }
function savedBadge(ok, text) { const b = $("saved"); b.className = "badge " + (ok ? "ok" : "down"); b.textContent = text; }

async function show(i) {
  index = Math.max(0, Math.min(info.frames.length - 1, i));
  const name = info.frames[index].name;
  current = await getJSON(`/api/labels/${encodeURIComponent(name)}`);
  $("name").textContent = `${name} (${index + 1} / ${info.frames.length})`;
  $("source").textContent = current.labelled ? "labelled" : current.source === "guess" ? "the detector's guess, not saved" : "not labelled";
  $("image").src = `/api/frames/${encodeURIComponent(name)}`;
  drawGrid();
}

async function toggle(r, c) {
  const label = current.labels[r][c] ? 0 : 1;
  try {
    const res = await post("/api/labels", { frame: current.frame, row: r, col: c, label });
    current.labels[r][c] = label; current.labelled = true; info.frames[index].labelled = true;
    $("source").textContent = "labelled";
    savedBadge(true, `saved: ${res.labelled_tiles} tiles`);
    drawGrid();
  } catch (e) { savedBadge(false, "not saved"); status(String(e)); }
}

async function acceptFrame() {
  try {
    const res = await post("/api/labels/accept", { frame: current.frame });
    current.labelled = true; info.frames[index].labelled = true;
    $("source").textContent = "labelled";
    savedBadge(true, `saved: ${res.labelled_tiles} tiles`);
  } catch (e) { savedBadge(false, "not saved"); status(String(e)); }
}

function nextUnlabelled() {
  for (let k = 1; k <= info.frames.length; k++) {
    const j = (index + k) % info.frames.length;
    if (!info.frames[j].labelled) return show(j);
  }
  status("every frame is labelled");
}

document.addEventListener("keydown", (e) => {
  if (e.key === "ArrowRight" || e.key === "n") show(index + 1);
  else if (e.key === "ArrowLeft" || e.key === "p") show(index - 1);
  else if (e.key === "Enter") acceptFrame();
  else if (e.key === "u") nextUnlabelled();
  else return;
  e.preventDefault();
});
$("prev").onclick = () => show(index - 1);
$("next").onclick = () => show(index + 1);
$("accept").onclick = acceptFrame;
$("next-unlabelled").onclick = nextUnlabelled;

(async () => {
  info = await getJSON("/api/labels");
  $("where").textContent = `writing ${info.out}`;
  if (info.labelled_tiles) savedBadge(true, `resumed: ${info.labelled_tiles} tiles`);
  const first = info.frames.findIndex((f) => !f.labelled);
  await show(first < 0 ? 0 : first);
})();
