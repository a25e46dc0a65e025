// The participant's page: talks to the JSON API, draws drives on canvases.
"use strict";

const TOKEN_KEY = "richpref-study-token";
const STEP_MS = 700;          // one time step of a drive (0.2 s of simulated time), slowed down
const COLORS = { you: "#1f77b4", other: "#7f7f7f" };
let meta = null;
let current = null;           // the state the server last sent
let animation = { start: 0, paused: false, pausedAt: 0, frame: null };

const $ = (id) => document.getElementById(id);

function showError(message) {
  const box = $("error");
  box.textContent = message;
  box.hidden = !message;
}

async function api(path, body) {
  const headers = { "Content-Type": "application/json" };
  const token = localStorage.getItem(TOKEN_KEY);
  if (token) headers["X-Participant-Token"] = token;
  const response = await fetch(path, {
    method: body === undefined ? "GET" : "POST",
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const data = await response.json().catch(() => ({}));
  if (!response.ok) {
    const detail = typeof data.detail === "string" ? data.detail : JSON.stringify(data.detail);
    const error = new Error(detail || response.statusText);
    error.status = response.status;
    throw error;
  }
  return data;
}

function show(section) {
  for (const id of ["consent", "query", "post", "done"]) $(id).hidden = id !== section;
}

// ---------------------------------------------------------------- drawing
function layout(canvas, paths) {
  const w = meta.world;
  const xs = [w.fences[0] - 0.05, w.fences[1] + 0.05];
  const ys = paths.flatMap((p) => p.map((s) => s[1]));
  const lo = Math.min(...ys) - 0.15, hi = Math.max(...ys) + 0.15;
  const scale = Math.min(canvas.width / (xs[1] - xs[0]), canvas.height / (hi - lo));
  const cx = (xs[0] + xs[1]) / 2, cy = (lo + hi) / 2;
  return {
    scale,
    px: (x) => canvas.width / 2 + (x - cx) * scale,
    py: (y) => canvas.height / 2 - (y - cy) * scale,
  };
}

function drawRoad(ctx, canvas, view) {
  const w = meta.world;
  ctx.fillStyle = "#5d8a4a";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  const left = view.px(-w.road_half_width), right = view.px(w.road_half_width);
  ctx.fillStyle = "#9a9a9a";
  ctx.fillRect(left, 0, right - left, canvas.height);
  ctx.strokeStyle = "white";
  ctx.lineWidth = 2;
  for (let k = 0; k <= w.lane_centers.length; k++) {
    const x = view.px(-w.road_half_width + k * w.lane_width);
    ctx.setLineDash(k === 0 || k === w.lane_centers.length ? [] : [12, 10]);
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, canvas.height); ctx.stroke();
  }
  ctx.setLineDash([]);
  ctx.strokeStyle = "#8c564b";
  ctx.lineWidth = 4;
  for (const fence of w.fences) {
    const x = view.px(fence);
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, canvas.height); ctx.stroke();
  }
}

function drawPath(ctx, view, path, color) {
  ctx.strokeStyle = color;
  ctx.globalAlpha = 0.7;
  ctx.lineWidth = 3;
  ctx.setLineDash([5, 4]);
  ctx.beginPath();
  path.forEach((s, i) => (i ? ctx.lineTo(view.px(s[0]), view.py(s[1])) : ctx.moveTo(view.px(s[0]), view.py(s[1]))));
  ctx.stroke();
  ctx.setLineDash([]);
  ctx.globalAlpha = 1;
}

function drawCar(ctx, view, state, color, alpha = 1) {
  const w = meta.world;
  ctx.save();
  ctx.globalAlpha = alpha;
  ctx.translate(view.px(state[0]), view.py(state[1]));
  ctx.rotate(-state[2]);
  ctx.fillStyle = color;
  const L = w.car_length * view.scale, W = w.car_width * view.scale;
  ctx.fillRect(-L / 2, -W / 2, L, W);
  ctx.fillStyle = "rgba(255,255,255,0.8)";
  ctx.fillRect(L / 2 - L * 0.25, -W / 2 + 2, L * 0.18, W - 4);  // windscreen: the front
  ctx.restore();
}

function at(path, t) {
  const k = Math.max(0, Math.min(Math.floor(t), path.length - 1));
  const next = Math.min(k + 1, path.length - 1);
  const f = Math.min(1, t - k);
  return path[k].map((v, i) => v + (path[next][i] - v) * f);
}

function drawScene(t) {
  const scene = current && (current.query || current.item);
  if (!scene) return;
  for (const side of ["left", "right"]) {
    const canvas = $(`canvas-${side}`);
    const ctx = canvas.getContext("2d");
    const view = layout(canvas, [scene.left, scene.right, scene.other]);
    drawRoad(ctx, canvas, view);
    drawPath(ctx, view, scene.other, COLORS.other);
    drawPath(ctx, view, scene[side], COLORS.you);
    const last = scene[side].length - 1;
    drawCar(ctx, view, scene[side][last], COLORS.you, 0.3);  // where this drive ends
    drawCar(ctx, view, scene.other[last], COLORS.other, 0.3);
    drawCar(ctx, view, at(scene.other, t), COLORS.other);
    drawCar(ctx, view, at(scene[side], t), COLORS.you);
  }
}

function tick(now) {
  const scene = current && (current.query || current.item);
  if (!scene) return;
  const steps = scene.left.length - 1;
  // A frame's timestamp may precede the performance.now() of the replay that scheduled it.
  const t = Math.max(0, animation.paused ? animation.pausedAt : (now - animation.start) / STEP_MS);
  drawScene(Math.min(t, steps));
  if (!animation.paused && t < steps + 1.5) animation.frame = requestAnimationFrame(tick);
}

function replay() {
  cancelAnimationFrame(animation.frame);
  animation = { start: performance.now(), paused: false, pausedAt: 0, frame: null };
  $("play").textContent = "Pause";
  animation.frame = requestAnimationFrame(tick);
}

function togglePause() {
  const now = performance.now();
  if (animation.paused) {
    animation.start = now - animation.pausedAt * STEP_MS;
    animation.paused = false;
    $("play").textContent = "Pause";
    animation.frame = requestAnimationFrame(tick);
  } else {
    animation.pausedAt = (now - animation.start) / STEP_MS;
    animation.paused = true;
    $("play").textContent = "Play";
    cancelAnimationFrame(animation.frame);
  }
}

// ---------------------------------------------------------------- forms
function likertTable(prefix, items, caption) {
  const head = Array.from({ length: meta.likert_points }, (_, i) => `<th>${i + 1}</th>`).join("");
  const rows = items.map((text, q) => {
    const cells = Array.from({ length: meta.likert_points }, (_, i) =>
      `<td><input type="radio" name="${prefix}-${q}" value="${i + 1}" aria-label="${i + 1}"></td>`).join("");
    return `<tr><td class="item">${text}</td>${cells}</tr>`;
  }).join("");
  return `<table class="likert"><caption>${caption}</caption><thead><tr><th></th>${head}</tr></thead><tbody>${rows}</tbody></table>`;
}

function picked(name) {
  const input = document.querySelector(`input[name="${name}"]:checked`);
  return input ? input.value : null;
}

function ratingsOf(prefix, count) {
  const values = Array.from({ length: count }, (_, q) => picked(`${prefix}-${q}`));
  return values.every((v) => v !== null) ? values.map(Number) : null;
}

function queryComplete() {
  if (!current) return false;
  if (!picked("choice")) return false;
  if (current.phase === "training" && current.block === "rich") return picked("feature") !== null;
  if (current.phase === "validation") {
    const n = meta.validation_items.length;
    return ratingsOf("left", n) !== null && ratingsOf("right", n) !== null;
  }
  return true;
}

function render(state) {
  current = state;
  showError("");
  if (state.phase === "training" || state.phase === "validation") {
    show("query");
    for (const input of document.querySelectorAll("#query input")) input.checked = false;
    const training = state.phase === "training";
    $("feature-set").hidden = !(training && state.block === "rich");
    $("ratings").hidden = training;
    if (training) {
      const kind = state.block === "rich" ? "Rich questions" : "Comparison questions";
      $("query-title").textContent = `Block ${state.block_number} of 2 (${kind}): question ${state.position + 1} of ${state.total}`;
      $("progress").textContent = `block ${state.block_number} of 2`;
      $("choice-set").querySelector("legend").textContent = "Which drive do you prefer?";
    } else {
      $("query-title").textContent = `What the car learned: situation ${state.position + 1} of ${state.total}`;
      $("progress").textContent = "validation";
      $("choice-set").querySelector("legend").textContent = "Which of these two drives do you prefer?";
      const items = meta.validation_items;
      $("ratings").innerHTML =
        likertTable("left", items.map((t) => t.replace("trajectory X", "the left drive").replace("Trajectory X", "The left drive")), "The left drive (1 = strongly disagree, 7 = strongly agree)") +
        likertTable("right", items.map((t) => t.replace("trajectory X", "the right drive").replace("Trajectory X", "The right drive")), "The right drive");
    }
    $("submit-query").disabled = true;
    replay();
  } else if (state.phase === "post") {
    show("post");
    $("progress").textContent = "last questions";
    $("post-items").innerHTML = likertTable("post", state.items, "");
    $("submit-post").disabled = true;
  } else if (state.phase === "done") {
    show("done");
    $("progress").textContent = "done";
  }
}

async function submit(path, body, button) {
  button.disabled = true;
  try {
    render(await api(path, body));
  } catch (error) {
    showError(`Your answer was not saved: ${error.message}`);
    if (error.status === 409) render(await api("/api/state"));
    else button.disabled = false;
  }
}

function submitQuery() {
  const button = $("submit-query");
  if (current.phase === "training") {
    const body = { block: current.block, position: current.position, choice: picked("choice") };
    if (current.block === "rich") body.feature = picked("feature");
    submit("/api/answer", body, button);
  } else {
    const n = meta.validation_items.length;
    submit("/api/validation", {
      position: current.position,
      choice: picked("choice"),
      ratings: { left: ratingsOf("left", n), right: ratingsOf("right", n) },
    }, button);
  }
}

async function start() {
  try {
    const { token } = await api("/api/participants", { consent: true });
    localStorage.setItem(TOKEN_KEY, token);
    render(await api("/api/state"));
  } catch (error) {
    showError(`Could not start: ${error.message}`);
  }
}

async function init() {
  meta = await api("/api/meta");
  $("feature-list").innerHTML = meta.features.map((f) => `<dt>${f.label}</dt><dd>${f.text}</dd>`).join("");
  $("feature-options").innerHTML =
    meta.features.map((f) => `<label><input type="radio" name="feature" value="${f.name}"> ${f.label} <span class="muted">(${f.text})</span></label>`).join("") +
    `<label><input type="radio" name="feature" value="unknown"> I don't know</label>`;
  for (const el of document.querySelectorAll(".n-queries")) el.textContent = meta.queries_per_block;
  for (const el of document.querySelectorAll(".n-validation")) el.textContent = meta.validation_total;
  $("consent-box").addEventListener("change", (e) => ($("start").disabled = !e.target.checked));
  $("start").addEventListener("click", start);
  $("play").addEventListener("click", togglePause);
  $("replay").addEventListener("click", replay);
  $("query").addEventListener("change", () => ($("submit-query").disabled = !queryComplete()));
  $("post").addEventListener("change", () => ($("submit-post").disabled = ratingsOf("post", meta.post_items.length) === null));
  $("submit-query").addEventListener("click", submitQuery);
  $("submit-post").addEventListener("click", () =>
    submit("/api/post", { ratings: ratingsOf("post", meta.post_items.length), comment: $("comment").value }, $("submit-post")));
  if (localStorage.getItem(TOKEN_KEY)) {
    try {
      render(await api("/api/state"));
      return;
    } catch (error) {
      if (error.status !== 404) { showError(error.message); return; }
      localStorage.removeItem(TOKEN_KEY);   // deleted or unknown: start afresh
    }
  }
  show("consent");
}

init().catch((error) => showError(`The study could not load: ${error.message}`));
