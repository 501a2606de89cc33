// chaintension's page: the face view, trends, alarms and history playback over one
// WebSocket feed (see chaintension/web/app.py for the messages). No framework; uPlot draws.
"use strict";

const state = {
  layout: null, ws: null, token: null, user: null, playback: false,
  frames: 0, stamps: [], watch: [], faults: {},
  trend: { t: [], links: {}, torque: [[], []], speed: [[], []], pre: [], res: [[], []] },
  face: {}, trends: {}, frame: null, firstSeen: {}, alarmKey: null,
};
const TREND_SECONDS = 300;          // trends keep the last five minutes
const COLOURS = ["#1565c0", "#c62828", "#2e7d32", "#6a1b9a", "#ef6c00", "#00838f",
                 "#5d4037", "#ad1457", "#9e9d24", "#283593", "#00695c", "#4e342e"];
const $ = (id) => document.getElementById(id);

function width() { return Math.max(600, document.querySelector("main").clientWidth - 40); }

// ------------------------------------------------------------------ face view
function faceOpts(strand) {
  const bf = state.layout.breaking_force_kN;
  return {
    width: width(), height: 260,
    scales: { x: { time: false }, y: { auto: true } },
    axes: [
      { label: "distance from the head, m" },
      { label: "tension, kN", size: 60 },
      { side: 1, label: "% of breaking force", size: 60, scale: "y",
        values: (u, vals) => vals.map((v) => (100 * v / bf).toFixed(1)),
        grid: { show: false } },
    ],
    series: [
      {},
      { label: "tension", stroke: "#1565c0", width: 2, points: { show: false } },
      { label: "+2σ", stroke: "rgba(21,101,192,0.25)", width: 1, points: { show: false } },
      { label: "−2σ", stroke: "rgba(21,101,192,0.25)", width: 1, points: { show: false } },
      { label: "warning", stroke: "#ef6c00", dash: [6, 4], width: 1, points: { show: false } },
      { label: "alarm", stroke: "#c62828", dash: [6, 4], width: 1, points: { show: false } },
      { label: "maximum", stroke: "#000", paths: () => null,
        points: { show: true, size: 10, fill: "#ffca28", stroke: "#000" } },
      { label: "sensors", stroke: "#2e7d32", paths: () => null,
        points: { show: true, size: 9, fill: "#2e7d32", stroke: "#1b5e20" } },
      { label: "faulty sensors", stroke: "#9e9e9e", paths: () => null,
        points: { show: true, size: 9, fill: "#bdbdbd", stroke: "#757575" } },
    ],
    bands: [{ series: [2, 3], fill: "rgba(21,101,192,0.15)" }],
    cursor: { points: { show: false } },
    hooks: { ready: [(u) => u.over.addEventListener("click", () => clickFace(u, strand))] },
  };
}

function faceData(strand, f) {
  const s = f[strand];
  const n = s.face_m.length;
  const lv = state.layout.levels || {};
  const bf = state.layout.breaking_force_kN;
  const top = Math.max(...s.upper.filter((v) => v !== null));
  // a level far above the chain's tension would flatten the view: it is named instead
  const level = (k) => new Array(n).fill(lv[k] && lv[k] * bf <= 1.3 * top ? lv[k] * bf : null);
  const off = ["warning", "alarm"].filter((k) => lv[k] && lv[k] * bf > 1.3 * top)
    .map((k) => k + " " + (lv[k] * bf).toFixed(0) + " kN");
  const note = $("levels-" + strand);
  if (note) note.textContent = off.length ? "(above the scale: " + off.join(", ") + ")" : "";
  const mark = new Array(n).fill(null);
  if (f.max && f.max.strand === strand) {
    let j = s.point.indexOf(f.max.point);
    if (j < 0) j = nearest(s.face_m, f.max.face_m);
    mark[j] = f.max.kN;
  }
  const ok = new Array(n).fill(null), bad = new Array(n).fill(null);
  for (const x of state.layout.sensors) {
    if (x.strand !== strand) continue;
    const j = s.point.indexOf(x.point);
    if (j < 0) continue;
    (f.sensors && f.sensors[x.name] ? bad : ok)[j] = s.tension[j];
  }
  return [s.face_m, s.tension, s.upper, s.lower, level("warning"), level("alarm"), mark, ok, bad];
}

function nearest(xs, x) {
  let best = 0;
  for (let i = 1; i < xs.length; i++) if (Math.abs(xs[i] - x) < Math.abs(xs[best] - x)) best = i;
  return best;
}

function clickFace(u, strand) {
  const i = u.cursor.idx;
  if (i == null || !state.frame) return;
  const p = state.frame[strand].point[i];
  if (!state.watch.includes(p)) {
    state.watch.push(p);
    if (state.watch.length > 12) state.watch.shift();
    sendWatch();
    rebuildLinkTrend();
  }
}

function sendWatch() {
  if (state.ws && state.ws.readyState === 1 && !state.playback)
    state.ws.send(JSON.stringify({ type: "watch", points: state.watch }));
  $("watched").textContent = state.watch.length ? "(contact points " + state.watch.join(", ") + ")" : "(none: click the face view)";
}

// ------------------------------------------------------------------ trends
function trendOpts(labels, ylabel) {
  return {
    width: width(), height: 200, scales: { x: { time: false } },
    axes: [{ label: "time, s" }, { label: ylabel, size: 60 }],
    series: [{}].concat(labels.map((l, i) => ({ label: l, stroke: COLOURS[i % COLOURS.length], width: 1.5 }))),
  };
}

function rebuildLinkTrend() {
  if (state.trends.links) state.trends.links.destroy();
  const labels = state.watch.map((p) => "point " + p);
  state.trends.links = new uPlot(trendOpts(labels, "kN"), [state.trend.t].concat(
    state.watch.map((p) => state.trend.links[p] || new Array(state.trend.t.length).fill(null))),
    $("trend-links"));
}

function emptyTrend() {
  return { t: [], links: {}, torque: [[], []], speed: [[], []], pre: [], res: [[], []] };
}

function pushTrend(f) {
  if (state.trend.t.length && f.time < state.trend.t[state.trend.t.length - 1]) {
    state.trend = emptyTrend();  // time went back (a replay restarted): start the trends anew
    for (const k of ["torque", "speed", "pre"]) { if (state.trends[k]) state.trends[k].destroy(); state.trends[k] = null; }
  }
  const tr = state.trend;
  tr.t.push(f.time);
  for (const p of state.watch) {
    if (!tr.links[p]) tr.links[p] = new Array(tr.t.length - 1).fill(null);
    tr.links[p].push(f.watch && f.watch[p] ? f.watch[p][0] : null);
  }
  const two = (a, v, k) => { a[0].push(v ? v[0] / k : null); a[1].push(v ? v[1] / k : null); };
  two(tr.torque, f.torque, 1e3);
  two(tr.speed, f.speed, 1);
  tr.pre.push(f.pretension_kN ?? null);
  two(tr.res, f.resistance, 1);
  while (tr.t.length && tr.t[tr.t.length - 1] - tr.t[0] > TREND_SECONDS) {
    tr.t.shift();
    for (const k in tr.links) tr.links[k].shift();
    for (const a of [tr.torque, tr.speed, tr.res]) { a[0].shift(); a[1].shift(); }
    tr.pre.shift();
  }
}

function drawTrends() {
  const tr = state.trend;
  if (!state.trends.torque || !state.trends.links) {
    state.trends.torque = new uPlot(trendOpts(["head", "tail"], "kN m"), [tr.t, ...tr.torque], $("trend-torque"));
    state.trends.speed = new uPlot(trendOpts(["head", "tail"], "rad/s"), [tr.t, ...tr.speed], $("trend-speed"));
    state.trends.pre = new uPlot(trendOpts(["pretension, kN", "return resistance", "carrying resistance"], "kN / relative"),
                                 [tr.t, tr.pre, ...tr.res], $("trend-pretension"));
    rebuildLinkTrend();
    return;
  }
  state.trends.torque.setData([tr.t, ...tr.torque]);
  state.trends.speed.setData([tr.t, ...tr.speed]);
  state.trends.pre.setData([tr.t, tr.pre, ...tr.res]);
  if (state.trends.links.series.length - 1 !== state.watch.length) rebuildLinkTrend();
  else state.trends.links.setData([tr.t].concat(state.watch.map((p) => tr.links[p])));
}

// ------------------------------------------------------------------ alarms
const STATE_CLASS = { "active unacknowledged": "active-unack", "active acknowledged": "active-ack",
                      "returned unacknowledged": "rtn-unack", "shelved": "shelved" };

function fmt(v, d) { return v == null || Number.isNaN(v) ? "" : Number(v).toFixed(d); }

function drawAlarms(list, force) {
  const key = JSON.stringify(list || []) + "|" + (state.token ? "in" : "out");
  if (!force && key === state.alarmKey) return;  // redraw only on a change: buttons stay put
  state.alarmKey = key;
  const body = document.querySelector("#alarms tbody");
  body.textContent = "";
  const shown = (list || []).filter((a) => a.state !== "normal");
  $("no-alarms").style.display = shown.length ? "none" : "block";
  $("alarm-count").textContent = shown.length ? "(" + shown.length + ")" : "";
  for (const a of shown) {
    if (!(a.id in state.firstSeen)) state.firstSeen[a.id] = Date.now();  // when it first showed
    const tr = document.createElement("tr");
    tr.className = STATE_CLASS[a.state] || "";
    tr.dataset.id = a.id;
    const cells = [a.name || a.id, a.state, fmt(a.time, 2),
                   a.position_m == null ? "" : fmt(a.position_m, 1) + " m" + (a.strand ? " " + a.strand : ""),
                   fmt(a.value, 1) + (a.unit ? " " + a.unit : ""), fmt(a.limit, 1) + (a.unit ? " " + a.unit : "")];
    for (const c of cells) { const td = document.createElement("td"); td.textContent = c; tr.appendChild(td); }
    const td = document.createElement("td");
    for (const [label, action] of [["Acknowledge", "ack"], ["Shelve 1 h", "shelve"]]) {
      const b = document.createElement("button");
      b.textContent = label;
      b.className = action;
      b.disabled = !state.token;
      b.addEventListener("click", () => act(a.id, action));
      td.appendChild(b);
    }
    tr.appendChild(td);
    body.appendChild(tr);
  }
}

async function act(id, action) {
  const r = await fetch("/api/alarms/" + encodeURIComponent(id) + "/" + action, {
    method: "POST", headers: { "Authorization": "Bearer " + state.token, "Content-Type": "application/json" },
    body: action === "shelve" ? JSON.stringify({ minutes: 60 }) : "{}" });
  const out = await r.json();
  $("login-state").textContent = r.ok ? action + ": done" : out.error;
  const list = await (await fetch("/api/alarms")).json();
  drawAlarms(list.alarms, true);
}

$("login").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const r = await fetch("/api/login", { method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ user: $("user").value, password: $("password").value }) });
  const out = await r.json();
  $("password").value = "";
  if (r.ok) {
    state.token = out.token; state.user = out.user;
    $("login-state").textContent = "logged in as " + out.user;
    $("login-state").className = "ok";
  } else {
    state.token = null;
    $("login-state").textContent = "login refused: " + out.error;
    $("login-state").className = "refused";
  }
  document.querySelectorAll("#alarms button").forEach((b) => { b.disabled = !state.token; });
});

// ------------------------------------------------------------------ feed
function onLayout(msg) {
  state.layout = msg;
  $("title").textContent = "chaintension: " + (msg.name || "conveyor");
  for (const s of ["carrying", "return"]) {
    if (state.face[s]) { state.face[s].destroy(); state.face[s] = null; }
  }
}

function onFrame(f) {
  state.frame = f;
  state.frames += 1;
  const now = performance.now();
  state.stamps.push(now);
  while (state.stamps.length && now - state.stamps[0] > 2000) state.stamps.shift();
  document.body.dataset.frames = String(state.frames);
  for (const s of ["carrying", "return"]) {
    const data = faceData(s, f);
    if (!state.face[s]) state.face[s] = new uPlot(faceOpts(s), data, $("face-" + s));
    else state.face[s].setData(data);
  }
  if (f.max) $("maxline").textContent = "max " + f.max.kN.toFixed(1) + " kN (" + (100 * f.max.share).toFixed(1) +
    " % of breaking) at " + f.max.face_m.toFixed(1) + " m, " + f.max.strand;
  $("rate").textContent = "t = " + f.time.toFixed(2) + " s, " + (state.stamps.length / 2).toFixed(0) + " updates/s" +
    (f.dropped ? ", " + f.dropped + " dropped" : "");
  pushTrend(f);
  if (!$("view-trends").classList.contains("hidden")) drawTrends();
  if (f.alarms) drawAlarms(f.alarms);
}

function connect(url, playback) {
  if (state.ws) { state.ws.onclose = null; state.ws.close(); }
  state.playback = playback;
  $("go-live").classList.toggle("hidden", !playback);
  const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + url);
  state.ws = ws;
  ws.onopen = () => { $("status").textContent = playback ? "playing history" : "live"; sendWatch(); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === "layout") onLayout(msg);
    else if (msg.type === "frame") onFrame(msg);
    else if (msg.type === "end") { $("hist-state").textContent = "end of the window"; }
    else if (msg.type === "error") { $("hist-state").textContent = msg.error; $("hist-state").className = "refused"; }
  };
  ws.onclose = () => {
    $("status").textContent = playback ? "playback closed" : "disconnected: retrying";
    if (!playback) setTimeout(() => connect("/ws", false), 1000);
  };
}

// ------------------------------------------------------------------ history
async function listHistory() {
  const r = await fetch("/api/history");
  const out = await r.json();
  const ul = $("history-files");
  ul.textContent = "";
  for (const f of out.files || []) {
    const li = document.createElement("li");
    li.textContent = f.name + ": " + f.start.toFixed(2) + " s to " + f.end.toFixed(2) + " s";
    ul.appendChild(li);
  }
  if (out.files && out.files.length) {
    $("hist-start").value = out.files[0].start.toFixed(2);
    $("hist-end").value = out.files[out.files.length - 1].end.toFixed(2);
  }
}

$("history").addEventListener("submit", (ev) => {
  ev.preventDefault();
  $("hist-state").textContent = ""; $("hist-state").className = "";
  state.trend = emptyTrend();
  const q = "?start=" + encodeURIComponent($("hist-start").value) + "&end=" +
    encodeURIComponent($("hist-end").value) + "&speed=" + encodeURIComponent($("hist-speed").value);
  connect("/ws/history" + q, true);
  showView("face");
});
$("hist-live").addEventListener("click", () => connect("/ws", false));
$("go-live").addEventListener("click", () => connect("/ws", false));
$("clear-watch").addEventListener("click", () => { state.watch = []; sendWatch(); rebuildLinkTrend(); });

// ------------------------------------------------------------------ tabs
function showView(name) {
  for (const v of ["face", "trends", "alarms", "history"]) {
    $("view-" + v).classList.toggle("hidden", v !== name);
    $("tab-" + v).classList.toggle("active", v === name);
  }
  if (name === "trends") drawTrends();
  if (name === "history") listHistory();
}
document.querySelectorAll(".tab").forEach((b) => b.addEventListener("click", () => showView(b.dataset.view)));
window.addEventListener("resize", () => {
  for (const s of ["carrying", "return"]) if (state.face[s]) state.face[s].setSize({ width: width(), height: 260 });
});

connect("/ws", false);
