// teleop console: the page's drawing, in a worker on an OffscreenCanvas where the browser has them (the page's
// own thread then only handles the pointer, the keys and the WebSocket: an input event never waits behind a
// redraw), on the page's thread otherwise. Messages (postMessage, or teleopDraw(m) on the page's thread):
//   {type: "init", canvas, cursor, config}  the chart's canvas and the pad's cursor's (transferred), /config.json
//   {type: "view", values}           a view from the server (stamped here on arrival: a worker's performance.now()
//                                    has its own origin, not the page's)
//   {type: "target", u}              the target as the page sent it, across the pad (0 left edge, 1 right edge)
//   {type: "pad", width, height, dpr}  the pad's size (CSS px) and the display's pixels per CSS px
// The strip chart, the track, the force bars and the numbers are drawn from the views alone (the target too:
// the master's, as the view carries it); the pad's cursor shows the target as it is sent. Each is redrawn once
// per display frame in which something of its own changed, and not otherwise.
(() => {
"use strict";

const COLORS = { target: "#f0b429", master: "#58a6ff", slave_arrived: "#bc8cff", slave: "#3fb950",
                 virtual: "#ff7b72", wall: "#8b98a5" };
const LABELS = { target: "your target", master: "master", slave_arrived: "slave, as it arrives",
                 slave: "slave", virtual: "virtual slave" };
const HISTORY_S = 5.0;
const BACKGROUND = "#1b222c";  // console.css --panel: the canvas is opaque
// The traces are 1 px wide: the 2d context strokes a path of width 1 or less as a hairline, several times
// cheaper than a wider stroke (the target stands out by its dashes and by being drawn last, on top).
const TRACE_WIDTH_PX = 1;

const CURSOR_COLOR = COLORS.target, CURSOR_WIDTH_PX = 3;  // the pad's cursor, CSS px

let canvas = null, ctx = null, config = null, view = null, history = [], queued = false;
let cursor = null, cursorCtx = null, cursorU = null, cursorDpr = 1, cursorQueued = false;
const frame = typeof requestAnimationFrame === "function" ? requestAnimationFrame : (f) => setTimeout(f, 16);
const nowS = () => performance.now() / 1e3;

// x.toFixed(digits) without the sign of a value that rounds to zero: -0.3 µm reads "0 µm", not "-0 µm".
function fixed(x, digits) { const s = x.toFixed(digits); return /^-0(\.0*)?$/.test(s) ? s.slice(1) : s; }
function um(x) { return x === null || x === undefined ? "–" : fixed(x * 1e6, 0) + " µm"; }
function ms(x) { return x === null || x === undefined ? "–" : fixed(x * 1e3, 0) + " ms"; }
function newton(x) { return x === null || x === undefined ? "–" : fixed(x, 2) + " N"; }
function mmText(x, digits = 2) { return x === null || x === undefined ? "–" : fixed(x * 1e3, digits) + " mm"; }

function queue() {
  if (!queued && ctx !== null) { queued = true; frame(draw); }
}

function queueCursor() {
  if (!cursorQueued && cursorCtx !== null) { cursorQueued = true; frame(drawCursor); }
}

function drawCursor() {
  cursorQueued = false;
  cursorCtx.clearRect(0, 0, cursor.width, cursor.height);
  if (cursorU === null) return;
  const w = CURSOR_WIDTH_PX * cursorDpr;
  cursorCtx.fillStyle = CURSOR_COLOR;
  cursorCtx.fillRect(Math.round(Math.min(1, Math.max(0, cursorU)) * cursor.width - w / 2), 0, w, cursor.height);
}

function drawMessage(m) {
  if (m.type === "init") {
    canvas = m.canvas; ctx = canvas.getContext("2d", { alpha: false }); config = m.config;  // opaque: no blending
    cursor = m.cursor; cursorCtx = cursor.getContext("2d");  // transparent: the pad shows through
    queue();
  } else if (m.type === "target") {
    cursorU = m.u;
    queueCursor();
  } else if (m.type === "pad") {
    cursorDpr = m.dpr;  // a canvas's size is its pixels: the pad's CSS size times the display's ratio
    const w = Math.max(1, Math.round(m.width * m.dpr)), h = Math.max(1, Math.round(m.height * m.dpr));
    if (cursor.width !== w || cursor.height !== h) { cursor.width = w; cursor.height = h; }  // a resize clears it
    queueCursor();
  } else if (m.type === "view") {
    view = m;
    const t = nowS();
    history.push({ t, v: m.values });
    while (history.length && history[0].t < t - HISTORY_S) history.shift();
    queue();
  }
}

// The chart's layout (canvas px) and what of it never changes: the background, the grid's lines (at fixed
// heights: the position scale moves under them), the axes' and bars' labels, the legend, the track. Drawn once
// into a layer of its own where the browser has OffscreenCanvas, copied under each frame's moving parts.
const TOP = 24, BOTTOM = 220, LEFT = 60, LEGEND_W = 190, TRACK_Y = 262, FORCE_Y = 320;
const KEYS = ["target", "master", "slave_arrived", "slave", "virtual"];
const FONT = "13px system-ui, sans-serif";
let still = null;  // the layer, or null: drawn into each frame instead

function drawStill(c, W, H) {
  const right = W - LEGEND_W;
  c.fillStyle = BACKGROUND; c.fillRect(0, 0, W, H);
  c.font = FONT;
  c.strokeStyle = "#2d3743"; c.lineWidth = 1;
  for (let i = 0; i <= 4; i++) {
    const y = BOTTOM - (BOTTOM - TOP) * i / 4;
    c.beginPath(); c.moveTo(LEFT, y); c.lineTo(right, y); c.stroke();
  }
  c.fillStyle = "#8b98a5";
  c.fillText("position [mm]", 8, 14);
  c.fillText(`−${HISTORY_S} s`, LEFT, BOTTOM + 16); c.fillText("now", right - 24, BOTTOM + 16);
  let ly = TOP + 8;  // legend, outside the data
  for (const k of KEYS) {
    c.fillStyle = COLORS[k]; c.fillRect(right + 14, ly - 8, 14, 4);
    c.fillStyle = "#e6edf3"; c.fillText(LABELS[k], right + 34, ly - 2);
    ly += 20;
  }
  c.strokeStyle = "#3d4753"; c.lineWidth = 6;  // the track at the pad's scale
  c.beginPath(); c.moveTo(LEFT, TRACK_Y); c.lineTo(right, TRACK_Y); c.stroke();
  c.fillStyle = "#8b98a5";
  c.fillText(mmText(config.soft_min_m, 0), LEFT - 10, TRACK_Y + 30);
  c.fillText(mmText(config.soft_max_m, 0), right - 30, TRACK_Y + 30);
  ["force at the slave (environment)", "force rendered to you"].forEach((label, i) => {
    const y = FORCE_Y + i * 30;
    c.fillStyle = "#2d3743"; c.fillRect(LEFT + 250, y, 300, 18);
    c.fillStyle = "#e6edf3"; c.fillText(label, LEFT, y + 14);
  });
}

function makeStill(W, H) {
  if (typeof OffscreenCanvas !== "function") return null;
  const layer = new OffscreenCanvas(W, H), c = layer.getContext("2d", { alpha: false });
  if (!c) return null;
  drawStill(c, W, H);
  return layer;
}

function draw() {
  queued = false;
  const W = canvas.width, H = canvas.height;
  if (config === null) { ctx.fillStyle = BACKGROUND; ctx.fillRect(0, 0, W, H); return; }
  if (still === null) still = makeStill(W, H);
  if (still !== null) ctx.drawImage(still, 0, 0); else drawStill(ctx, W, H);
  ctx.font = FONT;
  const v = view ? view.values : {};
  // strip chart: the last HISTORY_S seconds
  const top = TOP, bottom = BOTTOM, left = LEFT, right = W - LEGEND_W;
  const tNow = nowS();
  let lo = Infinity, hi = -Infinity;
  for (const h of history) for (const k of KEYS) { const x = h.v[k]; if (x !== null && x !== undefined) { lo = Math.min(lo, x); hi = Math.max(hi, x); } }
  if (v.wall !== null && v.wall !== undefined && isFinite(lo)) { hi = Math.max(hi, v.wall); lo = Math.min(lo, v.wall); }
  if (!isFinite(lo)) { lo = config.soft_min_m; hi = config.soft_max_m; }
  const span = Math.max(hi - lo, 0.005), mid = (hi + lo) / 2;
  lo = mid - 0.55 * span; hi = mid + 0.55 * span;
  const yOf = (x) => bottom - (x - lo) / (hi - lo) * (bottom - top);
  const xOfT = (t) => right - (tNow - t) / HISTORY_S * (right - left);
  ctx.fillStyle = "#8b98a5";
  for (let i = 0; i <= 4; i++) {  // the scale's numbers, at the grid's lines
    const x = lo + (hi - lo) * i / 4;
    ctx.fillText(fixed(x * 1e3, 1), 8, yOf(x) + 4);
  }
  if (v.wall !== null && v.wall !== undefined) {
    ctx.fillStyle = "rgba(139,152,165,0.18)";
    const yw = yOf(v.wall);
    ctx.fillRect(left, top, right - left, Math.max(0, yw - top));
    ctx.fillStyle = "#8b98a5"; ctx.fillText("wall", right - 34, Math.max(top + 12, yw - 4));
  }
  for (const k of [...KEYS.slice(1), "target"]) {  // the target last, dashed, on top
    ctx.strokeStyle = COLORS[k]; ctx.lineWidth = TRACE_WIDTH_PX;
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
  // the track: the wall and each position at the pad's scale
  const ty = TRACK_Y, tl = left, tr = right;
  const xOf = (x) => tl + (x - config.soft_min_m) / (config.soft_max_m - config.soft_min_m) * (tr - tl);
  if (v.wall !== null && v.wall !== undefined) {
    ctx.fillStyle = "rgba(139,152,165,0.35)"; ctx.fillRect(xOf(v.wall), ty - 18, tr - xOf(v.wall), 36);
  }
  for (const k of KEYS) {
    const x = v[k];
    if (x === null || x === undefined) continue;
    ctx.fillStyle = COLORS[k];
    ctx.beginPath(); ctx.arc(xOf(x), ty, k === "target" ? 8 : 6, 0, 2 * Math.PI); ctx.fill();
  }
  // force bars and numbers
  const fy = FORCE_Y, fmax = Math.max(config.force_scale_n, Math.abs(v.force_env || 0), Math.abs(v.force_rendered || 0));
  [[v.force_env, "#3fb950"], [v.force_rendered, "#58a6ff"]].forEach(([f, color], i) => {
    const y = fy + i * 30;
    if (f !== null && f !== undefined) { ctx.fillStyle = color; ctx.fillRect(left + 250, y, 300 * Math.min(1, Math.abs(f) / fmax), 18); }
    ctx.fillStyle = "#e6edf3"; ctx.fillText(newton(f), left + 560, y + 14);
  });
  ctx.fillStyle = "#e6edf3";
  const nums = [`delay forward ${ms(v.delay_forward)}`, `backward ${ms(v.delay_backward)}`,
                `model-following error ${um(v.model_following_error)}`, `tracking error ${um(v.tracking_error)}`];
  ctx.fillText(nums.join("   ·   "), left, fy + 84);
}

if (typeof WorkerGlobalScope !== "undefined" && self instanceof WorkerGlobalScope) {
  self.onmessage = (e) => drawMessage(e.data);
} else {
  self.teleopDraw = drawMessage;  // the page's own thread draws (no OffscreenCanvas)
}
})();
