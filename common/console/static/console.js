// teleop console: the operator's page. Pointer, keys and gamepad -> target samples over the WebSocket, each
// with its event's time and its send time; the server's clock exchanges answered at once; the server's view
// (30 Hz) -> the status line here, and the strip chart, track, force bars and numbers (console-draw.js).
// Per pointer event the page does no more than read the coalesced events' last x, send one message and hand the
// target to the drawing: the pad's box is read at pointerdown and on resize, the pad's cursor is drawn with the
// chart (in the worker, on a canvas of its own, once per display frame), and the page's thread draws nothing.
"use strict";

const query = location.search;  // carries ?token=... when the server asks for one
const $ = (id) => document.getElementById(id);
const pad = $("pad");

let config = null, ws = null, control = false, n = 0, target = null, lastSent = 0;
let gamepadAxis = null, gamepadTimer = null, drawer = null;
let padLeft = 0, padWidth = 1;  // the pad's box (client px), read by readPad only

function nowMs() { return performance.timeOrigin + performance.now(); }
function clamp(x, lo, hi) { return Math.min(hi, Math.max(lo, x)); }
// x.toFixed(digits) without the sign of a value that rounds to zero: -0.3 µm reads "0 µm", not "-0 µm".
function fixed(x, digits) { const s = x.toFixed(digits); return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s; }
function mm(x, digits = 2) { return x === null || x === undefined ? "–" : fixed(x * 1e3, digits) + " mm"; }

function send(message) {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify(message));
}

// One sample: the message written out directly (numbers as JSON has them; a non-finite target, which the
// server refuses, cannot come from clamp of a finite x).
function sendTarget(x, eventTimeMs) {
  if (!control || config === null) return;
  target = clamp(x, config.soft_min_m, config.soft_max_m);
  const k = n++;
  if (ws && ws.readyState === WebSocket.OPEN) {
    ws.send(`{"type":"input","n":${k},"t":${eventTimeMs},"s":${nowMs()},"x":${target}}`);
  }
  lastSent = performance.now();
  drawCursor();
}

// ------------------------------------------------------------------ input: pointer, keys, gamepad
// The pad's box costs a layout to read: read at pointerdown, on a resize and on a scroll, never per move.
function readPad() {
  const r = pad.getBoundingClientRect();
  padLeft = r.left; padWidth = r.width > 0 ? r.width : 1;
  if (drawer) drawer({ type: "pad", width: pad.clientWidth, height: pad.clientHeight, dpr: devicePixelRatio || 1 });
}
window.addEventListener("resize", readPad);
window.addEventListener("scroll", readPad, { passive: true });
if (typeof ResizeObserver === "function") new ResizeObserver(readPad).observe(pad);

function padToTarget(clientX) {
  const u = clamp((clientX - padLeft) / padWidth, 0, 1);
  return config.soft_min_m + u * (config.soft_max_m - config.soft_min_m);
}

pad.addEventListener("pointerdown", (e) => {
  if (!control) return;
  readPad();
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
// Polled (every 16 ms) only while a gamepad is connected: the browser shows a gamepad to a page only once it
// has been used, and says so with gamepadconnected.
function watchGamepads() {
  window.addEventListener("gamepadconnected", () => {
    if (gamepadTimer === null) gamepadTimer = setInterval(pollGamepad, 16);
  });
  window.addEventListener("gamepaddisconnected", () => {
    const left = navigator.getGamepads ? [...navigator.getGamepads()].filter((g) => g) : [];
    if (left.length === 0 && gamepadTimer !== null) { clearInterval(gamepadTimer); gamepadTimer = null; gamepadAxis = null; }
  });
}

// The target is repeated while nothing moves, so that the master knows the page is there (its input
// timeout stops the target only when the page is gone, not when the hand is still): after HEARTBEAT_MS without
// a sample, checked every HEARTBEAT_MS / 2, so that a still hand's samples are at most 1.5 HEARTBEAT_MS apart,
// a quarter of the master's input timeout at most.
let HEARTBEAT_MS = 50;
function heartbeat() {
  if (control && target !== null && performance.now() - lastSent > HEARTBEAT_MS) sendTarget(target, nowMs());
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
// The pad's cursor: the target's place across the pad (0 at the left edge, 1 at the right), drawn by
// console-draw.js in its next display frame.
function drawCursor() {
  if (config === null || target === null || drawer === null) return;
  drawer({ type: "target", u: (target - config.soft_min_m) / (config.soft_max_m - config.soft_min_m) });
}

// The drawing (console-draw.js): the chart's canvas and the pad's cursor's, in a worker where both can be handed
// over (no frame then comes from this thread), on this thread otherwise.
function startDrawing(chart, cursor, c) {
  if (chart.transferControlToOffscreen && cursor.transferControlToOffscreen && typeof Worker === "function") {
    const w = new Worker(`console-draw.js${query}`);
    const offChart = chart.transferControlToOffscreen(), offCursor = cursor.transferControlToOffscreen();
    w.postMessage({ type: "init", canvas: offChart, cursor: offCursor, config: c }, [offChart, offCursor]);
    return (m) => w.postMessage(m);
  }
  teleopDraw({ type: "init", canvas: chart, cursor, config: c });
  return teleopDraw;
}

// ------------------------------------------------------------------ connection
function onView(m) {
  if (drawer) drawer({ type: "view", values: m.values });
  const s = $("status"), cls = m.ok ? "ok" : "bad";  // touched only when it changes (each change costs a layout)
  if (s.textContent !== m.status) s.textContent = m.status;
  if (s.className !== cls) s.className = cls;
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
  drawer = startDrawing($("view"), $("pad-cursor"), c);
  readPad();
  connect();
  watchGamepads();
  if (Number.isFinite(c.input_timeout_s) && c.input_timeout_s > 0) HEARTBEAT_MS = Math.min(50, (c.input_timeout_s * 1e3) / 6);
  setInterval(heartbeat, HEARTBEAT_MS / 2);
});
