// lightscan studio: the page's logic (plain ES module, three.js served from the package).
import * as THREE from "three";
import { OrbitControls } from "three-orbit";

const TOKEN = window.LIGHTSCAN_TOKEN || "";
const $ = (id) => document.getElementById(id);

function url(path, params = {}) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) if (v !== null && v !== undefined) q.set(k, v);
  if (TOKEN) q.set("token", TOKEN);
  const s = q.toString();
  return s ? `${path}?${s}` : path;
}

async function api(path, { method = "GET", body = null, params = {} } = {}) {
  const opts = { method, headers: {} };
  if (TOKEN) opts.headers["X-Lightscan-Token"] = TOKEN;
  if (body !== null) {
    opts.headers["Content-Type"] = "application/json";
    opts.body = JSON.stringify(body);
  }
  const res = await fetch(url(path, params), opts);
  if (!res.ok) {
    let detail = `${res.status}`;
    try { detail = (await res.json()).detail; } catch (e) { /* not JSON */ }
    showError(detail);
    throw new Error(detail);
  }
  return res;
}

function showError(text) {
  const el = $("error");
  el.textContent = text;
  el.style.display = "block";
  clearTimeout(showError.timer);
  showError.timer = setTimeout(() => { el.style.display = "none"; }, 6000);
}

const state = {
  scan: null, info: null, threshold: null, region: null, topRegion: null,
  points: 0, pointsTotal: 0, maskCount: 0, lastJobVersion: -1, lastJobStatus: "",
};

// ------------------------------------------------------------------------------------------- 3D view
const view = (() => {
  const el = $("view3d");
  const renderer = new THREE.WebGLRenderer({ antialias: false, preserveDrawingBuffer: true });
  renderer.setPixelRatio(1);
  renderer.setSize(el.clientWidth, el.clientHeight);
  el.appendChild(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x111111);
  const camera = new THREE.PerspectiveCamera(40, el.clientWidth / el.clientHeight, 1, 10000);
  camera.up.set(0, -1, 0); // image rows grow downward: camera-frame y points down
  const controls = new OrbitControls(camera, renderer.domElement);
  controls.enableDamping = false;
  let cloud = null;
  let frames = 0;
  // Level of detail while the view moves: the points are drawn in a shuffled order, so any prefix is an
  // even sample of the cloud; while rotating, the prefix drawn adapts to keep ~30 frames/s, and the
  // whole cloud is drawn as soon as the view stops. Idle frames are not redrawn.
  const LOD = { adaptive: true, budget: 250000, minPoints: 30000, moving: false, lastMove: 0, dirty: true, lastFrame: 0 };
  controls.addEventListener("start", () => { LOD.moving = true; });
  controls.addEventListener("end", () => { LOD.moving = false; LOD.lastMove = performance.now(); LOD.dirty = true; });
  controls.addEventListener("change", () => { LOD.lastMove = performance.now(); LOD.dirty = true; });

  function shuffleTriples(p) { // Fisher-Yates on xyz triples, a fixed LCG: the same cloud, the same order
    let seed = 12345;
    for (let i = p.length / 3 - 1; i > 0; i--) {
      seed = (seed * 1664525 + 1013904223) >>> 0;
      const j = seed % (i + 1);
      for (let k = 0; k < 3; k++) { const t = p[3 * i + k]; p[3 * i + k] = p[3 * j + k]; p[3 * j + k] = t; }
    }
  }

  function resize() {
    const w = el.clientWidth, h = el.clientHeight;
    renderer.setSize(w, h);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
  window.addEventListener("resize", resize);

  function turbo(t) { // a compact approximation of the turbo colour map
    const r = 0.1357 + t * (4.5974 - t * (42.3277 - t * (130.5887 - t * (150.5666 - t * 58.1375))));
    const g = 0.0914 + t * (2.1856 + t * (4.8052 - t * (14.0195 - t * (4.2109 + t * 2.7747))));
    const b = 0.1067 + t * (12.5925 - t * (60.1097 - t * (109.0745 - t * (88.5066 - t * 26.8183))));
    return [Math.min(Math.max(r, 0), 1), Math.min(Math.max(g, 0), 1), Math.min(Math.max(b, 0), 1)];
  }

  function setPoints(positions, resetView = true) {
    if (cloud) {
      scene.remove(cloud);
      cloud.geometry.dispose();
      cloud.material.dispose();
      cloud = null;
    }
    const n = positions.length / 3;
    LOD.dirty = true;
    if (n === 0) return;
    if (n > LOD.minPoints) shuffleTriples(positions);
    let zmin = Infinity, zmax = -Infinity, cx = 0, cy = 0, cz = 0;
    for (let i = 0; i < n; i++) {
      const z = positions[3 * i + 2];
      if (z < zmin) zmin = z;
      if (z > zmax) zmax = z;
      cx += positions[3 * i]; cy += positions[3 * i + 1]; cz += z;
    }
    cx /= n; cy /= n; cz /= n;
    const colors = new Uint8Array(3 * n);
    const lut = [];
    for (let i = 0; i < 256; i++) lut.push(turbo(i / 255).map((c) => Math.round(255 * c)));
    const span = zmax - zmin || 1;
    for (let i = 0; i < n; i++) {
      const c = lut[Math.round(255 * (positions[3 * i + 2] - zmin) / span)];
      colors[3 * i] = c[0]; colors[3 * i + 1] = c[1]; colors[3 * i + 2] = c[2];
    }
    const geometry = new THREE.BufferGeometry();
    geometry.setAttribute("position", new THREE.BufferAttribute(positions, 3));
    geometry.setAttribute("color", new THREE.BufferAttribute(colors, 3, true));
    geometry.computeBoundingSphere();
    const material = new THREE.PointsMaterial({ size: 1.5, sizeAttenuation: false, vertexColors: true });
    cloud = new THREE.Points(geometry, material);
    scene.add(cloud);
    if (!resetView) return;
    const radius = geometry.boundingSphere.radius || 100;
    controls.target.set(cx, cy, cz);
    camera.position.set(cx, cy, cz - 2.5 * radius); // from the camera's side, looking along +z
    camera.near = Math.max(radius / 100, 0.1);
    camera.far = radius * 20;
    camera.updateProjectionMatrix();
    controls.update();
  }

  function loop(now) {
    requestAnimationFrame(loop);
    controls.update();
    const moving = LOD.moving || now - LOD.lastMove < 150;
    if (!moving && !LOD.dirty && !LOD.partial) { LOD.lastFrame = 0; return; }
    if (cloud) {
      const n = cloud.geometry.attributes.position.count;
      if (moving && LOD.adaptive) {
        if (LOD.lastFrame) { // adapt to the last interval between drawn frames
          const dt = now - LOD.lastFrame;
          if (dt > 40) LOD.budget = Math.max(LOD.minPoints, Math.floor(Math.min(LOD.budget, n) * Math.max(0.1, 33 / dt)));
          else if (dt < 25) LOD.budget = Math.min(n, Math.ceil(Math.min(LOD.budget, n) * 1.15));
        }
        cloud.geometry.setDrawRange(0, Math.min(n, LOD.budget));
      } else {
        cloud.geometry.setDrawRange(0, n);
      }
      LOD.drawn = Math.min(n, cloud.geometry.drawRange.count);
      LOD.partial = LOD.drawn < n; // a decimated frame is followed by a full one once the view stops
    }
    renderer.render(scene, camera);
    LOD.lastFrame = moving ? now : 0;
    LOD.dirty = false;
    frames++;
  }
  requestAnimationFrame(loop);
  return {
    setPoints,
    frames: () => frames,
    drawn: () => LOD.drawn || 0,
    setAdaptive: (on) => { LOD.adaptive = on; LOD.dirty = true; },
    // milliseconds per frame of the whole cloud, drawn `count` times and waited for (for measurements)
    timeFullFrames: (count) => {
      if (!cloud) return null;
      const gl = renderer.getContext();
      const pixel = new Uint8Array(4);
      cloud.geometry.setDrawRange(0, cloud.geometry.attributes.position.count);
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel); // wait for the frames before
      const t0 = performance.now();
      for (let i = 0; i < count; i++) {
        camera.position.applyAxisAngle(camera.up, 0.02);
        camera.lookAt(controls.target);
        renderer.render(scene, camera);
        gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      }
      LOD.dirty = true;
      return (performance.now() - t0) / count;
    },
    cameraPosition: () => camera.position.toArray(),
    canvas: renderer.domElement,
  };
})();

// ------------------------------------------------------------------------------------------- status, jobs
async function loadStatus() {
  const s = await (await api("/api/status")).json();
  const r = s.rig;
  $("rig-status").textContent =
    `${r.kind} rig · camera ${r.camera.width}×${r.camera.height} · projector ${r.projector.width}×${r.projector.height}` +
    ` · calibration: ${s.calibration.in_use}`;
  fillSelect($("scene"), s.scenes.filter((x) => x !== "mesh"));
  fillSelect($("codec"), s.codecs);
  showCalibration(s.calibration.last_run);
  onJob(s.job);
}

function fillSelect(sel, values) {
  if (sel.options.length) return;
  for (const v of values) sel.add(new Option(v, v));
}

function showCalibration(last) {
  if (!last) { $("calibration-status").textContent = "no calibration run yet"; return; }
  const f = last.figures || {};
  const rms = f.reprojection_rms_px;
  $("calibration-status").textContent =
    `last run ${last.name}` + (rms != null ? `: reprojection RMS ${rms.toFixed(3)} px` : "");
}

function onJob(job) {
  const pct = job.total ? (100 * job.done) / job.total : (job.status === "done" ? 100 : 0);
  $("progress-bar").style.width = `${pct}%`;
  let text = job.status === "idle" ? "idle" : `${job.kind} ${job.name}: ${job.status}`;
  if (job.status === "running") text += ` — ${job.stage} ${job.done}/${job.total}`;
  if (job.message) text = job.status === "failed" ? `${text} — ${job.message}` : job.message;
  $("job-status").textContent = text;
  $("job-status").dataset.status = job.status;
  $("scan-button").disabled = job.status === "running";
  $("calibrate-button").disabled = job.status === "running";
  $("mesh-button").disabled = job.status === "running";
  const finished = job.status !== state.lastJobStatus && job.status === "done" && state.lastJobVersion !== -1;
  state.lastJobVersion = job.version;
  state.lastJobStatus = job.status;
  if (finished && job.kind === "scan") {
    refreshScans().then(() => openScan(job.name));
  } else if (finished && job.kind === "calibration") {
    loadCalibrationReport(job.name);
  } else if (finished && job.kind === "mesh" && job.name === state.scan) {
    showMeshLinks(job.name, job.message);
  }
}

function listen() {
  const es = new EventSource(url("/api/events"));
  es.onmessage = (ev) => onJob(JSON.parse(ev.data));
  es.onerror = () => { $("job-status").textContent = "connection lost, retrying…"; };
}

async function loadCalibrationReport(name) {
  const text = await (await api(`/api/calibrations/${encodeURIComponent(name)}/report`)).text();
  $("calibration-report").textContent = text;
  const list = await (await api("/api/calibrations")).json();
  showCalibration(list.calibrations.find((c) => c.name === name) || list.calibrations[0]);
}

// ------------------------------------------------------------------------------------------- scans
async function refreshScans() {
  const data = await (await api("/api/scans")).json();
  const ul = $("scan-list");
  ul.innerHTML = "";
  for (const s of data.scans) {
    const li = document.createElement("li");
    li.textContent = `${s.name} (${s.codec}, ${s.points ?? "?"} points)`;
    li.dataset.name = s.name;
    if (s.name === state.scan) li.className = "current";
    li.onclick = () => openScan(s.name);
    ul.appendChild(li);
  }
  return data.scans;
}

async function openScan(name) {
  const info = await (await api(`/api/scans/${encodeURIComponent(name)}`)).json();
  state.scan = name;
  state.info = info;
  state.region = state.topRegion = null;
  $("mesh-links").textContent = "mesh the cloud for OBJ / STL";
  $("region-text").textContent = "none (drag on the depth map)";
  $("top-region-text").textContent = "none (shift-drag for a step height)";
  $("scan-title").textContent = `— ${name} (${info.codec.name || ""})`;
  const slider = $("threshold");
  slider.min = 0;
  slider.max = Math.ceil(info.contrast_range.max);
  slider.value = Math.min(info.default_threshold, slider.max);
  for (const li of $("scan-list").children) li.className = li.dataset.name === name ? "current" : "";
  await applyThreshold(true);
}

function thresholdValue() { return Number($("threshold").value); }

async function applyThreshold(withPoints) {
  if (!state.scan) return;
  const t = thresholdValue();
  state.threshold = t;
  $("threshold-value").textContent = t.toFixed(1);
  const base = `/api/scans/${encodeURIComponent(state.scan)}`;
  const mask = await (await api(`${base}/mask`, { params: { threshold: t } })).json();
  if (state.threshold !== t) return; // a newer value is on its way
  state.maskCount = mask.count;
  $("mask-count").textContent = mask.count.toLocaleString("en");
  $("mask-count").dataset.count = mask.count;
  $("mask").src = url(`${base}/mask.png`, { threshold: t });
  $("map-depth").src = url(`${base}/maps/depth.png`, { threshold: t });
  $("map-projector_u").src = url(`${base}/maps/projector_u.png`, { threshold: t });
  $("map-contrast").src = url(`${base}/maps/contrast.png`);
  $("export-ply").href = url(`${base}/export/ply`, { threshold: t });
  $("export-xyz").href = url(`${base}/export/xyz`, { threshold: t });
  $("export-report").href = url(`${base}/export/report`, { threshold: t });
  if (withPoints) await loadPoints();
}

async function loadPoints(resetView = false) {
  const t = state.threshold;
  const res = await api(`/api/scans/${encodeURIComponent(state.scan)}/points`, { params: { threshold: t } });
  const buf = await res.arrayBuffer();
  if (state.threshold !== t) return;
  const positions = new Float32Array(buf);
  view.setPoints(positions, resetView || state.viewScan !== state.scan);
  state.viewScan = state.scan;
  state.points = positions.length / 3;
  state.pointsTotal = Number(res.headers.get("X-Point-Total"));
  const dec = state.points < state.pointsTotal ? ` (decimated from ${state.pointsTotal.toLocaleString("en")})` : "";
  $("points-info").textContent = `— ${state.points.toLocaleString("en")} points${dec}`;
  $("points-info").dataset.points = state.points;
}

let sliderTimer = null, pointsTimer = null;
$("threshold").addEventListener("input", () => {
  $("threshold-value").textContent = thresholdValue().toFixed(1);
  clearTimeout(sliderTimer);
  sliderTimer = setTimeout(() => applyThreshold(false), 60);
  clearTimeout(pointsTimer);
  pointsTimer = setTimeout(() => loadPoints(), 400);
});

// ------------------------------------------------------------------------------------------- region picking
(() => {
  const img = $("map-depth");
  let start = null;
  function pixel(ev) {
    const rect = img.getBoundingClientRect();
    const sx = img.naturalWidth / rect.width, sy = img.naturalHeight / rect.height;
    const h = state.info ? state.info.image.height : img.naturalHeight; // the scale bar strip is below
    return {
      u: Math.max(0, Math.min(img.naturalWidth - 1, Math.round((ev.clientX - rect.left) * sx))),
      v: Math.max(0, Math.min(h - 1, Math.round((ev.clientY - rect.top) * sy))),
      x: ev.clientX, y: ev.clientY,
    };
  }
  img.addEventListener("dragstart", (ev) => ev.preventDefault());
  img.addEventListener("mousedown", (ev) => { start = pixel(ev); start.shift = ev.shiftKey; });
  const box = $("region-box");
  window.addEventListener("mousemove", (ev) => {
    if (!start) return;
    box.style.display = "block";
    box.style.left = `${Math.min(start.x, ev.clientX) + window.scrollX}px`;
    box.style.top = `${Math.min(start.y, ev.clientY) + window.scrollY}px`;
    box.style.width = `${Math.abs(ev.clientX - start.x)}px`;
    box.style.height = `${Math.abs(ev.clientY - start.y)}px`;
  });
  window.addEventListener("mouseup", (ev) => {
    if (!start) return;
    const end = pixel(ev);
    const region = {
      u_min: Math.min(start.u, end.u), v_min: Math.min(start.v, end.v),
      u_max: Math.max(start.u, end.u), v_max: Math.max(start.v, end.v),
    };
    const text = `u ${region.u_min}–${region.u_max}, v ${region.v_min}–${region.v_max} px`;
    if (start.shift) { state.topRegion = region; $("top-region-text").textContent = text; }
    else { state.region = region; $("region-text").textContent = text; }
    start = null;
    box.style.display = "none";
  });
})();

async function measure(kind) {
  if (!state.scan || !state.region) { showError("region: expected a region dragged on the depth map, got none"); return; }
  const body = { kind, region: state.region, threshold: state.threshold };
  if (kind === "step_height") body.top_region = state.topRegion;
  const r = await (await api(`/api/scans/${encodeURIComponent(state.scan)}/measure`, { method: "POST", body })).json();
  let text;
  if (kind === "step_height") {
    text = `step height ${r.value_mm.toFixed(4)} ± ${r.uncertainty_mm.toFixed(4)} mm\n` +
      `base plane: ${r.base.n_points} points, RMS ${r.base.rms_mm.toFixed(4)} mm\n` +
      `top plane: ${r.top.n_points} points, RMS ${r.top.rms_mm.toFixed(4)} mm`;
  } else {
    text = `${kind} fit: ${r.n_points} points, RMS ${r.rms_mm.toFixed(4)} mm\n`;
    if (kind === "sphere") text += `radius ${r.radius_mm.toFixed(4)} mm, centre ${r.centre_mm.map((x) => x.toFixed(2)).join(", ")} mm\n`;
    for (const [k, v] of Object.entries(r.parameters)) text += `${k} = ${Number(v).toFixed(6)}\n`;
  }
  $("measure-result").textContent = text;
  $("measure-result").dataset.kind = kind;
}
$("fit-plane").onclick = () => measure("plane");
$("fit-sphere").onclick = () => measure("sphere");
$("fit-step").onclick = () => measure("step_height");

// ------------------------------------------------------------------------------------------- buttons
function showMeshLinks(name, text) {
  const base = `/api/scans/${encodeURIComponent(name)}/export`;
  const el = $("mesh-links");
  el.innerHTML = "";
  for (const [fmt, label] of [["obj", "OBJ"], ["stl", "STL"], ["mesh_ply", "mesh PLY"]]) {
    const a = document.createElement("a");
    a.href = url(`${base}/${fmt}`);
    a.download = "";
    a.id = `export-${fmt}`;
    a.textContent = label;
    el.append(a, " · ");
  }
  el.append(text || "");
}
$("mesh-button").onclick = async () => {
  if (!state.scan) { showError("scan: expected a scan to mesh, got none (open or make one)"); return; }
  const body = { threshold: state.threshold };
  onJob(await (await api(`/api/scans/${encodeURIComponent(state.scan)}/mesh`, { method: "POST", body })).json());
};
$("mesh-file").onchange = async () => {
  const file = $("mesh-file").files[0];
  if (!file) return;
  const form = new FormData();
  form.append("file", file);
  const headers = TOKEN ? { "X-Lightscan-Token": TOKEN } : {};
  const res = await fetch(url("/api/uploads"), { method: "POST", body: form, headers });
  const data = await res.json();
  if (!res.ok) { showError(data.detail); return; }
  state.mesh = data.name;
  const sel = $("scene");
  if (![...sel.options].some((o) => o.value === "mesh")) sel.add(new Option("mesh (uploaded)", "mesh"));
  sel.value = "mesh";
};
$("scan-button").onclick = async () => {
  const body = { scene: $("scene").value, codec: $("codec").value };
  if (body.scene === "mesh") body.mesh = state.mesh;
  const name = $("scan-name").value.trim();
  if (name) body.name = name;
  const job = await (await api("/api/scans", { method: "POST", body })).json();
  onJob(job);
};
$("calibrate-button").onclick = async () => {
  const job = await (await api("/api/calibrations", { method: "POST", body: { n_views: Number($("cal-views").value) } })).json();
  onJob(job);
};
function refreshLive() {
  const scene = $("scene").value === "mesh" ? "sphere" : $("scene").value; // the live view renders the built-in scenes
  $("live").src = url("/api/camera.png", { scene, t: Date.now() });
}
$("live-refresh").onclick = refreshLive;
setInterval(() => { if ($("live-auto").checked) refreshLive(); }, 1500);

// for scripts and tests: the view's frame counter and camera, the loaded state
window.studio = { view, state, openScan, loadPoints };

await loadStatus();
refreshLive();
const scans = await refreshScans();
if (scans.length) await openScan(scans[0].name);
listen();
