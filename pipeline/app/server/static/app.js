// mastaim picking page: plain JavaScript, no third-party code, nothing fetched but this server's API.
// Map views are in site metres: world x = east (m), world y = -north (m), so north is up on the screen.
// Navcam views are in image pixels: world (x, y) = (u, v), (0, 0) the centre of the top-left pixel.

const $ = (sel) => document.querySelector(sel);
const fmt = (x, d = 3) => (x === null || x === undefined || Number.isNaN(x) ? "–" : Number(x).toFixed(d));
const esc = (s) => String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);

async function api(method, url, body) {
  const r = await fetch(url, {
    method, headers: body ? { "Content-Type": "application/json" } : {}, body: body ? JSON.stringify(body) : undefined,
  });
  const isJson = (r.headers.get("content-type") || "").includes("json");
  const data = isJson ? await r.json() : await r.text();
  if (!r.ok) throw new Error(`${r.status}: ${isJson ? data.detail : data}`);
  return data;
}

function loadImage(url) {
  return new Promise((ok, bad) => {
    const img = new Image();
    img.onload = () => ok(img);
    img.onerror = () => bad(new Error(`cannot load ${url}`));
    img.src = url;
  });
}

function say(text, error = false) {
  const m = $("#message");
  m.textContent = text;
  m.className = error ? "error" : "";
}

const COLOURS = { commanded: "#3ddc84", handed_over: "#39d0d8", refused: "#ff5c5c", saved: "#ffd24d", catalogued: "#9aa4ae" };
const PICK = "#ff4fd8";

// ------------------------------------------------------------------------------------------ the viewer
class Viewer {
  constructor(canvas) {
    this.c = canvas;
    this.g = canvas.getContext("2d");
    this.scene = null;
    this.saved = {};  // view transform per scene group
    this.k = 1; this.tx = 0; this.ty = 0;
    this.onClick = () => {};
    this.onMove = () => {};
    new ResizeObserver(() => this.resize()).observe(canvas);
    canvas.addEventListener("pointerdown", (e) => this.down(e));
    canvas.addEventListener("pointermove", (e) => this.move(e));
    canvas.addEventListener("pointerup", (e) => this.up(e));
    canvas.addEventListener("wheel", (e) => { e.preventDefault(); this.zoomAt(e.offsetX, e.offsetY, Math.exp(-e.deltaY * 0.0015)); },
      { passive: false });
  }
  resize() {
    const dpr = window.devicePixelRatio || 1;
    this.c.width = Math.max(1, Math.round(this.c.clientWidth * dpr));
    this.c.height = Math.max(1, Math.round(this.c.clientHeight * dpr));
    if (this.scene && !this.fitted) this.fit();
    this.draw();
  }
  show(scene) {
    if (this.scene) this.saved[this.scene.group] = { k: this.k, tx: this.tx, ty: this.ty };
    this.scene = scene;
    const s = this.saved[scene.group];
    if (s) Object.assign(this, s); else this.fit();
    this.draw();
  }
  fit() {
    const r = this.scene.fitRect || this.scene.rect, W = this.c.clientWidth, H = this.c.clientHeight;
    if (!W || !H) { this.fitted = false; return; }
    this.k = 0.96 * Math.min(W / r.w, H / r.h);
    this.tx = W / 2 - (r.x0 + r.w / 2) * this.k;
    this.ty = H / 2 - (r.y0 + r.h / 2) * this.k;
    this.fitted = true;
  }
  toScreen(x, y) { return [x * this.k + this.tx, y * this.k + this.ty]; }
  toWorld(sx, sy) { return [(sx - this.tx) / this.k, (sy - this.ty) / this.k]; }
  zoomAt(sx, sy, f) {
    const k = Math.min(Math.max(this.k * f, 1e-3), 1e4);
    f = k / this.k;
    this.tx = sx - (sx - this.tx) * f;
    this.ty = sy - (sy - this.ty) * f;
    this.k = k;
    this.draw();
  }
  down(e) { this.c.setPointerCapture(e.pointerId); this.drag = { x: e.offsetX, y: e.offsetY, tx: this.tx, ty: this.ty, moved: false }; }
  move(e) {
    if (this.scene) this.onMove(this.toWorld(e.offsetX, e.offsetY));
    const d = this.drag;
    if (!d) return;
    const dx = e.offsetX - d.x, dy = e.offsetY - d.y;
    if (Math.hypot(dx, dy) > 4) d.moved = true;
    if (d.moved) { this.tx = d.tx + dx; this.ty = d.ty + dy; this.draw(); }
  }
  up(e) {
    const d = this.drag;
    this.drag = null;
    if (d && !d.moved && this.scene) this.onClick(this.toWorld(e.offsetX, e.offsetY));
  }
  draw() {
    const g = this.g, dpr = window.devicePixelRatio || 1;
    g.setTransform(1, 0, 0, 1, 0, 0);
    g.fillStyle = "#0b0d0f";
    g.fillRect(0, 0, this.c.width, this.c.height);
    if (!this.scene) return;
    const r = this.scene.rect;
    g.setTransform(this.k * dpr, 0, 0, this.k * dpr, this.tx * dpr, this.ty * dpr);
    g.imageSmoothingEnabled = this.k * (r.w / this.scene.img.naturalWidth) < 2;
    g.drawImage(this.scene.img, r.x0, r.y0, r.w, r.h);
    g.setTransform(dpr, 0, 0, dpr, 0, 0);
    this.scene.overlay(g, this);
    if (this.scene.kind === "map") { this.scaleBar(g); this.northArrow(g); }
    if (!this.painted) { this.painted = true; window.mastaim.firstPaintMs = performance.now(); }
  }
  scaleBar(g) {
    const H = this.c.clientHeight;
    let L = 0.01;
    for (const m of [0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100]) if (m * this.k <= 160) L = m;
    const px = L * this.k, x = 14, y = H - 22;
    g.fillStyle = "rgba(0,0,0,.55)"; g.fillRect(x - 6, y - 18, px + 12, 30);
    g.strokeStyle = "#fff"; g.lineWidth = 2;
    g.beginPath(); g.moveTo(x, y - 5); g.lineTo(x, y); g.lineTo(x + px, y); g.lineTo(x + px, y - 5); g.stroke();
    g.fillStyle = "#fff"; g.font = "12px 'DejaVu Sans', sans-serif";
    g.fillText(L >= 1 ? `${L} m` : `${Math.round(L * 100)} cm`, x, y - 7);
  }
  northArrow(g) {
    const W = this.c.clientWidth, x = W - 34, y = 16;
    g.fillStyle = "rgba(0,0,0,.55)"; g.fillRect(x - 18, y - 6, 36, 56);
    g.fillStyle = "#fff"; g.beginPath(); g.moveTo(x, y); g.lineTo(x + 9, y + 26); g.lineTo(x, y + 20); g.lineTo(x - 9, y + 26); g.closePath(); g.fill();
    g.font = "bold 13px 'DejaVu Sans', sans-serif"; g.textAlign = "center"; g.fillText("N", x, y + 42); g.textAlign = "start";
  }
}

// ------------------------------------------------------------------------------------------ page state
const S = { ws: null, targets: [], selected: null, pick: null, scenes: {}, current: "dom", imgs: {} };
const viewer = new Viewer($("#view"));
window.mastaim = {
  ready: false, firstPaintMs: null, viewer,
  // page (CSS px) coordinates of a site point on the map view, for tests and scripts
  siteToPage(n, e) {
    const [sx, sy] = viewer.toScreen(e, -n);
    const b = viewer.c.getBoundingClientRect();
    return { x: b.left + sx, y: b.top + sy };
  },
  navcamToPage(u, v) {
    const [sx, sy] = viewer.toScreen(u, v);
    const b = viewer.c.getBoundingClientRect();
    return { x: b.left + sx, y: b.top + sy };
  },
};

function mapRect(grid) {
  const c = grid.cell_m;
  return { x0: grid.east0_m - c / 2, y0: -(grid.north0_m + (grid.n_north - 0.5) * c), w: grid.n_east * c, h: grid.n_north * c };
}

function dataRect(ws) {
  // the DEM cells with data and the rover, with a margin: what the first view shows
  const [[n0, e0], [n1, e1]] = ws.data_extent_ne_m, [rn, re] = ws.rover.position_ned_m;
  const lo = [Math.min(n0, rn), Math.min(e0, re)], hi = [Math.max(n1, rn), Math.max(e1, re)];
  const m = 0.04 * Math.max(hi[0] - lo[0], hi[1] - lo[1]) + 0.5;
  return { x0: lo[1] - m, y0: -(hi[0] + m), w: hi[1] - lo[1] + 2 * m, h: hi[0] - lo[0] + 2 * m };
}

function dot(g, x, y, colour, label, r = 6) {
  g.lineWidth = 2; g.strokeStyle = "#000"; g.beginPath(); g.arc(x, y, r + 1, 0, 2 * Math.PI); g.stroke();
  g.strokeStyle = colour; g.beginPath(); g.arc(x, y, r, 0, 2 * Math.PI); g.stroke();
  if (label) {
    g.font = "12px 'DejaVu Sans', sans-serif"; g.lineWidth = 3; g.strokeStyle = "rgba(0,0,0,.8)";
    g.strokeText(label, x + r + 4, y - r); g.fillStyle = colour; g.fillText(label, x + r + 4, y - r);
  }
}

function cross(g, x, y, colour, label) {
  g.lineWidth = 3; g.strokeStyle = "#000";
  for (const w of [3, 1.6]) {
    g.lineWidth = w; g.strokeStyle = w === 3 ? "#000" : colour;
    g.beginPath(); g.moveTo(x - 10, y); g.lineTo(x + 10, y); g.moveTo(x, y - 10); g.lineTo(x, y + 10); g.stroke();
  }
  if (label) { g.font = "bold 12px 'DejaVu Sans', sans-serif"; g.fillStyle = colour; g.fillText(label, x + 12, y + 14); }
}

function polygon(g, v, ne, colour, dashed) {
  if (!ne || ne.length < 3) return;
  g.lineWidth = 2; g.strokeStyle = colour; g.setLineDash(dashed ? [6, 4] : []);
  g.beginPath();
  ne.forEach(([n, e], i) => { const [x, y] = v.toScreen(e, -n); i ? g.lineTo(x, y) : g.moveTo(x, y); });
  g.closePath(); g.stroke(); g.setLineDash([]);
}

// the traverse: the path, each station's 3-sigma ellipse (true scale; dashed, magnified, where it would be under
// 6 px), the stations, the earlier stations' targets (diamonds), all in this station's DEM frame
function traverseOverlay(g, v) {
  const T = S.traverse;
  if (!T) return;
  g.setLineDash([]);
  if (T.path_ne_m.length > 1) {
    g.lineWidth = 2; g.strokeStyle = "rgba(255,171,0,.9)";
    g.beginPath();
    T.path_ne_m.forEach(([n, e], i) => { const [x, y] = v.toScreen(e, -n); if (i) g.lineTo(x, y); else g.moveTo(x, y); });
    g.stroke();
  }
  for (const el of T.ellipses) {
    const st = T.stations.find((s) => s.id === el.station);
    const [cx, cy] = v.toScreen(st.position_ne_m[1], -st.position_ne_m[0]);
    const a = st.ellipse_3sigma_m[0] * v.k, mag = a < 6 ? 6 / Math.max(a, 1e-9) : 1;
    g.lineWidth = 1.5; g.strokeStyle = "#ffab00"; g.setLineDash(mag > 1 ? [3, 3] : []);
    g.beginPath();
    el.ring_ne_m.forEach(([n, e], i) => {
      const [x, y] = v.toScreen(e, -n), px = cx + (x - cx) * mag, py = cy + (y - cy) * mag;
      if (i) g.lineTo(px, py); else g.moveTo(px, py);
    });
    g.closePath(); g.stroke(); g.setLineDash([]);
  }
  g.font = "11px 'DejaVu Sans', sans-serif";
  for (const st of T.stations) {
    const [x, y] = v.toScreen(st.position_ne_m[1], -st.position_ne_m[0]);
    g.fillStyle = st.current ? "#5fb3ff" : "#ffab00"; g.fillRect(x - 3, y - 3, 6, 6);
    const a = st.ellipse_3sigma_m[0];
    g.fillText(`${st.id} (3σ ${a >= 1 ? `${fmt(a, 2)} m` : a >= 0.01 ? `${fmt(a * 100, 0)} cm` : `${fmt(a * 1000, a < 0.001 ? 2 : 0)} mm`})`, x + 8, y - 8);
  }
  for (const t of T.targets) {
    if (!t.site_ne_m) continue;
    const [x, y] = v.toScreen(t.site_ne_m[1], -t.site_ne_m[0]);
    const c = COLOURS[t.status.replace(" ", "_")];
    g.lineWidth = 2; g.strokeStyle = t.id === S.handover ? PICK : c;
    g.beginPath(); g.moveTo(x, y - 7); g.lineTo(x + 7, y); g.lineTo(x, y + 7); g.lineTo(x - 7, y); g.closePath(); g.stroke();
    g.fillStyle = c; g.fillText(`${t.id} @${t.station}`, x + 9, y + 4);
  }
}

function mapOverlay(g, v) {
  const ws = S.ws;
  traverseOverlay(g, v);
  const [rx, ry] = v.toScreen(ws.rover.position_ned_m[1], -ws.rover.position_ned_m[0]);
  const h = (ws.rover.heading_deg * Math.PI) / 180, fx = Math.sin(h), fy = -Math.cos(h);
  g.fillStyle = "rgba(95,179,255,.85)"; g.strokeStyle = "#000"; g.lineWidth = 1;
  g.beginPath(); g.moveTo(rx + 16 * fx, ry + 16 * fy); g.lineTo(rx - 9 * fx - 8 * fy, ry - 9 * fy + 8 * fx);
  g.lineTo(rx - 9 * fx + 8 * fy, ry - 9 * fy - 8 * fx); g.closePath(); g.fill(); g.stroke();
  g.font = "11px 'DejaVu Sans', sans-serif"; g.fillStyle = "#5fb3ff"; g.fillText(`rover ${ws.station}`, rx + 12, ry + 18);
  const sel = S.targets.find((t) => t.id === S.selected);
  if (sel) polygon(g, v, sel.footprint_ne_m, "#3ddc84", false);
  for (const t of S.targets) {
    if (!t.site_ned_m) continue;
    const [x, y] = v.toScreen(t.site_ned_m[1], -t.site_ned_m[0]);
    dot(g, x, y, COLOURS[t.status], t.id, t.id === S.selected ? 8 : 6);
  }
  const p = S.pick;
  if (p && p.outcome && p.outcome.picked) {
    if (p.aim) polygon(g, v, p.aim.footprint_ne_m, PICK, true);
    const [n, e] = p.outcome.picked.site_ned_m;
    const [x, y] = v.toScreen(e, -n);
    cross(g, x, y, PICK, p.outcome.target_id);
  }
}

function navcamOverlay(pair) {
  return (g, v) => {
    for (const t of S.targets) {
      const uv = t.navcam_px && t.navcam_px[pair];
      if (!uv) continue;
      const [x, y] = v.toScreen(uv[0], uv[1]);
      dot(g, x, y, COLOURS[t.status], t.id, 6);
    }
    const p = S.pick;
    const uv = p && p.outcome && p.outcome.navcam_px && p.outcome.navcam_px[pair];
    if (uv) { const [x, y] = v.toScreen(uv[0], uv[1]); cross(g, x, y, PICK, p.outcome.target_id); }
    const nv = S.ws.navcam.find((n) => n.pair === pair);
    g.font = "12px 'DejaVu Sans', sans-serif"; g.fillStyle = "rgba(0,0,0,.6)"; g.fillRect(50, 8, 290, 20);
    g.fillStyle = "#fff"; g.fillText(`navcam left ${pair}  mast yaw ${fmt(nv.yaw_deg, 1)}°  pitch ${fmt(nv.pitch_deg, 1)}°${nv.estimated.length ? " (estimated)" : ""}`, 56, 22);
  };
}

async function showScene(key) {
  S.current = key;
  document.querySelectorAll("#tabs button").forEach((b) => b.classList.toggle("on", b.dataset.key === key));
  document.querySelectorAll("#strip figure").forEach((f) => f.classList.toggle("on", `navcam:${f.dataset.pair}` === key));
  if (!S.scenes[key]) {
    const ws = S.ws;
    if (key === "dom" || key === "hillshade") {
      const img = await loadImage(key === "dom" ? ws.dom_url : ws.hillshade_url);
      S.scenes[key] = { key, group: "map", kind: "map", img, rect: mapRect(ws.grid), fitRect: dataRect(ws), overlay: mapOverlay };
    } else {
      const pair = key.split(":")[1];
      const nv = ws.navcam.find((n) => n.pair === pair);
      say(`loading navcam ${pair} …`);
      const img = await loadImage(nv.url);
      say("");
      S.scenes[key] = { key, group: key, kind: "navcam", pair, img, overlay: navcamOverlay(pair),
        rect: { x0: -0.5, y0: -0.5, w: nv.width_px, h: nv.height_px } };
    }
  }
  if (S.current === key) viewer.show(S.scenes[key]);
}

// ------------------------------------------------------------------------------------------ picking
function range() { return [parseFloat($("#range-lo").value), parseFloat($("#range-hi").value)]; }

function targetBody(how) {
  return { id: $("#pick-id").value.trim() || "pick", ...how, range_m: range() };
}

viewer.onMove = ([x, y]) => {
  const sc = viewer.scene;
  if (sc.kind === "map") {
    const g = S.ws.grid, n = -y, e = x;
    const row = g.n_north - 1 - (n - g.north0_m) / g.cell_m, col = (e - g.east0_m) / g.cell_m;
    $("#readout").textContent = `N ${fmt(n, 2)} m  E ${fmt(e, 2)} m   DOM row ${fmt(row, 0)} col ${fmt(col, 0)}`;
  } else {
    $("#readout").textContent = `navcam ${sc.pair}  u ${fmt(x, 1)}  v ${fmt(y, 1)} px`;
  }
};

viewer.onClick = async ([x, y]) => {
  const sc = viewer.scene;
  let how;
  if (sc.kind === "map") {
    const g = S.ws.grid, n = -y, e = x;
    const row = g.n_north - 1 - (n - g.north0_m) / g.cell_m, col = (e - g.east0_m) / g.cell_m;
    if (row < -0.5 || col < -0.5 || row > g.n_north - 0.5 || col > g.n_east - 0.5) { say("outside the DOM", true); return; }
    how = { dom_px: [row, col] };
  } else {
    const r = sc.rect;
    if (x < r.x0 || y < r.y0 || x > r.x0 + r.w || y > r.y0 + r.h) { say("outside the image", true); return; }
    how = { navcam: { pair: sc.pair, u: x, v: y } };
  }
  await doPick(how);
};

async function doPick(how) {
  const body = targetBody(how);
  const q = $("#force").checked ? "?force=true" : "";
  $("#pick-out").innerHTML = "<dt>picking…</dt><dd></dd>";
  $("#aim-panel").hidden = true;
  try {
    const outcome = await api("POST", `/api/pick${q}`, body);
    S.pick = { how, body, outcome, aim: null };
    renderPick();
    say("");
  } catch (err) {
    S.pick = null;
    $("#pick-out").innerHTML = "";
    say(err.message, true);
  }
  $("#aim").disabled = $("#save").disabled = !(S.pick && S.pick.outcome.picked);
  viewer.draw();
}

function row(label, value, cls = "", testid = "") {
  return `<dt>${esc(label)}</dt><dd class="${cls}"${testid ? ` data-testid="${testid}"` : ""}>${value}</dd>`;
}

function renderPick() {
  const o = S.pick.outcome, p = o.picked, how = S.pick.how;
  let h = "";
  const src = how.dom_px ? `DOM row ${fmt(how.dom_px[0], 1)}, col ${fmt(how.dom_px[1], 1)}`
    : `navcam ${how.navcam.pair} u ${fmt(how.navcam.u, 1)}, v ${fmt(how.navcam.v, 1)}`;
  h += row("picked on", esc(src));
  if (p) {
    const [n, e, d] = p.site_ned_m;
    h += row("site N E D", `${fmt(n)} ${fmt(e)} ${fmt(d)} m`, "", "site");
    h += row("height", `${fmt(o.height_m)} m  σ ${fmt(p.sigma_m)} m`, "", "height");
    if (p.detail && p.detail.snapped_m) h += row("note", `no DEM data at the spot: nearest node ${fmt(p.detail.snapped_m, 3)} m away`);
  }
  if (o.range_m !== null) {
    h += row("range", `<span data-testid="range">${fmt(o.range_m)}</span> m (allowed ${fmt(o.allowed_range_m[0], 1)}–${fmt(o.allowed_range_m[1], 1)} m)`);
  }
  if (o.flow) h += row("flow", o.flow === "same_station" ? "same-station" : "cross-station", o.flow, "flow");
  if (o.advice) h += row("drive advice", esc(o.advice.text), "", "advice");
  if (o.visibility) h += row("visibility", esc(o.visibility.clear ? `clear: ${o.visibility.note}` : `occluded: ${o.visibility.note}`),
    o.visibility.clear ? "" : "bad", "visibility");
  if (o.refusal) {
    const why = o.refusal.check === "visibility" ? "occluded from the MSCam (see visibility)"
      : o.refusal.check === "science_range" ? "out of the allowed range from here: cross-station flow (see the advice)"
      : `[${o.refusal.check}] ${o.refusal.reason}`;
    h += row("no command", esc(why), "bad", "refusal");
  }
  const views = Object.keys(o.navcam_px || {});
  if (views.length) h += row("in navcams", views.map((k) => `${k} (${fmt(o.navcam_px[k][0], 0)}, ${fmt(o.navcam_px[k][1], 0)})`).join(", "));
  $("#pick-out").innerHTML = h;
}

$("#aim").onclick = async () => {
  if (!S.pick) return;
  const q = $("#force").checked ? "?force=true" : "";
  $("#aim").disabled = true;
  say("aiming …");
  try {
    S.pick.body = targetBody(S.pick.how);  // the name and range as they are now
    const a = await api("POST", `/api/aim${q}`, S.pick.body);
    S.pick.outcome.target_id = S.pick.body.id;
    S.pick.aim = a;
    renderAim(a);
    say("");
  } catch (err) { say(err.message, true); }
  $("#aim").disabled = false;
  viewer.draw();
};

function renderAim(a) {
  $("#aim-panel").hidden = false;
  const c = a.command;
  if (!c) {
    $("#aim-out").innerHTML = row("no command", esc(a.refusal ? `[${a.refusal.check}] ${a.refusal.reason}` : "refused"), "bad", "refusal");
    $("#preview").removeAttribute("src");
    return;
  }
  const e = c.aiming_error;
  let h = "";
  h += row("mast", `yaw ${fmt(c.mast.yaw_deg, 4)}°  pitch ${fmt(c.mast.pitch_deg, 4)}°`, "", "command");
  h += row("windows", `${c.mscam.roi_windows.join(", ")} (${c.mscam.block.rows}×${c.mscam.block.cols})`, "", "windows");
  h += row("aim px", `${fmt(c.mscam.aim_px[0], 1)}, ${fmt(c.mscam.aim_px[1], 1)}`);
  h += row("3σ", `${fmt(e.three_sigma_deg, 3)}° (${fmt(e.three_sigma_px[0], 0)}, ${fmt(e.three_sigma_px[1], 0)} px)`, "", "three-sigma");
  h += row("margin", `${fmt(e.margin_px[0], 0)}, ${fmt(e.margin_px[1], 0)} px (${fmt(e.margin_deg, 3)}°)${e.flagged ? " FLAGGED" : ""}`,
    e.flagged ? "bad" : "", "margin");
  h += row("range", `${fmt(c.range_m)} m, ${c.flow.replace("_", "-")}`);
  h += row("solver", `${esc(c.solver.method)}, ${c.solver.iterations} it, ${c.solver.residual_px.toExponential(1)} px`);
  $("#aim-out").innerHTML = h;
  $("#preview").src = `data:image/png;base64,${a.preview_png_base64}`;
}

$("#save").onclick = async () => {
  if (!S.pick) return;
  const q = new URLSearchParams();
  if ($("#force").checked) q.set("force", "true");
  const body = targetBody(S.pick.how);
  const exists = S.ws.day_targets.includes(body.id);
  if (exists && !confirm(`The day already has a target ${body.id}: replace it with this pick?`)) return;
  if (exists) q.set("replace", "true");
  try {
    const r = await api("POST", `/api/targets?${q}`, body);
    S.pick.outcome.target_id = r.picked.id;
    say(`saved ${r.picked.id} to the catalogue and the day's targets (${r.day_targets.length}): build the sheet to command it`);
    await refresh();
    const m = body.id.match(/^(.*?)(\d+)$/);
    if (m) $("#pick-id").value = `${m[1]}${Number(m[2]) + 1}`;
  } catch (err) { say(err.message, true); }
};

$("#build").onclick = async () => {
  $("#build").disabled = true;
  say("building the sheet: running the day with the day's targets …");
  try {
    const r = await api("POST", "/api/sheet");
    const ran = Object.entries(r.stages).filter(([, s]) => s === "ran").map(([k]) => k);
    say(`sheet built in ${fmt(r.seconds, 1)} s: ${r.commands.length} command(s), ${r.refused.length} refused; ran ${ran.join(", ") || "nothing (all fresh)"}`);
    await refresh();
  } catch (err) { say(err.message, true); }
  $("#build").disabled = false;
};

// ------------------------------------------------------------------------------------------ targets
function renderTargets() {
  const ul = $("#targets");
  ul.innerHTML = "";
  for (const t of S.targets) {
    const li = document.createElement("li");
    li.dataset.id = t.id;
    li.dataset.status = t.status;
    li.className = t.id === S.selected ? "sel" : "";
    const what = t.command ? `yaw ${fmt(t.command.yaw_deg, 2)}° pitch ${fmt(t.command.pitch_deg, 2)}°`
      : t.refusal ? `refused: ${t.refusal.check}` : t.status;
    li.innerHTML = `<span><i class="s-${t.status}"></i>${esc(t.id)}${t.in_day_targets ? "" : " <small>(not in the day)</small>"}</span>`
      + `<span class="st">${esc(t.status.replace("_", " "))}${t.handed_over_from ? ` from ${esc(t.handed_over_from)}` : ""} · ${esc(what)}</span>`;
    li.onclick = () => { S.selected = S.selected === t.id ? null : t.id; renderTargets(); viewer.draw(); };
    ul.appendChild(li);
  }
  const t = S.targets.find((x) => x.id === S.selected);
  const box = $("#selected");
  if (!t) { box.innerHTML = ""; return; }
  let h = row("target", esc(t.id)) + row("status", esc(t.status.replace("_", " ") + (t.handed_over_from ? ` from station ${t.handed_over_from}` : "")));
  if (t.site_ned_m) h += row("site N E D", `${fmt(t.site_ned_m[0])} ${fmt(t.site_ned_m[1])} ${fmt(t.site_ned_m[2])} m`);
  if (t.range_m !== null) h += row("range", `${fmt(t.range_m)} m (allowed ${fmt(t.allowed_range_m[0], 1)}–${fmt(t.allowed_range_m[1], 1)})`);
  if (t.command) {
    const c = t.command;
    h += row("mast", `yaw ${fmt(c.yaw_deg, 4)}°  pitch ${fmt(c.pitch_deg, 4)}°`);
    h += row("windows", c.roi_windows.join(", "));
    h += row("3σ / margin", `${fmt(c.three_sigma_deg, 3)}° / ${fmt(c.margin_px[0], 0)}, ${fmt(c.margin_px[1], 0)} px${c.flagged ? " FLAGGED" : ""}`);
    h += row("footprint", t.footprint_ne_m ? "ROI block drawn on the DOM (green)" : "the block's edge rays miss the DEM");
  }
  if (t.refusal) {
    h += row("refused", esc(`[${t.refusal.check}] ${t.refusal.reason}`), "bad", "selected-refusal");
    if (t.refusal.advice) h += row("advice", esc(t.refusal.advice));
  }
  if (t.note) h += row("note", esc(t.note));
  if (t.history.length) h += row("catalogue", `${t.history.length} observation(s): ${t.history.map((o) => `${esc(o.station)} by ${esc(o.picked_by)}`).join(", ")}`);
  box.innerHTML = `<dl>${h}</dl>` + (t.in_day_targets && !t.handed_over_from ? `<button id="drop">Drop from the day's targets</button>` : "");
  const drop = $("#drop");
  if (drop) drop.onclick = async () => {
    try { await api("DELETE", `/api/targets/${encodeURIComponent(t.id)}`); say(`dropped ${t.id} from the day's targets`); await refresh(); }
    catch (err) { say(err.message, true); }
  };
}

// ------------------------------------------------------------------------------------------ the traverse
function renderTraverse() {
  const T = S.traverse;
  $("#traverse-panel").hidden = !T;
  if (!T) return;
  $("#traverse-meta").textContent = `${T.stations.length} stations · ${T.folder}`;
  $("#traverse-meta").title = `path and ellipses: ${T.path_source} (frame ${T.frame})`;
  const box = $("#stations");
  box.innerHTML = "";
  for (const st of T.stations) {
    const b = document.createElement("button");
    b.textContent = st.id; b.dataset.station = st.id; b.className = st.current ? "on" : "";
    b.title = `${st.workspace}\npose: ${st.source}; 3σ ${fmt(st.ellipse_3sigma_m[0], 4)} m, heading σ ${fmt(st.sigma_heading_deg, 4)}°`;
    b.onclick = () => switchStation(st.id);
    box.appendChild(b);
  }
  const ul = $("#earlier");
  ul.innerHTML = "";
  if (!T.targets.length) ul.innerHTML = `<li class="st">no earlier station's targets (${esc(T.current)} is the first, or their sheets are not built)</li>`;
  for (const t of T.targets) {
    const li = document.createElement("li");
    li.dataset.id = t.id; li.dataset.station = t.station; li.dataset.status = t.status;
    li.innerHTML = `<span><i class="s-${t.status.replace(" ", "_")}"></i>${esc(t.id)} <small>at ${esc(t.station)}</small></span>`
      + `<span class="st" title="${esc(t.reason || "")}">${esc(t.status)}${t.check ? `: ${esc(t.check)}` : ""}</span>`;
    const b = document.createElement("button");
    b.textContent = "Hand over"; b.dataset.testid = "handover";
    b.title = `hand ${t.id} over from ${t.station} to ${T.current}` + (t.can_hand_over ? "" : ` (not refused there for its range: the hand-off will say why not)`);
    if (!t.can_hand_over) b.className = "dim";
    b.onclick = () => handOver(t.id, b);
    li.appendChild(b);
    ul.appendChild(li);
  }
}

async function switchStation(id) {
  if (S.traverse && id === S.traverse.current) return;
  say(`opening station ${id} …`);
  try {
    await api("POST", "/api/traverse/station", { station: id });
    location.reload();
  } catch (err) { say(err.message, true); }
}

async function handOver(id, button) {
  const out = $("#handover-out");
  button.disabled = true;
  S.handover = id;
  out.innerHTML = `<dl>${row("hand-off", `${esc(id)} to ${esc(S.traverse.current)} …`)}</dl>`;
  viewer.draw();
  try {
    const h = await api("POST", "/api/traverse/handover", { target_id: id });
    let r = row("target", `${esc(h.target_id)}: ${esc(h.from_station)} → ${esc(h.to_station)}`);
    r += row("chain", esc(h.chain), "", "handover-chain");
    r += row("pose σ", `${fmt(h.sigma_position_m * 1000, 1)} mm, ${fmt(h.sigma_heading_deg, 4)}°`);
    if (h.command) {
      const c = h.command, e = c.aiming_error;
      r += row("mast", `yaw ${fmt(c.mast.yaw_deg, 4)}°  pitch ${fmt(c.mast.pitch_deg, 4)}°`, "", "handover-command");
      r += row("windows", `${c.mscam.roi_windows.join(", ")} (${c.mscam.block.rows}×${c.mscam.block.cols})`);
      r += row("3σ", `${fmt(e.three_sigma_deg, 3)}° (${fmt(e.three_sigma_px[0], 0)}, ${fmt(e.three_sigma_px[1], 0)} px), margin ${fmt(e.margin_px[0], 0)}, ${fmt(e.margin_px[1], 0)} px`);
      r += row("position", esc(h.position.reidentification || h.position.position_from || "catalogue"));
    } else {
      r += row("refused", esc(`[${h.refusal.check}] ${h.refusal.reason}`), "bad", "handover-refusal");
    }
    r += row("command line", `<code>${esc(h.cli)}</code>`, "", "handover-cli");
    out.innerHTML = `<dl>${r}</dl>`;
    say("");
  } catch (err) {
    out.innerHTML = `<dl>${row("not handed over", esc(err.message), "bad", "handover-refusal")}</dl>`;
  }
  button.disabled = false;
}

async function refresh() {
  const [ws, targets] = await Promise.all([api("GET", "/api/workspace"), api("GET", "/api/targets")]);
  S.ws = ws;
  S.targets = targets;
  S.traverse = ws.traverse ? await api("GET", "/api/traverse") : null;
  window.mastaim.traverse = S.traverse;
  renderTraverse();
  $("#ws-title").textContent = `station ${ws.station} (sol ${ws.sol}) · ${ws.rover.name} · ${ws.workspace}`
    + (ws.previous_station ? ` · after station ${ws.previous_station}` : "");
  $("#estimated").textContent = ws.estimated ? "angles estimated" : "";
  $("#estimated").title = ws.estimated || "";
  $("#sheet-state").textContent = !ws.sheet ? "no sheet yet" : ws.sheet_stale ? "sheet older than the saved picks" : "sheet up to date";
  $("#dl-json").style.visibility = $("#dl-txt").style.visibility = ws.sheet ? "visible" : "hidden";
  if (ws.locked_by) say(`the workspace is locked by pid ${ws.locked_by.pid}: saving and building wait for it`, true);
  renderTargets();
  viewer.draw();
}

function buildTabs() {
  const tabs = $("#tabs");
  tabs.innerHTML = "";
  const add = (key, label) => {
    const b = document.createElement("button");
    b.textContent = label; b.dataset.key = key; b.onclick = () => showScene(key);
    tabs.appendChild(b);
  };
  add("dom", "DOM");
  add("hillshade", "Hillshade");
  for (const n of S.ws.navcam) add(`navcam:${n.pair}`, `navcam ${n.pair}`);
  const strip = $("#strip");
  strip.innerHTML = "";
  for (const n of S.ws.navcam) {
    const f = document.createElement("figure");
    f.dataset.pair = n.pair;
    f.innerHTML = `<img loading="lazy" src="${n.thumb_url}" alt="navcam ${n.pair}"><figcaption>${n.pair} · yaw ${fmt(n.yaw_deg, 0)}°${n.estimated.length ? " (est.)" : ""}</figcaption>`;
    if (n.estimated.length) f.dataset.estimated = n.estimated.join(" ");
    f.onclick = () => showScene(`navcam:${n.pair}`);
    strip.appendChild(f);
  }
}

$("#zoom-in").onclick = () => viewer.zoomAt(viewer.c.clientWidth / 2, viewer.c.clientHeight / 2, 1.5);
$("#zoom-out").onclick = () => viewer.zoomAt(viewer.c.clientWidth / 2, viewer.c.clientHeight / 2, 1 / 1.5);
$("#zoom-fit").onclick = () => { viewer.fit(); viewer.draw(); };

async function main() {
  try {
    S.ws = await api("GET", "/api/workspace");
    $("#range-lo").value = S.ws.default_range_m[0];
    $("#range-hi").value = S.ws.default_range_m[1];
    buildTabs();
    await Promise.all([showScene("dom"), refresh()]);
    window.mastaim.ready = true;
  } catch (err) { say(err.message, true); }
}
main();
