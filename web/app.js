// Felis dashboard: the controls call the HTTP API, the live view follows the SSE stream
// (/api/stream). Plain browser JavaScript, no build step; plots by uPlot (vendored).
"use strict";

const $ = (id) => document.getElementById(id);
/** The plots show this much simulated time (s). */
const WINDOW_S = 10;
/** No snapshot for this long (ms, they come at 30 Hz) means the stream is dead. */
const STALL_MS = 3000;
const LEG_COLOURS = { left: "#1f77b4", right: "#d62728" };
const MUSCLE_COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"];
/** Arrow lengths, as in the Rerun view: m per N s (impulse) and m per N (force). */
const ARROW_M = { impulse: 0.1, force: 0.004 };

// ---------------------------------------------------------------- API and messages

/** Every request goes through here (one place to add an auth header). Resolves to the
 *  parsed JSON; rejects with the server's error message and field on a 4xx/5xx. */
/** The server's access token, asked once when the server needs one (see /api/info). */
let token = sessionStorage.getItem("felis-token");

async function ensureToken() {
  if (token) return;
  const res = await fetch("/api/info").catch(() => null);
  const info = res && res.ok ? await res.json() : null;
  if (info && info.token_required) {
    token = window.prompt("This Felis server needs its access token:") || null;
    if (token) sessionStorage.setItem("felis-token", token);
  }
}

async function api(method, path, body) {
  const init = { method, headers: {} };
  if (token) init.headers["Authorization"] = `Bearer ${token}`;
  // The server takes a request that changes state only as JSON, bodyless or not (what a
  // page of another site cannot send without the server's consent).
  if (method !== "GET") init.headers["Content-Type"] = "application/json";
  if (body !== undefined) init.body = JSON.stringify(body);
  let res;
  try {
    res = await fetch(path, init);
  } catch (e) {
    throw new Error(`${method} ${path}: server unreachable (${e.message})`);
  }
  const text = await res.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch (_) {
    // Not JSON: the raw text is reported below.
  }
  if (res.status === 401) {
    // A wrong or missing token: ask again at the next request.
    token = null;
    sessionStorage.removeItem("felis-token");
    ensureToken();
  }
  if (!res.ok) {
    const msg = data && data.error ? data.error : text || res.statusText;
    const field = data && data.field ? ` (field: ${data.field})` : "";
    const err = new Error(`${method} ${path}: ${res.status} ${msg}${field}`);
    err.status = res.status;
    err.field = data && data.field;
    err.detail = msg;
    throw err;
  }
  return data;
}

/** Show an error until dismissed; a repeat of the same message only bumps its count. */
function showError(err) {
  const msg = err instanceof Error ? err.message : String(err);
  const box = $("errors");
  for (const el of box.children) {
    if (el.dataset.msg === msg) {
      el.dataset.n = Number(el.dataset.n) + 1;
      el.querySelector(".count").textContent = ` ×${el.dataset.n}`;
      return;
    }
  }
  const el = document.createElement("div");
  el.className = "error";
  el.dataset.msg = msg;
  el.dataset.n = 1;
  el.innerHTML = '<span class="text"></span><span class="count"></span> <button title="dismiss">×</button>';
  el.querySelector(".text").textContent = msg;
  el.querySelector("button").onclick = () => el.remove();
  box.prepend(el);
  while (box.children.length > 5) box.lastChild.remove();
}

function log(msg) {
  const li = document.createElement("li");
  li.textContent = `${latest ? latest.t.toFixed(2) : "–"} s: ${msg}`;
  $("log").prepend(li);
  while ($("log").children.length > 30) $("log").lastChild.remove();
}

/** A control's command: success logged with the step it applied at, errors shown. */
async function command(label, method, path, body) {
  try {
    const r = await api(method, path, body);
    log(`${label}: applied at step ${r.applied_at_step}`);
    return r;
  } catch (e) {
    showError(e);
    return null;
  }
}

// ---------------------------------------------------------------- controls

const psi = $("psi");
psi.addEventListener("input", () => ($("psi-value").textContent = Number(psi.value).toFixed(2)));
psi.addEventListener("change", () => {
  const ramp = $("psi-ramp").value.trim();
  const body = { psi: Number(psi.value), ramp_s: ramp === "" ? 0 : Number(ramp) };
  command(`Psi -> ${body.psi.toFixed(2)} (ramp ${body.ramp_s} s)`, "PUT", "/api/psi", body);
});

for (const b of document.querySelectorAll("[data-first-step]")) {
  const leg = b.dataset.firstStep;
  b.onclick = () => command(`first step, ${leg} leg`, "POST", "/api/first-step", { leg });
}

const PUSH = { forward: [1, 0], backward: [-1, 0], down: [0, -1] };
for (const b of document.querySelectorAll("[data-push]")) {
  const dir = b.dataset.push;
  b.onclick = () => {
    const j = Number($("impulse").value);
    const impulse = PUSH[dir].map((u) => u * j);
    command(`push pelvis ${dir}, ${j} N s`, "POST", "/api/perturb", { body: "pelvis", impulse });
  };
}

// The experiment: an embedded set and overrides, applied by a reset. Errors show beside
// the control, and the form keeps what was typed.
/** The overrides typed, one PATH=VALUE a line (blank lines skipped). */
function overrides() {
  return $("exp-set")
    .value.split("\n")
    .map((l) => l.trim())
    .filter((l) => l !== "");
}

let sets = null; // GET /api/sets
let experimentShown = null; // the running set's line, as last rendered
let experimentFilled = false; // the form was filled from the running set (once)

async function refreshSets() {
  try {
    sets = await api("GET", "/api/sets");
  } catch (e) {
    showError(e);
    return;
  }
  const sel = $("exp-params");
  const keep = sel.value;
  sel.replaceChildren();
  for (const s of sets.sets) {
    const o = document.createElement("option");
    o.value = o.textContent = s.name;
    o.title = s.description;
    sel.append(o);
  }
  sel.value = keep || (latest && latest.params_base) || sets.default;
  if (!sel.value) sel.value = sets.default;
  showAbout();
}

function showAbout() {
  const s = sets && sets.sets.find((x) => x.name === $("exp-params").value);
  $("exp-about").textContent = s ? s.description : "";
}
$("exp-params").onchange = showAbout;

/** The running set's name, short hash and overrides, from a snapshot. */
function showExperiment(s) {
  if (!experimentFilled && sets) {
    // On load, the form shows what runs (if the running set is an embedded one).
    experimentFilled = true;
    if (sets.sets.some((x) => x.name === s.params_base)) $("exp-params").value = s.params_base;
    $("exp-set").value = s.set.join("\n");
    showAbout();
  }
  const line = `${s.params} · ${s.params_hash.slice(0, 8)}` + (s.set.length ? ` · ${s.set.join(", ")}` : " · no overrides");
  if (line === experimentShown) return;
  experimentShown = line;
  const el = $("exp-running");
  el.textContent = line;
  el.title = `parameter set ${s.params} (from ${s.params_base}), hash ${s.params_hash}`;
}

$("exp-reset").onclick = async () => {
  const body = { params: $("exp-params").value, set: overrides() };
  const box = $("exp-error");
  const button = $("exp-reset");
  button.disabled = true;
  box.hidden = true; // a new try: its own answer shows
  try {
    const r = await api("POST", "/api/reset", body);
    box.hidden = true;
    box.textContent = "";
    log(`reset to ${body.params}${body.set.length ? " with " + body.set.join(", ") : ""}: applied at step ${r.applied_at_step}`);
  } catch (e) {
    // Name the line of a refused override; what was typed stays for correcting.
    const m = /^set\[(\d+)\]$/.exec(e.field || "");
    const where = m ? `line ${Number(m[1]) + 1} (${e.field})` : e.field ? `field ${e.field}` : `${e.status || "no answer"}`;
    box.textContent = `Not reset: ${where}: ${e.detail || e.message}`;
    box.hidden = false;
  } finally {
    button.disabled = false;
  }
};

$("pause").onclick = () => command("pause", "POST", "/api/pause");
$("resume").onclick = () => command("resume", "POST", "/api/resume");
const reset = () => command("reset", "POST", "/api/reset", {});
$("reset").onclick = reset;
$("fallen-reset").onclick = reset;
$("rate").onchange = (e) => {
  const v = e.target.value;
  command(`rate ${v}`, "PUT", "/api/rate", { rate: v === "max" ? "max" : Number(v) });
};

$("rec-start").onclick = async () => {
  const name = $("rec-name").value.trim();
  if (await command(`recording ${name} started`, "POST", "/api/recordings", { name })) refreshRecordings();
};
$("rec-stop").onclick = async () => {
  if (await command("recording stopped", "DELETE", "/api/recordings/current")) refreshRecordings();
};

let recordingsAsked = 0;
async function refreshRecordings() {
  // Refreshes can overlap (a command's reply, a snapshot): only the latest one renders.
  const ask = ++recordingsAsked;
  let r;
  try {
    r = await api("GET", "/api/recordings");
  } catch (e) {
    showError(e);
    return;
  }
  if (ask !== recordingsAsked) return;
  const ul = $("recordings");
  ul.replaceChildren();
  for (const rec of r.recordings) {
    const li = document.createElement("li");
    li.dataset.name = rec.name;
    if (rec.recording) {
      li.textContent = `${rec.name} (recording…)`;
      li.className = "live";
    } else {
      const a = document.createElement("a");
      a.href = `/api/recordings/${encodeURIComponent(rec.name)}`;
      a.download = `${rec.name}.rrd`;
      a.textContent = `${rec.name}.rrd`;
      li.append(a, ` ${(rec.bytes / 1e6).toFixed(2)} MB`);
    }
    ul.append(li);
  }
  if (!r.recordings.length) ul.innerHTML = "<li class='hint'>none yet</li>";
}

async function refreshInfo() {
  try {
    const info = await api("GET", "/api/info");
    const el = $("rerun");
    el.replaceChildren();
    if (!info.rerun_url) {
      el.textContent = "The live Rerun stream is off (felis serve --rerun-port 0).";
      return;
    }
    if (info.rerun_into_viewer) {
      el.textContent = `Felis streams into the Rerun viewer that listens on ${info.rerun_url}.`;
      return;
    }
    if (info.viewer_url) {
      // The Rerun web viewer this server hosts, opened on the live stream.
      const a = document.createElement("a");
      a.id = "rerun-viewer";
      a.href = info.viewer_url;
      a.target = "_blank";
      a.rel = "noopener";
      a.textContent = "Open the Rerun viewer";
      el.append(a, " (the live stream, in this browser).");
    }
    const p = document.createElement("div");
    p.className = "hint";
    p.innerHTML =
      "Or in the native viewer (<code>pip install rerun-sdk==0.36.3</code>):<pre id='rerun-cmd'></pre>";
    el.append(p);
    $("rerun-cmd").textContent = `rerun --connect ${info.rerun_url}`;
  } catch (e) {
    showError(e);
  }
}

// ---------------------------------------------------------------- metrics table

const fmt = (x, k = 3) => (x === null || x === undefined || Number.isNaN(x) ? "–" : x.toFixed(k));
let metricsBusy = false;
let shownMetricsT = null; // the time of the metrics in the table (the tests compare it)

async function refreshMetrics() {
  if (metricsBusy || !connected) return;
  metricsBusy = true;
  try {
    const m = await api("GET", "/api/metrics");
    for (const leg of ["left", "right"]) {
      const s = m.legs[leg];
      // Mean±SD (step to step), as gait studies give them; the SD once there are two steps.
      const ms = (k, f, d) => {
        const sd = s.sd ? s.sd[k] : null;
        // The SD to two significant digits: a limit cycle's steps repeat closely.
        return fmt(s[k] * f, d) + (sd === null || sd === undefined ? "" : `±${(sd * f).toPrecision(2)}`);
      };
      const cells = [s.steps, ms("stance_s", 1, 3), ms("swing_s", 1, 3), ms("period_s", 1, 3),
        ms("duty", 1, 2), ms("aep_m", 100, 1), ms("pep_m", 100, 1)];
      const row = $(`m-${leg}`);
      row.replaceChildren(row.firstElementChild);
      for (const c of cells) {
        const td = document.createElement("td");
        td.textContent = s.steps ? c : "–";
        row.append(td);
      }
    }
    shownMetricsT = m.t;
    $("m-summary").textContent =
      `speed ${fmt(m.speed_m_s)} m/s · phase lag ${fmt(m.phase_lag, 2)} · ` +
      `mean±SD over the steps after ${m.since_s} s, at t = ${m.t.toFixed(1)} s`;
  } catch (e) {
    showError(e);
  } finally {
    metricsBusy = false;
  }
}

// ---------------------------------------------------------------- plots

const buf = { t: [], speed: [], psi: [], act: { left: [], right: [] } };
function clearBuffers() {
  buf.t = [];
  buf.speed = [];
  buf.psi = [];
  buf.act = { left: MUSCLE_COLOURS.map(() => []), right: MUSCLE_COLOURS.map(() => []) };
}
clearBuffers();

function plotWidth() {
  return Math.max(300, $("view").clientWidth - 10);
}

const drivePlot = new uPlot(
  {
    title: "Forward speed and Psi",
    width: plotWidth(),
    height: 170,
    scales: { x: { time: false }, speed: { auto: true }, psi: { range: [0, 1] } },
    series: [
      { label: "t (s)" },
      { label: "speed (m/s)", scale: "speed", stroke: "#2ca02c", width: 1.5 },
      { label: "Psi", scale: "psi", stroke: "#ff7f0e", width: 1.5 },
    ],
    axes: [
      { label: "simulated time (s)" },
      { scale: "speed", label: "speed (m/s)" },
      { scale: "psi", side: 1, label: "Psi", grid: { show: false } },
    ],
  },
  [[], [], []],
  $("plot-drive"),
);

let musclePlot = null;
function makeMusclePlot(names) {
  if (musclePlot) musclePlot.destroy();
  musclePlot = new uPlot(
    {
      width: plotWidth(),
      height: 170,
      scales: { x: { time: false }, y: { range: [0, 1] } },
      series: [{ label: "t (s)" }].concat(
        names.map((n, i) => ({ label: n, stroke: MUSCLE_COLOURS[i], width: 1.2 })),
      ),
      axes: [{ label: "simulated time (s)" }, { label: "activation" }],
    },
    [buf.t].concat(buf.act[$("muscle-leg").value]),
    $("plot-muscles"),
  );
}
$("muscle-leg").onchange = () => scheduleDraw();
window.addEventListener("resize", () => {
  drivePlot.setSize({ width: plotWidth(), height: 170 });
  if (musclePlot) musclePlot.setSize({ width: plotWidth(), height: 170 });
});

// ---------------------------------------------------------------- stick figure

let scale = null; // px per m, fixed per connection so the figure does not breathe
let drawnStep = null; // the step of the state on the canvas (the tests compare it)

function drawFigure(s) {
  drawnStep = s.step;
  const c = $("figure");
  const g = c.getContext("2d");
  const W = c.width;
  const H = c.height;
  const f = s.figure;
  const pts = [f.support, f.hip, ...f.legs.left, ...f.legs.right];
  if (scale === null) {
    const span = Math.max(...pts.map((p) => p[0])) - Math.min(...pts.map((p) => p[0]));
    const top = Math.max(...pts.map((p) => p[1])) - f.ground_y;
    scale = Math.min((0.7 * W) / span, (0.75 * H) / top);
  }
  const cx = (f.support[0] + f.hip[0]) / 2;
  const X = (x) => W / 2 + (x - cx) * scale;
  const Y = (y) => H - 24 - (y - f.ground_y) * scale;
  g.clearRect(0, 0, W, H);

  // Ground, with a tick every 10 cm that scrolls past as the model walks.
  g.strokeStyle = "#888";
  g.lineWidth = 1;
  g.beginPath();
  g.moveTo(0, Y(f.ground_y));
  g.lineTo(W, Y(f.ground_y));
  const x0 = cx - W / 2 / scale;
  for (let x = Math.ceil(x0 * 10) / 10; x < cx + W / 2 / scale; x += 0.1) {
    g.moveTo(X(x), Y(f.ground_y));
    g.lineTo(X(x), Y(f.ground_y) + 6);
  }
  g.stroke();

  const line = (ps, colour, width) => {
    g.strokeStyle = colour;
    g.lineWidth = width;
    g.lineJoin = "round";
    g.lineCap = "round";
    g.beginPath();
    ps.forEach((p, i) => (i ? g.lineTo(X(p[0]), Y(p[1])) : g.moveTo(X(p[0]), Y(p[1]))));
    g.stroke();
  };
  line([f.support, f.hip], "#444", 6);
  g.fillStyle = "#444";
  g.beginPath();
  g.arc(X(f.support[0]), Y(f.support[1]), 6, 0, 2 * Math.PI);
  g.fill();
  for (const leg of ["left", "right"]) {
    const p = f.legs[leg];
    line(p, LEG_COLOURS[leg], 4);
    // The foot (toe) green in contact, hollow in the air.
    const contact = s.legs[leg].contact;
    g.beginPath();
    g.arc(X(p[3][0]), Y(p[3][1]), 6, 0, 2 * Math.PI);
    g.fillStyle = contact ? "#2ca02c" : "#fff";
    g.fill();
    g.strokeStyle = contact ? "#2ca02c" : LEG_COLOURS[leg];
    g.lineWidth = 2;
    g.stroke();
  }

  // The last perturbation, as an arrow for a moment (a force: for its duration).
  const p = s.perturbation;
  if (p && s.t >= p.t && s.t - p.t < (p.duration_s || 0.3)) {
    const k = ARROW_M[p.kind] * scale;
    const [ax, ay] = [X(p.at[0]), Y(p.at[1])];
    const [bx, by] = [ax + p.vector[0] * k, ay - p.vector[1] * k];
    g.strokeStyle = g.fillStyle = "#ff7f0e";
    g.lineWidth = 3;
    g.beginPath();
    g.moveTo(ax, ay);
    g.lineTo(bx, by);
    g.stroke();
    const a = Math.atan2(by - ay, bx - ax);
    g.beginPath();
    g.moveTo(bx, by);
    g.lineTo(bx - 10 * Math.cos(a - 0.4), by - 10 * Math.sin(a - 0.4));
    g.lineTo(bx - 10 * Math.cos(a + 0.4), by - 10 * Math.sin(a + 0.4));
    g.fill();
  }

  g.fillStyle = "#222";
  g.font = "13px sans-serif";
  g.fillText(`t ${s.t.toFixed(2)} s   x ${s.support_x.toFixed(2)} m   v ${s.support_speed.toFixed(2)} m/s`, 8, 16);
}

// ---------------------------------------------------------------- live state

let latest = null;
let drawPending = false;
let connected = false;
let syncControls = true;
let lastRecording;

function scheduleDraw() {
  if (drawPending) return;
  drawPending = true;
  requestAnimationFrame(() => {
    drawPending = false;
    if (!latest) return;
    drawFigure(latest);
    drivePlot.setData([buf.t, buf.speed, buf.psi]);
    const leg = $("muscle-leg").value;
    if (musclePlot) musclePlot.setData([buf.t].concat(buf.act[leg]));
  });
}

function onSnapshot(s) {
  lastSnapshotAt = Date.now();
  snapshotCount++;
  // Time went back: a reset, or a restarted server. Start the plots afresh.
  if (latest && s.t < latest.t) {
    clearBuffers();
    refreshMetrics();
  }
  latest = s;
  if (!musclePlot) makeMusclePlot(s.legs.left.muscles);

  $("clock").textContent = `t = ${s.t.toFixed(2)} s`;
  const rate = s.rate === "max" ? "max" : `${s.rate}x`;
  $("runinfo").textContent =
    `step ${s.step} · params ${s.params} · rate ${rate}` +
    (s.paused ? " · PAUSED" : "") +
    (s.recording ? ` · recording ${s.recording}` : "");
  $("psi-now").textContent = s.psi.toFixed(3);
  showExperiment(s);
  if (syncControls) {
    // Only on (re)connection: afterwards the slider is the user's target, not a readout.
    psi.value = s.psi;
    $("psi-value").textContent = s.psi.toFixed(2);
    $("rate").value = String(s.rate);
    syncControls = false;
  }

  const fell = s.status.state === "fallen";
  $("fallen").hidden = !fell;
  if (fell) {
    // A stall ends the run like a fall, but nothing fell: say which.
    $("fallen-title").textContent = s.status.reason === "stalled" ? "The model has stopped stepping" : "The model has fallen";
    $("fallen-why").textContent = `at t = ${s.status.t.toFixed(2)} s (${s.status.reason}); the run is frozen until reset.`;
  }

  for (const leg of ["left", "right"]) {
    const l = s.legs[leg];
    const row = $(`ls-${leg}`);
    row.querySelector(".phase").textContent = l.phase;
    row.querySelector(".phase").className = `phase ph-${l.phase}`;
    row.querySelector(".syn").textContent = l.synergies.join(" ") || "–";
    row.querySelector(".contact").textContent = l.contact ? "ground" : "air";
  }

  buf.t.push(s.t);
  buf.speed.push(s.support_speed);
  buf.psi.push(s.psi);
  for (const leg of ["left", "right"]) s.legs[leg].activations.forEach((a, i) => buf.act[leg][i].push(a));
  let drop = 0;
  while (drop < buf.t.length && buf.t[drop] < s.t - WINDOW_S) drop++;
  if (drop) {
    for (const arr of [buf.t, buf.speed, buf.psi, ...buf.act.left, ...buf.act.right]) arr.splice(0, drop);
  }

  if (s.recording !== lastRecording) {
    lastRecording = s.recording;
    refreshRecordings();
  }
  scheduleDraw();
}

let lastMetricsAt = 0;
function onEvent(e) {
  if (e.kind === "touch_down" && Date.now() - lastMetricsAt > 200) {
    // A completed step: the gait table changes now.
    lastMetricsAt = Date.now();
    refreshMetrics();
  } else if (e.kind === "fall") {
    log(`FALL (${e.reason})`);
  } else if (e.kind === "recording_stopped") {
    // The server stopped it (its folder ran short of space): say so where errors show.
    showError(new Error(`recording ${e.name} stopped at t = ${e.t.toFixed(2)} s: ${e.reason}`));
    refreshRecordings();
  }
}

// ---------------------------------------------------------------- connection

let es = null;
let lastSnapshotAt = 0;
let snapshotCount = 0;
/** Snapshots received per second, over the last second. */
let streamHz = 0;

function setConnected(ok) {
  connected = ok;
  const el = $("conn");
  el.textContent = ok ? "connected" : "disconnected, retrying…";
  el.className = ok ? "pill ok" : "pill bad";
}

async function connect() {
  if (es) es.close();
  await ensureToken();
  // EventSource cannot send headers: the stream takes the token as a query parameter.
  es = new EventSource(token ? `/api/stream?access_token=${encodeURIComponent(token)}` : "/api/stream");
  es.onopen = () => {
    setConnected(true);
    lastSnapshotAt = Date.now();
    syncControls = true;
    scale = null;
    refreshInfo();
    refreshSets();
    refreshRecordings();
    refreshMetrics();
  };
  // EventSource retries by itself after a dropped connection, but gives up (CLOSED) on
  // an HTTP error; then start over.
  es.onerror = () => {
    setConnected(false);
    if (es.readyState === EventSource.CLOSED) setTimeout(connect, 1000);
  };
  es.addEventListener("snapshot", (m) => onSnapshot(JSON.parse(m.data)));
  es.addEventListener("event", (m) => onEvent(JSON.parse(m.data)));
}

// A connection can also die silently (no error event): snapshots stop coming.
setInterval(() => {
  if (connected && Date.now() - lastSnapshotAt > STALL_MS) {
    setConnected(false);
    connect();
  }
}, 1000);
setInterval(refreshMetrics, 1000);
setInterval(() => {
  streamHz = snapshotCount;
  snapshotCount = 0;
  $("streamrate").textContent = connected ? `stream ${streamHz} Hz` : "";
}, 1000);
connect();
