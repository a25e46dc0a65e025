// The participant's page: talks to the JSON API, draws drives on canvases (or, for a domain
// other than driving, animates the frames it rendered, from one cached image per trajectory).
// No inline handlers or eval anywhere (the page is served under a Content-Security-Policy).
"use strict";

const TOKEN_KEY = "richpref-study-token";
const OWNER_KEY = "richpref-study-token-owner"; // the external id the stored token belongs to
const EXTERNAL_KEY = "richpref-study-external"; // sessionStorage: the recruitment platform's ids
const ID_PATTERN = /^[A-Za-z0-9_.-]{1,128}$/;    // the server's rule for external ids
const STEP_MS = 700;           // one time step of a drive (0.2 s of simulated time), slowed down
const FRAME_MS = 100;          // one rendered frame of another domain's trajectory (10 fps)
const HOLD_STEPS = 10;         // frames' animations hold the last frame this long, then loop
const RETRY_MS = [800, 1600, 3200]; // back-off before each retry of a failed request
const REDIRECT_S = 4;          // seconds on the done page before going back to the platform
const COLORS = { you: "#1f77b4", other: "#4d4d4d", youTrail: "#aec7e8", otherTrail: "#c8c8c8" };
const NEAR = 3;                // the other car is framed while within this many car lengths
const MIN_ALONG = 4;           // the view shows at least this many car lengths along the road
const MARGIN = 0.4;            // car lengths of room around the framed positions and fences

let meta = null;
let current = null;            // the state the server last sent
let external = null;           // {external_id, external_study, external_session} or null
let view = null;               // how world coordinates map onto both canvases of a scene
let animation = { start: 0, t: 0, playing: false, frame: null };
let redirectTimer = null;

const $ = (id) => document.getElementById(id);
const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

// ---------------------------------------------------------------- messages
function setMessage(id, message) {
  const box = $(id);
  box.textContent = message || "";
  box.hidden = !message;
}

const showError = (message) => setMessage("error", message);
const showNotice = (message) => setMessage("notice", message);

function clearMessages() {
  for (const id of ["error", "notice", "start-error", "query-error", "post-error"]) setMessage(id, "");
}

// ---------------------------------------------------------------- the server
async function api(path, body) {
  const headers = { "Content-Type": "application/json" };
  const token = localStorage.getItem(TOKEN_KEY);
  if (token) headers["X-Participant-Token"] = token;
  let response;
  try {
    response = await fetch(path, {
      method: body === undefined ? "GET" : "POST",
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
    });
  } catch (cause) {
    const error = new Error("the study server could not be reached");
    error.status = 0;          // a network failure
    throw error;
  }
  const data = await response.json().catch(() => ({}));
  if (!response.ok) {
    const detail = typeof data.detail === "string" ? data.detail
      : Array.isArray(data.detail) ? data.detail.map((d) => d.msg || JSON.stringify(d)).join("; ")
      : undefined;
    const error = new Error(detail || response.statusText || `error ${response.status}`);
    error.status = response.status;
    throw error;
  }
  return data;
}

const retryable = (error) => error.status === 0 || error.status >= 500;

// `api` that retries network failures and server errors with back-off; `onRetry(k)` is
// called before the k-th retry. Resending is safe: the server answers a repeated answer with
// the current state and stores nothing twice.
async function apiRetrying(path, body, onRetry) {
  for (let attempt = 0; ; attempt++) {
    try {
      return await api(path, body);
    } catch (error) {
      if (!retryable(error) || attempt >= RETRY_MS.length) throw error;
      if (onRetry) onRetry(attempt + 1);
      await sleep(RETRY_MS[attempt]);
    }
  }
}

function storeToken(token) {
  localStorage.setItem(TOKEN_KEY, token);
  localStorage.setItem(OWNER_KEY, external ? external.external_id : "");
}

function forgetToken() {
  localStorage.removeItem(TOKEN_KEY);
  localStorage.removeItem(OWNER_KEY);
}

// The recruitment platform's ids (Prolific: ?PROLIFIC_PID=...&STUDY_ID=...&SESSION_ID=...),
// from the address or, after a reload without them, from this tab's session storage.
function readExternal() {
  const params = new URLSearchParams(location.search);
  const valid = (value) => (value && ID_PATTERN.test(value) ? value : null);
  const id = valid(params.get("PROLIFIC_PID")) || valid(params.get("participant_id"));
  if (id) {
    const ids = {
      external_id: id,
      external_study: valid(params.get("STUDY_ID")),
      external_session: valid(params.get("SESSION_ID")),
    };
    sessionStorage.setItem(EXTERNAL_KEY, JSON.stringify(ids));
    return ids;
  }
  try {
    const stored = JSON.parse(sessionStorage.getItem(EXTERNAL_KEY));
    if (stored && valid(stored.external_id)) return stored;
  } catch (_) { /* nothing usable stored */ }
  return null;
}

function show(section) {
  for (const id of ["consent", "query", "post", "done", "confirm-withdraw", "withdrawn"]) {
    $(id).hidden = id !== section;
  }
  // Withdrawing is offered on every page of a participant who has started.
  $("withdraw").hidden = !(current && ["training", "validation", "post"].includes(current.phase));
}

// ---------------------------------------------------------------- drawing
// One view for both canvases of a scene (they are compared side by side): it frames the two
// drives of the participant's car, and the other car where it is near them, keeps the
// whole road across (fences included) and a few car lengths along it, and never distorts.
function layout(scene, width, height) {
  const w = meta.world;
  const L = w.car_length;
  const mine = [scene.left, scene.right];
  const near = scene.other.filter((s, t) =>
    mine.some((p) => {
      const q = p[Math.min(t, p.length - 1)];
      return Math.hypot(q[0] - s[0], q[1] - s[1]) < NEAR * L;
    }));
  const points = [...scene.left, ...scene.right, ...near];
  const pad = L / 2 + MARGIN * L;
  let x0 = Math.min(...points.map((s) => s[0])) - pad, x1 = Math.max(...points.map((s) => s[0])) + pad;
  let y0 = Math.min(...points.map((s) => s[1])) - pad, y1 = Math.max(...points.map((s) => s[1])) + pad;
  x0 = Math.min(x0, Math.min(...w.fences) - MARGIN * L);
  x1 = Math.max(x1, Math.max(...w.fences) + MARGIN * L);
  if (y1 - y0 < MIN_ALONG * L) {
    const middle = (y0 + y1) / 2;
    [y0, y1] = [middle - (MIN_ALONG * L) / 2, middle + (MIN_ALONG * L) / 2];
  }
  const scale = Math.min(width / (x1 - x0), height / (y1 - y0));
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  return {
    scale, cx, cy, width, height,
    px: (x) => width / 2 + (x - cx) * scale,
    py: (y) => height / 2 - (y - cy) * scale,
  };
}

// Sizes the canvas's backing store to its displayed size times devicePixelRatio (crisp on
// phones and high-density screens); returns the context, drawing in CSS pixels.
function prepare(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const width = canvas.clientWidth, height = canvas.clientHeight;
  const W = Math.round(width * dpr), H = Math.round(height * dpr);
  if (canvas.width !== W || canvas.height !== H) [canvas.width, canvas.height] = [W, H];
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, width, height, dpr };
}

function drawRoad(ctx, v) {
  const w = meta.world;
  ctx.fillStyle = "#5d8a4a";
  ctx.fillRect(0, 0, v.width, v.height);
  const left = v.px(-w.road_half_width), right = v.px(w.road_half_width);
  ctx.fillStyle = "#9a9a9a";
  ctx.fillRect(left, 0, right - left, v.height);
  ctx.strokeStyle = "white";
  ctx.lineWidth = 2;
  for (let k = 0; k <= w.lane_centers.length; k++) {
    const x = v.px(-w.road_half_width + k * w.lane_width);
    ctx.setLineDash(k === 0 || k === w.lane_centers.length ? [] : [12, 10]);
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, v.height); ctx.stroke();
  }
  ctx.setLineDash([]);
  ctx.strokeStyle = "#8c564b";
  ctx.lineWidth = 4;
  for (const fence of w.fences) {
    const x = v.px(fence);
    ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, v.height); ctx.stroke();
  }
}

function carOutline(ctx, v, state) {
  const w = meta.world;
  ctx.save();
  ctx.translate(v.px(state[0]), v.py(state[1]));
  ctx.rotate(-state[2]);
  const L = w.car_length * v.scale, W = w.car_width * v.scale;
  ctx.strokeRect(-L / 2, -W / 2, L, W);
  ctx.restore();
}

// The path (dashed line) and the trail: a faint outline of the car and a dot at every time
// step, so that where two drives differ is visible without watching the animation.
function drawPath(ctx, v, path, color, trail, width) {
  ctx.strokeStyle = color;
  ctx.globalAlpha = 0.7;
  ctx.lineWidth = 3;
  ctx.setLineDash([5, 4]);
  ctx.beginPath();
  path.forEach((s, i) => (i ? ctx.lineTo(v.px(s[0]), v.py(s[1])) : ctx.moveTo(v.px(s[0]), v.py(s[1]))));
  ctx.stroke();
  ctx.setLineDash([]);
  ctx.globalAlpha = 1;
  ctx.strokeStyle = trail;
  ctx.lineWidth = width;
  for (const s of path) carOutline(ctx, v, s);
  ctx.fillStyle = trail;
  for (const s of path) {
    ctx.beginPath();
    ctx.arc(v.px(s[0]), v.py(s[1]), width + 1.5, 0, 2 * Math.PI);
    ctx.fill();
  }
}

function drawCar(ctx, v, state, color) {
  const w = meta.world;
  ctx.save();
  ctx.translate(v.px(state[0]), v.py(state[1]));
  ctx.rotate(-state[2]);
  ctx.fillStyle = color;
  const L = w.car_length * v.scale, W = w.car_width * v.scale;
  ctx.fillRect(-L / 2, -W / 2, L, W);
  ctx.fillStyle = "rgba(255,255,255,0.8)";
  ctx.fillRect(L / 2 - L * 0.25, -W / 2 + 2, L * 0.18, W - 4);  // windscreen: the front
  ctx.restore();
}

function at(path, t) {
  const k = Math.max(0, Math.min(Math.floor(t), path.length - 1));
  const next = Math.min(k + 1, path.length - 1);
  const f = Math.min(1, t - k);
  return path[k].map((value, i) => value + (path[next][i] - value) * f);
}

const sceneOf = (state) => state && (state.query || state.item);
const stepsOf = (scene) => (scene.frames ? scene.frames.left.count : scene.left.length) - 1;
const stepMsOf = (scene) => (scene && scene.frames ? FRAME_MS : STEP_MS);

// Shows the road's canvases (drives) or the frames' canvases (another domain's) of `scene`.
function showMode(scene) {
  const frames = Boolean(scene && scene.frames);
  for (const side of ["left", "right"]) {
    $(`canvas-${side}`).hidden = frames;
    $(`frames-${side}`).hidden = !frames;
  }
}

// Each trajectory's frames are one image (a sprite: the frames tiled row by row, each with
// the trajectory's trail), fetched once from a URL the browser may cache for good.
const sprites = new Map();     // url -> Image

function spriteImage(url) {
  let image = sprites.get(url);
  if (!image) {
    image = new Image();
    image.addEventListener("load", () => drawScene(animation.t));
    image.src = url;
    sprites.set(url, image);
  }
  return image;
}

function drawFrames(scene, t) {
  const k = Math.max(0, Math.min(Math.floor(t), stepsOf(scene)));
  for (const side of ["left", "right"]) {
    const sprite = scene.frames[side];
    const canvas = $(`frames-${side}`);
    const image = spriteImage(sprite.url);
    if (canvas.width !== sprite.width || canvas.height !== sprite.height) {
      [canvas.width, canvas.height] = [sprite.width, sprite.height];
    }
    const ctx = canvas.getContext("2d");
    if (!image.complete || !image.naturalWidth) {   // still loading: a blank frame for now
      ctx.fillStyle = "#fff";
      ctx.fillRect(0, 0, canvas.width, canvas.height);
      canvas.dataset.frame = "";
      continue;
    }
    const x = (k % sprite.columns) * sprite.width, y = Math.floor(k / sprite.columns) * sprite.height;
    ctx.drawImage(image, x, y, sprite.width, sprite.height, 0, 0, sprite.width, sprite.height);
    canvas.dataset.frame = String(k);
  }
}

function drawScene(t) {
  const scene = sceneOf(current);
  if (!scene || $("query").hidden) return;
  view = null;
  if (scene.frames) { drawFrames(scene, t); return; }
  for (const side of ["left", "right"]) {
    const { ctx, width, height } = prepare($(`canvas-${side}`));
    if (!width || !height) return;
    view = view || layout(scene, width, height);
    drawRoad(ctx, view);
    drawPath(ctx, view, scene.other, COLORS.other, COLORS.otherTrail, 1);
    drawPath(ctx, view, scene[side], COLORS.you, COLORS.youTrail, 2);
    drawCar(ctx, view, at(scene.other, t), COLORS.other);
    drawCar(ctx, view, at(scene[side], t), COLORS.you);
  }
}

// A read-only look at the current view (CSS pixels per world unit, the world point at the
// canvas centre), for debugging and the end-to-end tests.
window.richprefView = () =>
  view && { scale: view.scale, cx: view.cx, cy: view.cy, width: view.width, height: view.height,
            dpr: window.devicePixelRatio || 1 };

function showTime(t) {
  animation.t = t;
  drawScene(t);
  const slider = $("time");
  slider.value = String(t);
  const scene = sceneOf(current);
  $("time-label").textContent = scene && scene.frames
    ? `step ${Math.floor(t)} of ${stepsOf(scene)}`
    : `${(t * meta.world.dt).toFixed(1)} s`;
  // What a screen reader says of the slider: the time it shows, not a bare number.
  const end = !scene || scene.frames ? "" : ` of ${(stepsOf(scene) * meta.world.dt).toFixed(1)} s`;
  slider.setAttribute("aria-valuetext", $("time-label").textContent + end);
}

function tick(now) {
  const scene = sceneOf(current);
  if (!scene || !animation.playing) return;
  const steps = stepsOf(scene);
  // A frame's timestamp may precede the performance.now() of the replay that scheduled it.
  const t = Math.max(0, (now - animation.start) / stepMsOf(scene));
  if (scene.frames && t >= steps) {   // hold the last frame a moment, then loop
    if (t >= steps + HOLD_STEPS) animation.start = now;
    showTime(t >= steps + HOLD_STEPS ? 0 : steps);
    animation.frame = requestAnimationFrame(tick);
    return;
  }
  if (t >= steps) {
    showTime(steps);
    stopPlaying();
    return;
  }
  showTime(t);
  animation.frame = requestAnimationFrame(tick);
}

function playFrom(t) {
  cancelAnimationFrame(animation.frame);
  animation.start = performance.now() - t * stepMsOf(sceneOf(current));
  animation.playing = true;
  $("play").textContent = "Pause";
  showTime(t);
  animation.frame = requestAnimationFrame(tick);
}

function stopPlaying() {
  cancelAnimationFrame(animation.frame);
  animation.playing = false;
  $("play").textContent = "Play";
}

const replay = () => playFrom(0);

// prefers-reduced-motion: reduce: a new item does not play by itself; it shows its last
// moment (a drive's whole path and trail) still, and Play or Replay starts it.
const reducedMotion = window.matchMedia("(prefers-reduced-motion: reduce)");

function showFirst(scene) {
  if (!reducedMotion.matches) { replay(); return; }
  stopPlaying();
  showTime(stepsOf(scene));
}

function togglePause() {
  const scene = sceneOf(current);
  if (animation.playing) stopPlaying();
  else playFrom(scene && animation.t >= stepsOf(scene) ? 0 : animation.t);
}

function scrub() {
  stopPlaying();
  showTime(Number($("time").value));
}

// ---------------------------------------------------------------- text alternatives
// The drawings show the drives' differences by colour and position only; each canvas is an
// image (role="img") whose name says in words what it shows, from the drives themselves.

// Where across the road the world position `x` is: [in words, the lane's short name or
// null]; the short names ("left", "middle", "right") only on a road of three lanes.
function laneOf(x) {
  const w = meta.world;
  if (Math.abs(x) > w.road_half_width) return [`beyond the ${x < 0 ? "left" : "right"} edge of the road`, null];
  const centers = [...w.lane_centers].sort((a, b) => a - b);
  const three = centers.length === 3 ? ["left", "middle", "right"] : null;
  const lane = (k) => (three ? `the ${three[k]} lane` : `lane ${k + 1} from the left`);
  const [first, second] = centers.map((c, k) => [Math.abs(x - c), k]).sort((a, b) => a[0] - b[0]);
  if (!second || first[0] <= 0.25 * w.lane_width) return [`in ${lane(first[1])}`, three && three[first[1]]];
  const [a, b] = [first[1], second[1]].sort((i, j) => i - j);
  return [three ? `between the ${three[a]} and ${three[b]} lanes` : `between lanes ${a + 1} and ${b + 1}`, null];
}

// The blue car's lanes from the start to the end of a drive, in words.
function lanesOf(path) {
  const [[from, a], [to, b]] = [laneOf(path[0][0]), laneOf(path[path.length - 1][0])];
  if (from === to) return `stays ${from}`;
  if (a && b) return `moves from the ${a} to the ${b} lane`;
  return `moves from ${from.replace(/^in /, "")} to ${to.replace(/^in /, "")}`;
}

// Where the world point `a` is against `b` ("1.2 car lengths ahead of and 1.0 lanes left
// of"), or null where they are (nearly) the same.
function relation(a, b) {
  const w = meta.world;
  const along = (a[1] - b[1]) / w.car_length, across = (a[0] - b[0]) / w.lane_width;
  const parts = [];
  if (Math.abs(along) >= 0.05) parts.push(`${Math.abs(along).toFixed(1)} car lengths ${along > 0 ? "ahead of" : "behind"}`);
  if (Math.abs(across) >= 0.05) parts.push(`${Math.abs(across).toFixed(1)} lanes ${across < 0 ? "left" : "right"} of`);
  return parts.length ? parts.join(" and ") : null;
}

function pathLength(path) {
  let length = 0;
  for (let i = 1; i < path.length; i++) {
    length += Math.hypot(path[i][0] - path[i - 1][0], path[i][1] - path[i - 1][1]);
  }
  return length;
}

// One drive of a scene in words: where the blue car goes and ends against the other drive,
// and where the grey car is at that moment.
function describeDrive(scene, side) {
  const w = meta.world;
  const other = side === "left" ? "right" : "left";
  const path = scene[side], end = path[path.length - 1];
  const apart = relation(end, scene[other][scene[other].length - 1]);
  let text = `${side === "left" ? "Left" : "Right"} drive, ${((path.length - 1) * w.dt).toFixed(1)} s: ` +
    `your blue car ${lanesOf(path)} and travels ${(pathLength(path) / w.car_length).toFixed(1)} car lengths; ` +
    `it ends ${apart ? `${apart} its end` : "where it ends"} in the ${other} drive.`;
  if (scene.other && scene.other.length) {
    const grey = scene.other[Math.min(path.length, scene.other.length) - 1];
    const along = (grey[1] - end[1]) / w.car_length;
    text += ` The grey car ends ${Math.abs(along) < 0.05 ? "level with yours"
      : `${Math.abs(along).toFixed(1)} car lengths ${along > 0 ? "ahead" : "behind"}`}, ${laneOf(grey[0])[0]}.`;
  }
  return text;
}

// Names both canvases (and a domain's frame canvases) after the scene they
// show: a driving scene in words, another domain's in general words.
function describeScene(scene) {
  for (const side of ["left", "right"]) {
    const text = meta.world ? describeDrive(scene, side)
      : `${side === "left" ? "Left" : "Right"} trajectory: an animation of the system's own ` +
        `pictures of it, with faint copies of where it moves at other times; compare it with ` +
        `the ${side === "left" ? "right" : "left"} one.`;
    $(`canvas-${side}`).setAttribute("aria-label", text);
    $(`frames-${side}`).setAttribute("aria-label", text);
  }
}

// ---------------------------------------------------------------- forms
// A table of statements, each rated 1..likert_points. A statement is its row's header; each
// answer is a label holding the radio and its number (shown beside the radio on phones,
// where the header row of numbers is hidden: style.css).
function likertTable(prefix, items, caption) {
  const points = meta.likert_points;
  const head = Array.from({ length: points }, (_, i) => `<th scope="col">${i + 1}</th>`).join("");
  const rows = items.map((text, q) => {
    const cells = Array.from({ length: points }, (_, i) =>
      `<td><label class="point"><input type="radio" name="${prefix}-${q}" value="${i + 1}" ` +
      `aria-describedby="${prefix}-${q}-text"><span class="point-number">${i + 1}</span></label></td>`).join("");
    return `<tr><th scope="row" class="item" id="${prefix}-${q}-text">${text}</th>${cells}</tr>`;
  }).join("");
  return `<table class="likert">${caption ? `<caption>${caption}</caption>` : ""}` +
    `<thead><tr><td class="item"></td>${head}</tr></thead><tbody>${rows}</tbody></table>`;
}

function picked(name) {
  const input = document.querySelector(`input[name="${name}"]:checked`);
  return input ? input.value : null;
}

function ratingsOf(prefix, count) {
  const values = Array.from({ length: count }, (_, q) => picked(`${prefix}-${q}`));
  return values.every((v) => v !== null) ? values.map(Number) : null;
}

// Whether a training state's block asks `field` (its kind declares its answer fields).
function asks(state, field) {
  return Boolean(state.kind) && state.kind.fields.includes(field);
}

function queryComplete() {
  if (!current) return false;
  if (!picked("choice")) return false;
  if (current.phase === "training" && asks(current, "feature")) return picked("feature") !== null;
  if (current.phase === "validation") {
    const n = meta.validation_items.length;
    return ratingsOf("left", n) !== null && ratingsOf("right", n) !== null;
  }
  return true;
}

function safeUrl(url) {
  if (!url) return null;
  try {
    const parsed = new URL(url, location.href);
    return parsed.protocol === "https:" || parsed.protocol === "http:" ? parsed.href : null;
  } catch (_) {
    return null;
  }
}

function renderDone(state) {
  show("done");
  $("progress").textContent = "done";
  const completion = state.completion || {};
  $("completion").hidden = !completion.code;
  $("completion-code").textContent = completion.code || "";
  const online = state.online === undefined ? external !== null : Boolean(state.online);
  // Back to the platform only for who came from one (a lab's kiosk stays on this page).
  const url = online ? safeUrl(completion.url) : null;
  $("return").hidden = !url;
  $("close-note").hidden = Boolean(url);
  $("experimenter").hidden = online;
  if (url) {
    $("return-link").href = url;
    let left = REDIRECT_S;
    const count = () => {
      $("redirect-note").textContent = `You will be taken back automatically in ${left} s.`;
      if (left-- <= 0) location.assign(url);
      else redirectTimer = setTimeout(count, 1000);
    };
    count();
  }
}

// Plain text as paragraphs (a blank line between them), escaped.
function paragraphs(text) {
  const escape = (t) => t.replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
  return text.split(/\n\s*\n/).map((p) => `<p>${escape(p.trim())}</p>`).join("");
}

// The protocol's texts on the consent page, and its demonstration notice.
function showProtocol(protocol) {
  const terms = [["purpose", "Why"], ["procedure", "What you do"], ["duration", "How long"],
    ["risks", "Risks"], ["benefits", "Benefits"], ["compensation", "Compensation"],
    ["data", "What we record"], ["retention", "How long we keep it"],
    ["withdrawal", "Your right to withdraw"]];
  $("protocol-terms").innerHTML = terms.map(([key, name]) =>
    `<dt>${name}</dt><dd>${paragraphs(protocol.consent[key])}</dd>`).join("");
  const escape = (t) => t.replace(/[&<>"']/g, (c) => `&#${c.charCodeAt(0)};`);
  $("investigators").innerHTML = protocol.investigators.map((p) =>
    `<li>${escape(p.name)}, ${escape(p.role)}, ${escape(p.affiliation)} (${escape(p.email)})</li>`).join("");
  $("contact-email").textContent = protocol.contact_email;
  $("contact-email").href = `mailto:${protocol.contact_email}`;
  $("ethics-board").textContent = protocol.ethics_board;
  $("protocol-version").textContent = protocol.version;
  $("consent-statement").textContent = protocol.consent.statement;
  $("debrief").innerHTML = paragraphs(protocol.debrief);
  $("demonstration").hidden = !protocol.demonstration;
  document.title = $("site-title").textContent = protocol.title;
}

function renderWithdrawn(state) {
  show("withdrawn");
  $("progress").textContent = "";
  $("withdrawn-note").textContent = state.deleted
    ? "Your answers have been deleted. Thank you for your time."
    : "Your answers will not be used. Thank you for your time.";
  forgetToken();
}

// The withdraw button: a confirmation, then /api/withdraw.
function askWithdraw() {
  stopPlaying();
  const deletes = meta.protocol.on_withdrawal === "delete";
  $("withdraw-effect").textContent = (deletes
    ? "Your answers so far will be deleted, and you will not be asked anything more."
    : "Your answers so far will be kept marked as withdrawn and left out of the results, and " +
      "you will not be asked anything more.") + " You do not need to give a reason.";
  show("confirm-withdraw");
  $("withdraw").hidden = true;
  document.querySelector("#confirm-withdraw h2").focus({ preventScroll: true });
}

async function withdraw() {
  $("withdraw-yes").disabled = true;
  setMessage("withdraw-error", "");
  try {
    render(await apiRetrying("/api/withdraw", { confirm: true }));
  } catch (error) {
    setMessage("withdraw-error", `Could not withdraw: ${error.message}`);
  } finally {
    $("withdraw-yes").disabled = false;
  }
}

// Shows `state`: every call is a new item, which opens at its top.
function render(state) {
  current = state;
  clearTimeout(redirectTimer);
  stopPlaying();
  clearMessages();
  if (state.phase === "training" || state.phase === "validation") {
    show("query");
    for (const input of document.querySelectorAll("#query input[type=radio]")) input.checked = false;
    const training = state.phase === "training";
    const noun = sceneOf(state).frames ? "trajectory" : "drive";
    $("feature-set").hidden = !(training && asks(state, "feature"));
    $("ratings").hidden = training;
    if (training) {
      const kind = state.kind;
      const blocks = state.blocks.length;
      $("query-title").textContent = `Block ${state.block_number} of ${blocks} (${kind.title}): question ${state.position + 1} of ${state.total}`;
      $("progress").textContent = `block ${state.block_number} of ${blocks}`;
      const question = (field) => kind.questions[field].replaceAll("{noun}", noun);
      $("choice-set").querySelector("legend").textContent = question("choice");
      if (asks(state, "feature")) $("feature-set").querySelector("legend").textContent = question("feature");
    } else {
      const learner = meta.world ? "the car" : "the computer";
      $("query-title").textContent = `What ${learner} learned: situation ${state.position + 1} of ${state.total}`;
      $("progress").textContent = "validation";
      $("choice-set").querySelector("legend").textContent = `Which of these two ${noun}s do you prefer?`;
      const items = meta.validation_items;
      const about = (side) => items.map((t) =>
        t.replace("trajectory X", `the ${side} ${noun}`).replace("Trajectory X", `The ${side} ${noun}`));
      $("ratings").innerHTML =
        likertTable("left", about("left"), `The left ${noun} (1 = strongly disagree, 7 = strongly agree)`) +
        likertTable("right", about("right"), `The right ${noun} (1 = strongly disagree, 7 = strongly agree)`);
    }
    showMode(sceneOf(state));
    describeScene(sceneOf(state));
    $("time").max = String(stepsOf(sceneOf(state)));
    $("submit-query").disabled = true;
    showFirst(sceneOf(state));
  } else if (state.phase === "post") {
    show("post");
    $("progress").textContent = "last questions";
    $("post-items").innerHTML = likertTable("post", state.items, "");
    $("submit-post").disabled = true;
  } else if (state.phase === "done") {
    renderDone(state);
  } else if (state.phase === "withdrawn") {
    renderWithdrawn(state);
  }
  window.scrollTo(0, 0);
  const section = state.phase === "training" || state.phase === "validation" ? "query" : state.phase;
  const heading = document.querySelector(`#${section} h2`);
  if (heading) heading.focus({ preventScroll: true });   // for screen readers: the new item
}

// A keyboard user's focus, lost while `button` was disabled, goes back to it.
function keepFocus(button) {
  if (!button.disabled && (!document.activeElement || document.activeElement === document.body)) button.focus();
}

// Sends an answer; errors show beside `button` (in the element `errorId`).
async function submit(path, body, button, errorId) {
  button.disabled = true;
  setMessage(errorId, "");
  let next;
  try {
    next = await apiRetrying(path, body, () =>
      setMessage(errorId, "Your answer was not saved — retrying…"));
  } catch (error) {
    if (error.status === 409) {
      await reloadState("This question was already answered in another tab or window; here is your current question.");
      return;
    }
    const advice = retryable(error) ? " Please check your connection and press the button again." : "";
    setMessage(errorId, `Your answer was not saved: ${error.message.replace(/\.$/, "")}.${advice}`);
    button.disabled = false;
    keepFocus(button);
    return;
  }
  render(next);
}

// Fetches and shows the current item, with `message` above it.
async function reloadState(message) {
  try {
    render(await apiRetrying("/api/state"));
    showNotice(message);
  } catch (error) {
    showError(`${message} It could not be loaded: ${error.message}. Please reload the page.`);
  }
}

function submitQuery() {
  const button = $("submit-query");
  if (current.phase === "training") {
    const body = { block: current.block, position: current.position, choice: picked("choice") };
    if (asks(current, "feature")) body.feature = picked("feature");
    submit("/api/answer", body, button, "query-error");
  } else {
    const n = meta.validation_items.length;
    submit("/api/validation", {
      position: current.position,
      choice: picked("choice"),
      ratings: { left: ratingsOf("left", n), right: ratingsOf("right", n) },
    }, button, "query-error");
  }
}

function submitPost() {
  submit("/api/post", { ratings: ratingsOf("post", current.items.length), comment: $("comment").value },
    $("submit-post"), "post-error");
}

async function start() {
  const button = $("start");
  button.disabled = true;
  setMessage("start-error", "");
  const body = { consent: true };
  if (external) Object.assign(body, external);   // the server links the platform's ids
  // `?status=pilot` (or `test`): the lab's own runs, which the analysis leaves out
  const status = new URLSearchParams(location.search).get("status");
  if (status === "pilot" || status === "test") body.status = status;
  try {
    const { token } = await apiRetrying("/api/participants", body, () =>
      setMessage("start-error", "Could not start yet — retrying…"));
    storeToken(token);
    render(await apiRetrying("/api/state"));
  } catch (error) {
    setMessage("start-error", `Could not start: ${error.message}`);
    button.disabled = !$("consent-box").checked;
    keepFocus(button);
  }
}

function showConsent() {
  current = null;
  view = null;
  clearTimeout(redirectTimer);
  stopPlaying();
  clearMessages();
  $("consent-box").checked = false;
  $("start").disabled = true;
  $("comment").value = "";
  $("progress").textContent = "";
  $("privacy-lab").hidden = external !== null;
  $("privacy-online").hidden = external === null;
  show("consent");
  window.scrollTo(0, 0);
}

// The experimenter's button on the done page: this browser forgets the participant.
function nextParticipant() {
  forgetToken();
  sessionStorage.removeItem(EXTERNAL_KEY);
  external = null;
  showConsent();
}

// `/?new=1` (or `/?new`): a kiosk's start page forgets the last participant.
function kioskReset() {
  const params = new URLSearchParams(location.search);
  if (!params.has("new")) return;
  forgetToken();
  sessionStorage.removeItem(EXTERNAL_KEY);
  params.delete("new");
  const query = params.toString();
  history.replaceState(null, "", location.pathname + (query ? `?${query}` : "") + location.hash);
}

async function init() {
  meta = await api("/api/meta");
  showProtocol(meta.protocol);
  $("feature-list").innerHTML = meta.features.map((f) => `<dt>${f.label}</dt><dd>${f.text}</dd>`).join("");
  $("feature-options").innerHTML =
    meta.features.map((f) => `<label><input type="radio" name="feature" value="${f.name}"> ${f.label} <span class="muted">(${f.text})</span></label>`).join("") +
    `<label><input type="radio" name="feature" value="unknown"> I don't know</label>`;
  if (!meta.world) {   // a domain other than driving: its own frames, in general words
    if (meta.protocol.demonstration) {   // a real protocol has its own title
      document.title = $("site-title").textContent = "Teaching a computer what you want";
    }
    $("intro-driving").hidden = true;
    $("intro-domain").hidden = false;
    $("aspects-title").textContent = "The aspects of a trajectory";
    for (const el of document.querySelectorAll(".drive-word")) el.textContent = "trajectory";
    for (const el of document.querySelectorAll(".learner-word")) el.textContent = "the computer";
  }
  for (const el of document.querySelectorAll(".n-queries")) el.textContent = meta.queries_per_block;
  const counts = ["No", "One", "Two", "Three", "Four", "Five"];
  const blocks = meta.blocks.length;
  for (const el of document.querySelectorAll(".n-blocks")) el.textContent = counts[blocks] || String(blocks);
  for (const el of document.querySelectorAll(".n-validation")) el.textContent = meta.validation_total;
  $("consent-box").addEventListener("change", (e) => ($("start").disabled = !e.target.checked));
  $("start").addEventListener("click", start);
  $("play").addEventListener("click", togglePause);
  $("replay").addEventListener("click", replay);
  $("time").addEventListener("input", scrub);
  $("query").addEventListener("change", () => ($("submit-query").disabled = !queryComplete()));
  $("post").addEventListener("change", () => ($("submit-post").disabled = ratingsOf("post", current.items.length) === null));
  $("submit-query").addEventListener("click", submitQuery);
  $("submit-post").addEventListener("click", submitPost);
  $("next-participant").addEventListener("click", nextParticipant);
  $("withdraw").addEventListener("click", askWithdraw);
  $("withdraw-yes").addEventListener("click", withdraw);
  $("withdraw-no").addEventListener("click", () => render(current));
  window.addEventListener("resize", () => drawScene(animation.t));
  reducedMotion.addEventListener("change", (e) => { if (e.matches) stopPlaying(); });

  kioskReset();
  external = readExternal();
  // A token made for another platform participant (or none) is not this participant's.
  if (external && localStorage.getItem(OWNER_KEY) !== external.external_id) forgetToken();
  if (localStorage.getItem(TOKEN_KEY)) {
    try {
      render(await apiRetrying("/api/state"));
      return;
    } catch (error) {
      if (error.status !== 404) { showError(`The study could not load: ${error.message}`); return; }
      forgetToken();   // deleted or unknown: start afresh (or resume by the platform's id)
    }
  }
  if (external) {
    try {
      const { token } = await apiRetrying("/api/resume", { external_id: external.external_id });
      storeToken(token);
      render(await apiRetrying("/api/state"));
      return;
    } catch (error) {
      if (error.status !== 404) { showError(`The study could not load: ${error.message}`); return; }
      forgetToken();   // not known yet: consent first (the ids go with it)
    }
  }
  showConsent();
}

init().catch((error) => showError(`The study could not load: ${error.message}`));
