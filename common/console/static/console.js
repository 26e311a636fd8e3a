// teleop console: the operator's page. Pointer, keys and gamepad -> target samples over the WebSocket;
// the server's view (30 Hz) -> a strip chart, a track, force bars and numbers, drawn at the display's rate.
"use strict";

const query = location.search;  // carries ?token=... when the server asks for one
const $ = (id) => document.getElementById(id);
const pad = $("pad"), canvas = $("view"), ctx = canvas.getContext("2d");
const COLORS = { target: "#f0b429", master: "#58a6ff", slave_arrived: "#bc8cff", slave: "#3fb950",
                 virtual: "#ff7b72", wall: "#8b98a5" };
const LABELS = { target: "your target", master: "master", slave_arrived: "slave, as it arrives",
                 slave: "slave", virtual: "virtual slave" };
const HISTORY_S = 5.0;

let config = null, ws = null, control = false, n = 0, target = null, lastSent = 0;
let view = null, history = [], gamepadAxis = null;

function nowMs() { return performance.timeOrigin + performance.now(); }
function clamp(x, lo, hi) { return Math.min(hi, Math.max(lo, x)); }
function mm(x, digits = 2) { return x === null || x === undefined ? "–" : (x * 1e3).toFixed(digits) + " mm"; }
function um(x) { return x === null || x === undefined ? "–" : (x * 1e6).toFixed(0) + " µm"; }
function ms(x) { return x === null || x === undefined ? "–" : (x * 1e3).toFixed(0) + " ms"; }
function newton(x) { return x === null || x === undefined ? "–" : x.toFixed(2) + " N"; }

function send(message) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

function sendTarget(x, eventTimeMs) {
  if (!control || config === null) return;
  target = clamp(x, config.soft_min_m, config.soft_max_m);
  send({ type: "input", n: n++, t: eventTimeMs, s: nowMs(), x: target });
  lastSent = performance.now();
  dirty = true;
  drawCursor();
}

// ------------------------------------------------------------------ input: pointer, keys, gamepad
function padToTarget(clientX) {
  const r = pad.getBoundingClientRect();
  const u = clamp((clientX - r.left) / r.width, 0, 1);
  return config.soft_min_m + u * (config.soft_max_m - config.soft_min_m);
}

pad.addEventListener("pointerdown", (e) => {
  if (!control) return;
  pad.setPointerCapture(e.pointerId);
  pad.focus();
  sendTarget(padToTarget(e.clientX), performance.timeOrigin + e.timeStamp);
});
// pointerrawupdate where the browser has it: dispatched as the pointer moves, not aligned to the next frame as
// pointermove is (a frame of latency less); pointermove otherwise.
const MOVE = "onpointerrawupdate" in window ? "pointerrawupdate" : "pointermove";
pad.addEventListener(MOVE, (e) => {
  if (!control || !pad.hasPointerCapture(e.pointerId)) return;
  const events = e.getCoalescedEvents ? e.getCoalescedEvents() : [e];
  const last = events.length ? events[events.length - 1] : e;
  sendTarget(padToTarget(last.clientX), performance.timeOrigin + last.timeStamp);
});
pad.addEventListener("keydown", (e) => {
  if (!control || target === null) return;
  const step = config.key_step_m * (e.shiftKey ? 10 : 1);
  if (e.key === "ArrowLeft") { sendTarget(target - step, performance.timeOrigin + e.timeStamp); e.preventDefault(); }
  if (e.key === "ArrowRight") { sendTarget(target + step, performance.timeOrigin + e.timeStamp); e.preventDefault(); }
});

function pollGamepad() {
  const pads = navigator.getGamepads ? navigator.getGamepads() : [];
  for (const gp of pads) {
    if (!gp || gp.axes.length === 0) continue;
    const a = gp.axes[0];
    if (gamepadAxis === null || Math.abs(a - gamepadAxis) > 0.01) {
      gamepadAxis = a;
      const u = (clamp(a, -1, 1) + 1) / 2;
      sendTarget(config.soft_min_m + u * (config.soft_max_m - config.soft_min_m), nowMs());
    }
    return;
  }
}

// The target is repeated while nothing moves, so that the master knows the page is there (its input
// timeout stops the target only when the page is gone, not when the hand is still).
function heartbeat() {
  if (control && target !== null && performance.now() - lastSent > 50) sendTarget(target, nowMs());
}

// ------------------------------------------------------------------ buttons
$("estop").addEventListener("click", () => send({ type: "estop" }));
$("arm").addEventListener("click", () => send({ type: "arm" }));
$("take").addEventListener("click", () => send({ type: "take" }));
$("profile").addEventListener("change", (e) => { if (e.target.value) send({ type: "profile", name: e.target.value }); });

function setControl(c) {
  control = c;
  pad.classList.toggle("readonly", !c);
  $("arm").disabled = !c;
  $("profile").disabled = !c;
  $("take").style.display = c ? "none" : "";
  $("role").textContent = c ? "you control the master" : "read-only: another tab controls the master";
}

// ------------------------------------------------------------------ drawing
function drawCursor() {
  if (config === null || target === null) return;
  const u = (target - config.soft_min_m) / (config.soft_max_m - config.soft_min_m);
  $("pad-cursor").style.left = (100 * u).toFixed(3) + "%";
}

let dirty = true;  // redrawn when there is something new (a view, the target): software canvases are slow

function draw() {
  if (!dirty) { requestAnimationFrame(draw); return; }
  dirty = false;
  const W = canvas.width, H = canvas.height;
  ctx.clearRect(0, 0, W, H);
  ctx.font = "13px system-ui, sans-serif";
  if (config === null) { requestAnimationFrame(draw); return; }
  const v = view ? view.values : {};
  // strip chart: the last HISTORY_S seconds
  const top = 24, bottom = 220, left = 60, right = W - 190;
  const tNow = performance.now() / 1e3;
  const keys = ["target", "master", "slave_arrived", "slave", "virtual"];
  let lo = Infinity, hi = -Infinity;
  for (const h of history) for (const k of keys) { const x = h.v[k]; if (x !== null && x !== undefined) { lo = Math.min(lo, x); hi = Math.max(hi, x); } }
  if (v.wall !== null && v.wall !== undefined && isFinite(lo)) { hi = Math.max(hi, v.wall); lo = Math.min(lo, v.wall); }
  if (!isFinite(lo)) { lo = config.soft_min_m; hi = config.soft_max_m; }
  const span = Math.max(hi - lo, 0.005), mid = (hi + lo) / 2;
  lo = mid - 0.55 * span; hi = mid + 0.55 * span;
  const yOf = (x) => bottom - (x - lo) / (hi - lo) * (bottom - top);
  const xOfT = (t) => right - (tNow - t) / HISTORY_S * (right - left);
  ctx.strokeStyle = "#2d3743"; ctx.fillStyle = "#8b98a5"; ctx.lineWidth = 1;
  for (let i = 0; i <= 4; i++) {
    const x = lo + (hi - lo) * i / 4, y = yOf(x);
    ctx.beginPath(); ctx.moveTo(left, y); ctx.lineTo(right, y); ctx.stroke();
    ctx.fillText((x * 1e3).toFixed(1), 8, y + 4);
  }
  ctx.fillText("position [mm]", 8, 14);
  ctx.fillText(`−${HISTORY_S} s`, left, bottom + 16); ctx.fillText("now", right - 24, bottom + 16);
  if (v.wall !== null && v.wall !== undefined) {
    ctx.fillStyle = "rgba(139,152,165,0.18)";
    const yw = yOf(v.wall);
    ctx.fillRect(left, top, right - left, Math.max(0, yw - top));
    ctx.fillStyle = "#8b98a5"; ctx.fillText("wall", right - 34, Math.max(top + 12, yw - 4));
  }
  for (const k of [...keys.slice(1), "target"]) {  // the target last, dashed, on top
    ctx.strokeStyle = COLORS[k]; ctx.lineWidth = k === "target" ? 2.2 : 1.7;
    ctx.setLineDash(k === "target" ? [6, 4] : []);
    ctx.beginPath();
    let pen = false;
    for (const h of history) {
      const x = h.v[k];
      if (x === null || x === undefined) { pen = false; continue; }
      const px = xOfT(h.t), py = yOf(x);
      if (pen) ctx.lineTo(px, py); else ctx.moveTo(px, py);
      pen = true;
    }
    ctx.stroke();
  }
  ctx.setLineDash([]);
  // legend, outside the data
  let ly = top + 8;
  for (const k of keys) {
    ctx.fillStyle = COLORS[k]; ctx.fillRect(right + 14, ly - 8, 14, 4);
    ctx.fillStyle = "#e6edf3"; ctx.fillText(LABELS[k], right + 34, ly - 2);
    ly += 20;
  }
  // track at the pad's scale
  const ty = 262, tl = left, tr = right;
  const xOf = (x) => tl + (x - config.soft_min_m) / (config.soft_max_m - config.soft_min_m) * (tr - tl);
  ctx.strokeStyle = "#3d4753"; ctx.lineWidth = 6; ctx.beginPath(); ctx.moveTo(tl, ty); ctx.lineTo(tr, ty); ctx.stroke();
  if (v.wall !== null && v.wall !== undefined) {
    ctx.fillStyle = "rgba(139,152,165,0.35)"; ctx.fillRect(xOf(v.wall), ty - 18, tr - xOf(v.wall), 36);
  }
  for (const k of keys) {
    const x = k === "target" && target !== null ? target : v[k];
    if (x === null || x === undefined) continue;
    ctx.fillStyle = COLORS[k];
    ctx.beginPath(); ctx.arc(xOf(x), ty, k === "target" ? 8 : 6, 0, 2 * Math.PI); ctx.fill();
  }
  ctx.fillStyle = "#8b98a5";
  ctx.fillText(mm(config.soft_min_m, 0), tl - 10, ty + 30); ctx.fillText(mm(config.soft_max_m, 0), tr - 30, ty + 30);
  // force bars and numbers
  const fy = 320, fmax = Math.max(config.force_scale_n, Math.abs(v.force_env || 0), Math.abs(v.force_rendered || 0));
  const bars = [["force at the slave (environment)", v.force_env, "#3fb950"], ["force rendered to you", v.force_rendered, "#58a6ff"]];
  bars.forEach(([label, f, color], i) => {
    const y = fy + i * 30;
    ctx.fillStyle = "#2d3743"; ctx.fillRect(left + 250, y, 300, 18);
    if (f !== null && f !== undefined) { ctx.fillStyle = color; ctx.fillRect(left + 250, y, 300 * Math.min(1, Math.abs(f) / fmax), 18); }
    ctx.fillStyle = "#e6edf3"; ctx.fillText(label, left, y + 14); ctx.fillText(newton(f), left + 560, y + 14);
  });
  ctx.fillStyle = "#e6edf3";
  const nums = [`delay forward ${ms(v.delay_forward)}`, `backward ${ms(v.delay_backward)}`,
                `model-following error ${um(v.model_following_error)}`, `tracking error ${um(v.tracking_error)}`];
  ctx.fillText(nums.join("   ·   "), left, fy + 84);
  requestAnimationFrame(draw);
}

// ------------------------------------------------------------------ connection
function onView(m) {
  view = m;
  dirty = true;
  const t = performance.now() / 1e3;
  history.push({ t, v: m.values });
  while (history.length && history[0].t < t - HISTORY_S) history.shift();
  const s = $("status");
  s.textContent = m.status;
  s.className = m.ok ? "ok" : "bad";
  if (m.control !== control) setControl(m.control);
  if (target === null && m.values.target !== null) { target = m.values.target; drawCursor(); }
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  ws = new WebSocket(`${scheme}://${location.host}/ws${query}`);
  ws.onmessage = (e) => {
    const m = JSON.parse(e.data);
    if (m.type === "clock") send({ type: "clock", k: m.k, b: nowMs() });  // at once: the server times the answer
    else if (m.type === "view") onView(m);
    else if (m.type === "hello" || m.type === "control") setControl(m.control);
    else if (m.type === "reply") $("reply").textContent = `${m.to}: ${m.text}`;
  };
  ws.onclose = () => {
    const s = $("status");
    s.textContent = "console server gone: reconnecting…"; s.className = "bad";
    setTimeout(connect, 1000);
  };
}

fetch(`config.json${query}`).then((r) => r.json()).then((c) => {
  config = c;
  $("scenario").textContent = `${c.scenario} · ${c.master_kind === "device" ? "your hand on the master device" : "your target is the master's reference"}`;
  $("pad-min").textContent = mm(c.soft_min_m, 0);
  $("pad-max").textContent = mm(c.soft_max_m, 0);
  const sel = $("profile");
  const own = document.createElement("option");
  own.value = ""; own.textContent = "the scenario's own"; sel.appendChild(own);
  for (const p of c.profiles) {
    const o = document.createElement("option");
    o.value = p.name; o.textContent = p.name; sel.appendChild(o);
  }
  connect();
  setInterval(() => { pollGamepad(); heartbeat(); }, 16);
  requestAnimationFrame(draw);
});
