// vlnkit view: the episode table and episode pages. Plain JavaScript, no build step.
// Data comes from <script> files (data/index.js, data/scans/SCAN.js) that call vlnkit.receive,
// so the same page works from the server and from exported files opened with file://.
// All page state lives in the URL hash: #/?sort=..&scan=.. (table), #/episode/ID?step=..&run=..
"use strict";

const vlnkit = (() => {
  const loaded = {};
  const waiting = {};
  function settle(key, value, ok) {
    loaded[key] = {value, ok};
    for (const w of waiting[key] || []) (ok ? w.resolve : w.reject)(value);
    delete waiting[key];
  }
  function receive(key, value) { settle(key, value, true); }
  function fail(key, message) { settle(key, new Error(message), false); }
  function load(key, src) {
    if (key in loaded) return loaded[key].ok ? Promise.resolve(loaded[key].value) : Promise.reject(loaded[key].value);
    return new Promise((resolve, reject) => {
      const first = !(key in waiting);
      (waiting[key] = waiting[key] || []).push({resolve, reject});
      if (!first) return;
      const script = document.createElement("script");
      script.src = src;
      script.onerror = () => fail(key, `Could not load ${src}. If these are exported files, copy the whole ` +
        "folder; if a server made this page, it may have stopped (run vlnkit view again).");
      script.onload = () => { if (!(key in loaded)) fail(key, `${src} held no data for ${key}.`); };
      document.head.appendChild(script);
    });
  }
  return {receive, fail, load};
})();

const COLORS = ["#d62728", "#1f77b4", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf", "#7f7f7f"];
const TABLE_COLUMNS = ["sr", "ne", "spl", "ndtw", "tl", "steps"];
const LOWER_IS_BETTER = new Set(["ne", "oe"]);
const HIGHER_IS_BETTER = new Set(["sr", "osr", "spl", "ndtw", "sdtw", "cls"]);  // TL and steps: no best
const app = document.getElementById("app");
const SVG = "http://www.w3.org/2000/svg";

function esc(text) {
  return String(text).replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
}
function fmt(value, key) {
  if (value === null || value === undefined || Number.isNaN(value)) return "";
  if (key === "steps" || key === "num_episodes") return String(Math.round(value));
  return Number(value).toFixed(key === "ne" || key === "oe" || key === "tl" ? 2 : 3);
}
function showError(message) {
  document.body.dataset.ready = "error";
  app.innerHTML = `<div class="error" id="error"><h2>vlnkit view cannot show this page</h2>` +
    `<p>${esc(message)}</p><p><a href="#/">Back to the episode table</a></p></div>`;
}
window.addEventListener("error", e => showError(`A script failed: ${e.message}`));
window.addEventListener("unhandledrejection", e => showError(String((e.reason && e.reason.message) || e.reason)));

function parseHash() {
  const hash = location.hash.replace(/^#/, "") || "/";
  const at = hash.indexOf("?");
  return {path: at < 0 ? hash : hash.slice(0, at), params: new URLSearchParams(at < 0 ? "" : hash.slice(at + 1))};
}
function query(state) {
  const p = new URLSearchParams();
  for (const [k, v] of Object.entries(state)) if (v !== "" && v !== null && v !== undefined) p.set(k, v);
  return p.toString();
}

// ------------------------------------------------------------------ the table
function tableState(params) {
  return {sort: params.get("sort") || "id", dir: params.get("dir") === "desc" ? "desc" : "asc",
          scan: params.get("scan") || "", run: params.get("run") || "0", ok: params.get("ok") || "",
          nemin: params.get("nemin") || "", nemax: params.get("nemax") || "",
          run2: params.get("run2") || "", ok2: params.get("ok2") || ""};  // a second run's success ("": the last run)
}
function summaryTable(index) {
  const head = index.runs.map((r, i) => `<th><span class="runname" style="background:${COLORS[i % COLORS.length]}"></span>${esc(r.name)}</th>`).join("");
  const rows = index.summary_keys.map(key => {
    const values = index.runs.map(r => r.summary[key]);
    const best = LOWER_IS_BETTER.has(key) ? Math.min(...values) : HIGHER_IS_BETTER.has(key) ? Math.max(...values) : null;
    const cells = values.map(v => `<td class="${v === best && values.length > 1 ? "best" : ""}" data-key="${key}">${fmt(v, key === "steps" ? "tl" : key)}</td>`).join("");
    return `<tr><th class="id">${esc(key)}</th>${cells}</tr>`;
  }).join("");
  return `<table id="summary"><thead><tr><th class="id">metric</th>${head}</tr></thead><tbody>${rows}</tbody></table>`;
}
function filteredRows(index, st) {
  const ep = index.episodes, run = index.scores[Number(st.run)] || index.scores[0];
  const other = index.scores[st.run2 === "" ? index.scores.length - 1 : Number(st.run2)] || index.scores[0];
  const lo = st.nemin === "" ? -Infinity : Number(st.nemin), hi = st.nemax === "" ? Infinity : Number(st.nemax);
  const rows = [];
  for (let k = 0; k < ep.id.length; k++) {
    if (st.scan && ep.scan[k] !== st.scan) continue;
    if (st.ok === "1" && run.sr[k] !== 1) continue;
    if (st.ok === "0" && run.sr[k] !== 0) continue;
    if (st.ok2 === "1" && other.sr[k] !== 1) continue;
    if (st.ok2 === "0" && other.sr[k] !== 0) continue;
    if (run.ne[k] < lo || run.ne[k] > hi) continue;
    rows.push(k);
  }
  const key = st.sort, sign = st.dir === "desc" ? -1 : 1;
  const value = key === "id" || key === "scan" || key === "shortest" ? (k => ep[key][k])
    : (k => { const [r, m] = key.split("."); return (index.scores[Number(r)] || {})[m] ? index.scores[Number(r)][m][k] : 0; });
  const natural = (a, b) => (typeof a === "string" ? a.localeCompare(b, undefined, {numeric: true}) : a - b);
  rows.sort((a, b) => sign * natural(value(a), value(b)) || a - b);
  return rows;
}
function filterBar(index, st) {
  const scans = [...new Set(index.episodes.scan)].sort();
  const opt = (v, label, sel) => `<option value="${esc(v)}"${v === sel ? " selected" : ""}>${esc(label)}</option>`;
  return `<div class="filters">` +
    `<label>scan <select id="f-scan">${opt("", "all scans", st.scan)}${scans.map(s => opt(s, s, st.scan)).join("")}</select></label>` +
    `<label>filter on <select id="f-run">${index.runs.map((r, i) => opt(String(i), r.name, st.run)).join("")}</select></label>` +
    `<label>success <select id="f-ok">${opt("", "any", st.ok)}${opt("1", "succeeded", st.ok)}${opt("0", "failed", st.ok)}</select></label>` +
    (index.runs.length > 1 ? `<label>and <select id="f-run2">${index.runs.map((r, i) => opt(String(i), r.name, st.run2 || String(index.runs.length - 1))).join("")}</select></label>` +
      `<label>success <select id="f-ok2">${opt("", "any", st.ok2)}${opt("1", "succeeded", st.ok2)}${opt("0", "failed", st.ok2)}</select></label>` : "") +
    `<label>NE (first) from <input id="f-nemin" type="number" step="0.5" value="${esc(st.nemin)}"> to ` +
    `<input id="f-nemax" type="number" step="0.5" value="${esc(st.nemax)}"> m</label>` +
    `<span id="count"></span></div>`;
}
function episodeTable(index, st, rows, back) {
  const sorted = k => (st.sort === k ? ` sorted-${st.dir}` : "");
  const th = (k, label, cls = "") => `<th class="sortable ${cls}${sorted(k)}" data-sort="${k}">${label}</th>`;
  let head1 = `<th colspan="3"></th>`, head2 = th("id", "instr_id", "id") + th("scan", "scan", "scan") + th("shortest", "shortest m");
  index.runs.forEach((r, i) => {
    head1 += `<th colspan="${TABLE_COLUMNS.length}"><span class="runname" style="background:${COLORS[i % COLORS.length]}"></span>${esc(r.name)}</th>`;
    head2 += TABLE_COLUMNS.map(m => th(`${i}.${m}`, m)).join("");
  });
  const ep = index.episodes, body = [];
  for (const k of rows) {
    let cells = `<td class="id"><a href="#/episode/${encodeURIComponent(ep.id[k])}?from=${encodeURIComponent(back)}">${esc(ep.id[k])}</a></td>` +
      `<td class="scan">${esc(ep.scan[k])}</td><td>${fmt(ep.shortest[k], "tl")}</td>`;
    for (const s of index.scores) {
      cells += TABLE_COLUMNS.map(m => `<td${m === "sr" ? ` class="${s.sr[k] ? "ok" : "bad"}"` : ""}>${fmt(s[m][k], m)}</td>`).join("");
    }
    body.push(`<tr data-id="${esc(ep.id[k])}">${cells}</tr>`);
  }
  return `<div class="tablewrap"><table id="episodes"><thead><tr>${head1}</tr><tr>${head2}</tr></thead><tbody>${body.join("")}</tbody></table></div>`;
}
function showTable(index, params) {
  const st = tableState(params);
  const back = query(st);
  const rows = filteredRows(index, st);
  app.innerHTML = `<h2>Summary (as vlnkit score prints it)</h2>${summaryTable(index)}` +
    `<h2>Episodes</h2>${filterBar(index, st)}${episodeTable(index, st, rows, back)}`;
  document.getElementById("count").textContent = `${rows.length} of ${index.episodes.id.length} episodes shown`;
  const go = change => { location.hash = "#/?" + query({...st, ...change}); };
  for (const [id, key] of [["f-scan", "scan"], ["f-run", "run"], ["f-ok", "ok"], ["f-nemin", "nemin"], ["f-nemax", "nemax"],
                           ["f-run2", "run2"], ["f-ok2", "ok2"]]) {
    const control = document.getElementById(id);
    if (control) control.addEventListener("change", e => go({[key]: e.target.value}));
  }
  for (const cell of app.querySelectorAll("th[data-sort]")) {
    cell.addEventListener("click", () => {
      const key = cell.dataset.sort;
      go({sort: key, dir: st.sort === key && st.dir === "asc" ? "desc" : "asc"});
    });
  }
  document.body.dataset.ready = "table";
}

// ------------------------------------------------------------------ an episode
function svgEl(name, attrs, parent) {
  const el = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) el.setAttribute(k, v);
  if (parent) parent.appendChild(el);
  return el;
}
function points(scan, indices) {
  return indices.map(i => scan.px[i]).filter(p => p).map(p => p.join(",")).join(" ");
}
const MAP_BOX = [880, 620];  // pixels the map is drawn into
function frame(svg, box) {  // the map units per screen pixel: markers are drawn that much larger
  const [x, y, w, h] = box, scale = Math.min(MAP_BOX[0] / w, MAP_BOX[1] / h);
  svg.setAttribute("viewBox", `${x} ${y} ${w} ${h}`);
  svg.setAttribute("width", Math.round(w * scale));
  svg.setAttribute("height", Math.round(h * scale));
  return 1 / scale;
}
function episodeBox(scan, ep, runs, level) {
  const pts = [...ep.path, ...runs.flatMap(r => (r ? r.traj.map(s => s[0]) : []))].map(i => scan.px[i]).filter(p => p);
  if (!pts.length) return [0, 0, level.width, level.height];
  const xs = pts.map(p => p[0]), ys = pts.map(p => p[1]), pad = 60, least = 260;
  let x0 = Math.min(...xs) - pad, y0 = Math.min(...ys) - pad, w = Math.max(...xs) + pad - x0, h = Math.max(...ys) + pad - y0;
  if (w < least) { x0 -= (least - w) / 2; w = least; }
  if (h < least) { y0 -= (least - h) / 2; h = least; }
  return [x0, y0, w, h];
}
function buildMap(scan, ep, runs, zoom) {
  const svg = document.getElementById("map");
  const level = scan.levels[0];
  const k = frame(svg, zoom === "scan" ? [0, 0, level.width, level.height] : episodeBox(scan, ep, runs, level));
  const image = svgEl("image", {x: 0, y: 0, width: level.width, height: level.height, id: "plan"}, svg);
  const edges = svgEl("g", {}, svg), nodes = svgEl("g", {}, svg);
  for (const [i, j] of scan.edges) {
    const a = scan.px[i], b = scan.px[j];
    if (a && b) svgEl("line", {x1: a[0], y1: a[1], x2: b[0], y2: b[1], class: "edge", "data-i": i, "data-j": j}, edges);
  }
  scan.px.forEach((p, i) => { if (p) svgEl("circle", {cx: p[0], cy: p[1], r: 3 * k, class: "node", "data-i": i}, nodes); });
  svgEl("polyline", {points: points(scan, ep.path), class: "ref", id: "ref"}, svg);
  const layers = runs.map((run, r) => {
    if (!run) return null;
    const color = COLORS[r % COLORS.length];
    svgEl("polyline", {points: points(scan, run.traj.map(s => s[0])), class: "whole", stroke: color}, svg);
    const done = svgEl("polyline", {points: "", class: "done", stroke: color, id: `done-${r}`}, svg);
    const agent = svgEl("g", {id: `agent-${r}`}, svg);
    svgEl("circle", {r: 7, fill: color, stroke: "#fff", "stroke-width": 2}, agent);
    svgEl("line", {x1: 0, y1: 0, x2: 0, y2: -16, stroke: color, "stroke-width": 3}, agent);
    return {done, agent};
  });
  const s = scan.px[ep.path[0]], g = scan.px[ep.path[ep.path.length - 1]];
  if (s) svgEl("circle", {cx: s[0], cy: s[1], r: 8 * k, class: "start"}, svg);
  const d = 10 * k;
  if (g) svgEl("polygon", {points: `${g[0]},${g[1] - d} ${g[0] + d},${g[1]} ${g[0]},${g[1] + d} ${g[0] - d},${g[1]}`, class: "goal", id: "goal"}, svg);
  return {svg, image, edges, nodes, layers, level: null, k};
}
function setLevel(map, scan, level) {
  if (map.level === level) return;
  map.level = level;
  const info = scan.levels[level];
  if (info.image) map.image.setAttribute("href", info.image); else map.image.removeAttribute("href");
  for (const c of map.nodes.children) c.classList.toggle("off", scan.level[Number(c.dataset.i)] !== level);
  for (const l of map.edges.children) l.classList.toggle("off", scan.level[Number(l.dataset.i)] !== level);
  document.getElementById("level").textContent = scan.levels.length > 1 ? `showing ${info.label} of ${scan.levels.length}` : info.label;
}
function activeChunk(ep, run, at) {
  if (!ep.sub.length || !run) return -1;
  const position = run.near[at] + 1;  // chunk_view spans are 1-based viewpoints of the reference path
  let active = -1;
  ep.chunks.forEach((c, i) => { if (c[0] <= position && position <= c[1]) active = i; });
  return active;
}
function sawPanel(scan, vp, heading) {
  const deg = ((heading * 180 / Math.PI) % 360 + 360) % 360;
  let html = `<div class="panel" id="saw"><h3>What the agent saw at ${esc(vp.slice(0, 12))}&hellip; (heading ${deg.toFixed(0)}&deg;)</h3>`;
  if (scan.panoramas) {
    const left = (((deg / 360) + 1 / 24) % 1) * 100;
    html += `<div class="pano"><img id="pano" alt="panorama of ${esc(vp)}" src="img/pano/${encodeURIComponent(scan.scan)}/${encodeURIComponent(vp)}.png"` +
      ` onerror="this.replaceWith(Object.assign(document.createElement('p'),{className:'error',textContent:'The panorama of this viewpoint could not be loaded.'}))">` +
      `<div class="marker" style="left:${left.toFixed(2)}%"></div></div><p class="muted">12 level views from heading 0&deg; (north) clockwise; the red line is where the agent faces.</p>`;
  }
  const objects = scan.objects[vp];
  if (objects) {
    const facing = Math.round(deg / 30) % 12;
    html += `<table class="objects" id="objects"><tr><th>heading</th><th>objects seen (REVERIE boxes)</th></tr>` +
      objects.map((names, k) => `<tr class="${k === facing ? "facing" : ""}"><td>${k * 30}&deg;</td><td>${esc(names.join(", ") || "-")}</td></tr>`).join("") + `</table>`;
  } else if (!scan.panoramas) {
    html += `<p class="muted">No object boxes for this viewpoint${Object.keys(scan.objects).length ? "" : " (give --objects DIR, a REVERIE BBox folder)"}.</p>`;
  }
  return html + "</div>";
}
function stepPanel(run, at) {
  let html = `<div class="panel" id="record"><h3>Recorded at this step</h3>`;
  const rec = run.steps ? run.steps[at] : null;
  if (!run.steps) return html + `<p class="muted">This submission records nothing per step (a record's optional "steps": [{scores, notes}, ...]).</p></div>`;
  if (!rec) return html + `<p class="muted">Nothing recorded at this step.</p></div>`;
  if (rec.scores) {
    const entries = Object.entries(rec.scores).sort((a, b) => b[1] - a[1]);
    const top = Math.max(...entries.map(e => Math.abs(e[1])), 1e-9);
    html += `<div id="scores">` + entries.map(([label, v]) => `<div class="bar"><span class="label" title="${esc(label)}">${esc(label)}</span>` +
      `<span class="fill" style="width:${(120 * Math.abs(v) / top).toFixed(1)}px"></span><span>${v.toFixed(3)}</span></div>`).join("") + `</div>`;
  }
  if (rec.notes) html += `<pre class="notes" id="notes">${esc(rec.notes)}</pre>`;
  const rest = Object.fromEntries(Object.entries(rec).filter(([k]) => k !== "scores" && k !== "notes"));
  if (Object.keys(rest).length) html += `<pre class="notes">${esc(JSON.stringify(rest, null, 1))}</pre>`;
  return html + "</div>";
}
function metricsTable(index, k) {
  const keys = ["sr", "ne", "spl", "ndtw", "tl", "steps"];
  return `<table id="ep-metrics"><tr><th class="id">run</th>${keys.map(m => `<th>${m}</th>`).join("")}</tr>` +
    index.runs.map((r, i) => `<tr><td class="id"><span class="runname" style="background:${COLORS[i % COLORS.length]}"></span>${esc(r.name)}</td>` +
      keys.map(m => `<td>${fmt(index.scores[i][m][k], m)}</td>`).join("") + `</tr>`).join("") + `</table>`;
}
async function showEpisode(index, id, params) {
  const k = index.episodes.id.indexOf(id);
  if (k < 0) throw new Error(`Episode ${id} is not among the ${index.episodes.id.length} episodes of this view (${index.episodes_path}).`);
  const scanId = index.episodes.scan[k];
  app.innerHTML = `<p class="loading">Loading scan ${esc(scanId)}&hellip;</p>`;
  const scan = await vlnkit.load(`scan:${scanId}`, `data/scans/${encodeURIComponent(scanId)}.js`);
  const ep = scan.episodes[id];
  const runs = ep.runs;
  const length = Math.max(...runs.map(r => (r ? r.traj.length : 1)));
  let focus = Math.min(Number(params.get("run") || 0), runs.length - 1);
  if (!runs[focus]) focus = runs.findIndex(r => r);
  let step = Math.max(0, Math.min(Number(params.get("step") || 0) || 0, length - 1));
  const from = params.get("from") || "", zoom = params.get("zoom") === "scan" ? "scan" : "";
  let floor = params.get("floor") || "";  // "": the floor of the chosen agent's viewpoint
  const subs = ep.sub.map((s, i) => `<span class="sub" data-k="${i}">${esc(s)}</span>`).join(" ");
  app.innerHTML = `<div class="episode"><a href="#/?${esc(from)}" id="back">&larr; all episodes</a>` +
    `<h2>Episode ${esc(id)} <span class="muted">scan ${esc(scanId)}</span></h2>${metricsTable(index, k)}` +
    `<div class="instruction" id="instruction"><p class="full">${esc(ep.instruction)}</p>${subs ? `<div id="subs">${subs}</div><div class="muted">highlighted: the sub-instruction whose ` +
      "span of the reference path holds the reference viewpoint nearest to the agent</div>" : ""}</div>` +
    `<div class="cols"><div class="mapbox"><svg id="map" xmlns="${SVG}"></svg><div class="muted"><a id="zoom" href="#/episode/${encodeURIComponent(id)}?${esc(query({run: focus, from, zoom: zoom ? "" : "scan"}))}">` +
    `${zoom ? "zoom to the episode" : "whole scan"}</a>; <span id="level"></span>; ` +
    (scan.levels.length > 1 ? `<select id="floor"><option value="">follow the agent</option>${scan.levels.map((l, i) =>
      `<option value="${i}"${String(i) === floor ? " selected" : ""}>${esc(l.label)}</option>`).join("")}</select>; ` : "") +
    `green: reference path, diamond: goal, white circle: start; dashed: each run's whole trajectory, solid: walked so far.</div></div>` +
    `<div class="side"><div class="controls"><div>${index.runs.map((r, i) => `<label><input type="radio" name="focus" value="${i}"${i === focus ? " checked" : ""}${runs[i] ? "" : " disabled"}>` +
      `<span class="runname" style="background:${COLORS[i % COLORS.length]}"></span>${esc(r.name)}</label>`).join(" ")}</div>` +
    `<input type="range" id="step" min="0" max="${length - 1}" value="${step}">` +
    `<button id="prev">&larr;</button> <button id="next">&rarr;</button> <span id="step-label"></span></div>` +
    `<div id="details"></div></div></div></div>`;
  const map = buildMap(scan, ep, runs, zoom);
  const slider = document.getElementById("step");
  function update() {
    runs.forEach((run, r) => {
      if (!run) return;
      const at = Math.min(step, run.traj.length - 1);
      map.layers[r].done.setAttribute("points", points(scan, run.traj.slice(0, at + 1).map(s => s[0])));
      const p = scan.px[run.traj[at][0]], deg = run.traj[at][1] * 180 / Math.PI;
      if (p) map.layers[r].agent.setAttribute("transform", `translate(${p[0]},${p[1]}) rotate(${deg}) scale(${map.k})`);
    });
    const run = runs[focus], at = Math.min(step, run.traj.length - 1), here = run.traj[at];
    setLevel(map, scan, floor === "" ? scan.level[here[0]] : Number(floor));
    const chunk = activeChunk(ep, run, at);
    for (const el of app.querySelectorAll(".sub")) el.classList.toggle("active", Number(el.dataset.k) === chunk);
    const stopped = at === run.traj.length - 1 ? " (stopped)" : "";
    document.getElementById("step-label").textContent = `step ${step} of ${length - 1}; ${index.runs[focus].name} at entry ${at}${stopped}`;
    document.getElementById("details").innerHTML = sawPanel(scan, scan.viewpoints[here[0]], here[1]) + stepPanel(run, at);
    slider.value = step;
    history.replaceState(null, "", `#/episode/${encodeURIComponent(id)}?${query({step, run: focus, zoom, floor, from})}`);
    document.body.dataset.ready = "episode";
    document.body.dataset.step = String(step);
  }
  slider.addEventListener("input", () => { step = Number(slider.value); update(); });
  document.getElementById("prev").addEventListener("click", () => { step = Math.max(0, step - 1); update(); });
  document.getElementById("next").addEventListener("click", () => { step = Math.min(length - 1, step + 1); update(); });
  const floors = document.getElementById("floor");
  if (floors) floors.addEventListener("change", () => { floor = floors.value; update(); });
  for (const radio of app.querySelectorAll("input[name=focus]")) radio.addEventListener("change", () => { focus = Number(radio.value); update(); });
  update();
}

// ------------------------------------------------------------------ routing
document.addEventListener("keydown", e => {
  const slider = document.getElementById("step");
  if (!slider || e.target === slider || e.target.tagName === "INPUT" && e.target.type !== "radio") return;
  if (e.key === "ArrowRight") document.getElementById("next").click();
  if (e.key === "ArrowLeft") document.getElementById("prev").click();
});
async function route() {
  document.body.dataset.ready = "";
  try {
    const index = await vlnkit.load("index", "data/index.js");
    document.getElementById("source").textContent = `${index.runs.length} submission(s) on ${index.episodes_path}`;
    const {path, params} = parseHash();
    if (path.startsWith("/episode/")) await showEpisode(index, decodeURIComponent(path.slice("/episode/".length)), params);
    else if (path === "/" || path === "") showTable(index, params);
    else throw new Error(`There is no page ${path} (pages: #/ for the table, #/episode/INSTR_ID for one episode).`);
  } catch (err) {
    showError((err && err.message) || String(err));
  }
}
window.addEventListener("hashchange", route);
route();
