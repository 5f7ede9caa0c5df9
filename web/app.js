// The dashboard's behaviour: tabs, models, calibration diagnostics, the pose, the live stream.
// Talks only to the public API (fetch + the /v1/stream WebSocket); charts by uPlot, no CDN.
"use strict";

const $ = (sel) => document.querySelector(sel);
const fmt = (v, d = 3) => (v == null || !Number.isFinite(Number(v)) ? "–" : Number(v).toFixed(d));
const esc = (s) => String(s).replace(/[&<>"]/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;" })[c]);
const BLUE = "#3b7ddd", RED = "#d9534f", GREEN = "#2ecc71", YELLOW = "#f1c40f";

// ---- API access: problem+json details are shown as they are, never a stack trace.
// The token (when the service needs one) is kept in this browser only.
const tokenInput = $("#api-token");
tokenInput.value = localStorage.getItem("weldvision-token") || "";
tokenInput.addEventListener("change", () => {
  localStorage.setItem("weldvision-token", tokenInput.value.trim());
  guarded(() => loadModels());
});
const token = () => tokenInput.value.trim();
const withAuth = (options = {}) =>
  token() ? { ...options, headers: { ...(options.headers || {}), Authorization: `Bearer ${token()}` } } : options;
const wsUrl = (path) => {
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}${path}${token() ? "?token=" + encodeURIComponent(token()) : ""}`;
};
async function blob(path) {
  const r = await fetch(path, withAuth());
  if (!r.ok) throw new Error(`${path}: ${r.status} ${r.statusText}`);
  return r.blob();
}
async function api(path, options) {
  let r;
  try {
    r = await fetch(path, withAuth(options));
  } catch (e) {
    throw new Error(`the service cannot be reached (${e.message})`);
  }
  const type = r.headers.get("content-type") || "";
  const body = type.includes("json") ? await r.json() : await r.text();
  if (!r.ok) {
    const detail = body && body.detail ? body.detail : `${r.status} ${r.statusText}`;
    throw new Error(body && body.code ? `${detail} (${body.code})` : detail);
  }
  return body;
}
function showError(e) {
  const box = $("#error");
  box.textContent = e ? e.message || String(e) : "";
  box.hidden = !e;
}
async function guarded(work) {
  try {
    showError(null);
    return await work();
  } catch (e) {
    showError(e);
  }
}

// ---- Tabs.
const tabs = ["models", "calibrate", "pose", "plane", "robot", "live", "welds"];
function selectTab(name) {
  for (const t of tabs) {
    $(`#tab-${t}`).setAttribute("aria-selected", String(t === name));
    $(`#panel-${t}`).hidden = t !== name;
  }
  if (["pose", "live", "plane", "robot"].includes(name)) refreshModelChoices();
  if (name === "live") guarded(refreshSessions);
  if (name === "welds") guarded(() => loadWelds()); // welds.js
}
for (const t of tabs) $(`#tab-${t}`).addEventListener("click", () => selectTab(t));

// ---- Camera geometry in the page: OpenCV's projection with distortion (k1 k2 p1 p2 k3 [k4 k5 k6]).
function project(K, dist, p) {
  if (p[2] <= 0) return null;
  const x = p[0] / p[2], y = p[1] / p[2];
  const [k1 = 0, k2 = 0, p1 = 0, p2 = 0, k3 = 0, k4 = 0, k5 = 0, k6 = 0] = dist || [];
  const r2 = x * x + y * y;
  const radial = (1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 * r2 * r2) / (1 + k4 * r2 + k5 * r2 * r2 + k6 * r2 * r2 * r2);
  const xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x);
  const yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y;
  return [K[0][0] * xd + K[0][1] * yd + K[0][2], K[1][1] * yd + K[1][2]];
}
const apply = (R, t, p) => [0, 1, 2].map((i) => R[i][0] * p[0] + R[i][1] * p[1] + R[i][2] * p[2] + t[i]);
// Nozzle frame → camera frame: x_C = R_ncᵀ (x_N − t_nc).
function nozzleToCamera(pose, p) {
  const d = [p[0] - pose.t_nc[0], p[1] - pose.t_nc[1], p[2] - pose.t_nc[2]];
  const R = pose.R_nc;
  return [0, 1, 2].map((i) => R[0][i] * d[0] + R[1][i] * d[1] + R[2][i] * d[2]);
}

// ---- Models.
let models = [];
async function loadModels(select) {
  models = await api("/v1/models");
  $("#no-models").hidden = models.length > 0;
  const rows = $("#model-rows");
  rows.innerHTML = models
    .map((m) => `<tr data-id="${esc(m.id)}"><td><button class="link" type="button">${esc(m.name)}</button></td><td class="num">${m.revision}</td><td class="num">${fmt(m.rms_px)}</td></tr>`)
    .join("");
  rows.querySelectorAll("tr").forEach((tr) =>
    tr.querySelector("button").addEventListener("click", () => guarded(() => showModel(tr.dataset.id))),
  );
  const pick = select || (models[0] && models[0].id);
  if (pick) await showModel(pick);
  else $("#model-detail").innerHTML = "<p>Pick a model to see its calibration.</p>";
}
function refreshModelChoices() {
  for (const id of ["#pose-model", "#live-model", "#plane-model", "#robot-model"]) {
    const sel = $(id), keep = sel.value;
    sel.innerHTML = models.map((m) => `<option value="${esc(m.id)}">${esc(m.name)} (rev ${m.revision})</option>`).join("");
    if (keep && models.some((m) => m.id === keep)) sel.value = keep;
  }
}
const vec = (v, d = 3) => `(${v.map((x) => fmt(x, d)).join(", ")})`;
async function showModel(id) {
  document.querySelectorAll("#model-rows tr").forEach((tr) => tr.classList.toggle("sel", tr.dataset.id === id));
  const m = await api(`/v1/models/${encodeURIComponent(id)}`);
  const revs = await api(`/v1/models/${encodeURIComponent(id)}/revisions`);
  const p = m.pose, lp = m.laser_plane, sc = m.scale;
  const url = `/v1/models/${encodeURIComponent(m.id)}`;
  $("#model-detail").innerHTML = `
    <h2>${esc(m.name)} <small>revision ${m.revision}, ${esc(m.source)}, ${esc(m.created_at)}</small></h2>
    ${(m.warnings || []).map((w) => `<div class="warn"><b>${esc(w.code)}</b>: ${esc(w.message)}</div>`).join("")}
    <table aria-label="Model ${esc(m.name)}">
      <tr><th>image</th><td>${m.image_size.width} × ${m.image_size.height} px</td></tr>
      <tr><th>f<sub>x</sub>, f<sub>y</sub></th><td>${fmt(m.K[0][0], 2)}${m.std ? " ± " + fmt(m.std.fx, 2) : ""} px, ${fmt(m.K[1][1], 2)}${m.std ? " ± " + fmt(m.std.fy, 2) : ""} px</td></tr>
      <tr><th>c<sub>x</sub>, c<sub>y</sub></th><td>${fmt(m.K[0][2], 2)} px, ${fmt(m.K[1][2], 2)} px</td></tr>
      <tr><th>distortion</th><td><code>${m.dist.map((d) => fmt(d, 5)).join(", ")}</code></td></tr>
      <tr><th>RMS error</th><td>${fmt(m.rms_px)} px</td></tr>
      <tr><th>pose</th><td>${p ? `camera at t<sub>NC</sub> = ${vec(p.t_nc, 2)} mm; Euler ψθφ ${vec(p.euler_deg[0], 2)}° or ${vec(p.euler_deg[1], 2)}°` : "not set (Pose tab)"}</td></tr>
      <tr><th>light plane</th><td>${lp ? `${lp.n ? `n = ${vec(lp.n, 4)}, d = ${fmt(lp.d, 3)} mm (nozzle frame); ` : ""}camera frame n = ${vec(lp.n_c, 4)}, d = ${fmt(lp.d_c, 3)} mm${lp.u ? ` ± ${fmt(lp.u.angle_deg, 3)}°, ± ${fmt(lp.u.d_mm, 3)} mm` : ""}; RMS ${fmt(lp.rms_mm, 4)} mm over ${lp.points} points` : "not calibrated"}</td></tr>
      <tr><th>scale</th><td>${sc ? `F = ${fmt(sc.f_px_per_mm, 4)} px/mm at ${fmt(sc.range_mm, 1)} mm, RMS ${fmt(sc.rms_mm, 3)} mm` : "not taught"}</td></tr>
    </table>
    <p>
      <a href="${url}" download="${esc(m.id)}.json" role="button">Export JSON</a> ·
      <a href="${url}?format=opencv-yaml" download="${esc(m.id)}.yaml" role="button">Export OpenCV YAML</a> ·
      <a href="${url}?format=ros-yaml" download="${esc(m.id)}-ros.yaml" role="button">Export ROS YAML</a>
    </p>
    <h3>Revisions</h3>
    <table aria-label="Revisions"><thead><tr><th class="num">revision</th><th>source</th><th>created</th><th class="num">RMS (px)</th></tr></thead><tbody>
      ${revs.map((r) => `<tr><td class="num">${r.revision}</td><td>${esc(r.source)}</td><td>${esc(r.created_at)}</td><td class="num">${fmt(r.rms_px)}</td></tr>`).join("")}
    </tbody></table>
    <p><button type="button" class="danger" id="delete-model">Delete model</button></p>`;
  // Exports are plain links; with a token they are fetched with it and saved from memory.
  $("#model-detail").querySelectorAll("a[download]").forEach((a) =>
    a.addEventListener("click", (ev) => {
      if (!token()) return;
      ev.preventDefault();
      guarded(async () => {
        const link = document.createElement("a");
        link.href = URL.createObjectURL(await blob(a.getAttribute("href")));
        link.download = a.getAttribute("download");
        link.click();
      });
    }),
  );
  $("#delete-model").addEventListener("click", () =>
    guarded(async () => {
      if (!confirm(`Delete model "${m.name}" and all its revisions? This cannot be undone.`)) return;
      await api(url, { method: "DELETE" });
      await loadModels();
    }),
  );
  if (m.per_view && m.per_view.length) showCalibration(m);
}

// ---- Calibrate.
const drop = $("#drop");
let dropped = null;
drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (e) => {
  e.preventDefault();
  drop.classList.remove("over");
  dropped = [...e.dataTransfer.files];
  $("#calib-count").textContent = `${dropped.length} images dropped`;
  $("#calib-images").required = false;
});
$("#calib-images").addEventListener("change", (e) => {
  dropped = null;
  $("#calib-count").textContent = `${e.target.files.length} images chosen`;
});
$("#calibrate-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const files = dropped || [...$("#calib-images").files];
    if (!files.length) throw new Error("choose or drop the calibration images first");
    const form = new FormData();
    for (const f of files) form.append("images", f, f.name);
    form.append("pattern", JSON.stringify({
      kind: $("#calib-kind").value,
      cols: Number($("#calib-cols").value),
      rows: Number($("#calib-rows").value),
      square_mm: Number($("#calib-square").value),
    }));
    form.append("options", JSON.stringify({
      fix_k3: $("#opt-k3").checked,
      zero_tangential: $("#opt-tangential").checked,
      fix_aspect_ratio: $("#opt-aspect").checked,
      rational_model: $("#opt-rational").checked,
      reject_outliers: $("#opt-outliers").checked,
    }));
    if ($("#calib-name").value.trim()) form.append("name", $("#calib-name").value.trim());
    $("#calib-status").textContent = `calibrating from ${files.length} images…`;
    try {
      const m = await api("/v1/models/calibrate", { method: "POST", body: form });
      $("#calib-status").textContent = `calibrated: RMS ${fmt(m.rms_px)} px, model ${m.id}`;
      showCalibration(m);
      await loadModels(m.id);
      selectTab("calibrate");
    } catch (err) {
      $("#calib-status").textContent = "calibration refused";
      throw err;
    }
  });
});

let errorChart = null;
function showCalibration(m) {
  const views = m.per_view || [];
  $("#calib-result").hidden = false;
  $("#calib-title").textContent = `${m.name}: RMS ${fmt(m.rms_px)} px over ${views.filter((v) => v.status === "used").length} of ${views.length} views`;
  $("#calib-warnings").innerHTML = (m.warnings || []).map((w) => `<div class="warn"><b>${esc(w.code.replace(/_/g, " "))}</b>: ${esc(w.message)}</div>`).join("");
  // Bar chart: used views blue, rejected red (a view without a found pattern has no bar).
  const xs = views.map((_, i) => i + 1);
  const used = views.map((v) => (v.status === "used" ? v.error_px : null));
  const rejected = views.map((v) => (v.status === "used" ? null : v.error_px == null ? null : v.error_px));
  const el = $("#error-chart");
  el.dataset.views = String(views.length);
  el.setAttribute("aria-label", `Reprojection error per view: ${views.length} views, ${views.filter((v) => v.status !== "used").length} rejected`);
  if (errorChart) errorChart.destroy();
  const bars = uPlot.paths.bars({ size: [0.7, 40] });
  errorChart = new uPlot({
    width: Math.min(560, el.clientWidth || 560), height: 220,
    scales: { x: { time: false, range: [0.4, views.length + 0.6] }, y: { range: (u, lo, hi) => [0, Math.max(hi || 0, 0.01) * 1.15] } },
    axes: [{ label: "view", incrs: [1, 2, 5, 10] }, { label: "RMS px", size: 60 }],
    series: [{ label: "view" },
      { label: "used", fill: BLUE, stroke: BLUE, paths: bars, points: { show: false } },
      { label: "rejected", fill: RED, stroke: RED, paths: bars, points: { show: false } }],
    legend: { show: false },
    cursor: { drag: { x: false, y: false } },
    hooks: { ready: [(u) => u.over.addEventListener("click", () => { const i = u.cursor.idx; if (i != null) showView(m, i); })] },
  }, [xs, used, rejected], el);
  drawCoverage(m);
  drawUncertainty(m);
  const s = m.std;
  $("#calib-std").innerHTML = `<tr><th>f<sub>x</sub></th><td class="num">${fmt(m.K[0][0], 2)} px</td><td>± ${fmt(s && s.fx, 3)} px</td></tr>
    <tr><th>f<sub>y</sub></th><td class="num">${fmt(m.K[1][1], 2)} px</td><td>± ${fmt(s && s.fy, 3)} px</td></tr>
    <tr><th>c<sub>x</sub></th><td class="num">${fmt(m.K[0][2], 2)} px</td><td>± ${fmt(s && s.cx, 3)} px</td></tr>
    <tr><th>c<sub>y</sub></th><td class="num">${fmt(m.K[1][2], 2)} px</td><td>± ${fmt(s && s.cy, 3)} px</td></tr>
    ${m.dist.map((d, i) => `<tr><th>${["k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6"][i] || "d" + i}</th><td class="num">${fmt(d, 5)}</td><td>± ${fmt(s && s.dist[i], 5)}</td></tr>`).join("")}`;
  $("#view-rows").innerHTML = views.map((v, i) => `<tr class="${v.status}"><td><button type="button" class="link" data-view="${i}">view ${i + 1}</button></td>
    <td>${esc(v.file)}</td><td class="num">${fmt(v.error_px)}</td><td class="num">${fmt(v.tilt_deg, 0)}</td><td>${esc(v.detector || "")}</td>
    <td>${v.status === "used" ? "used" : "rejected: " + esc(v.reason || "")}</td></tr>`).join("");
  $("#view-rows").querySelectorAll("button").forEach((b) => b.addEventListener("click", () => guarded(() => showView(m, Number(b.dataset.view)))));
  $("#view-figure").hidden = true;
}

function drawCoverage(m) {
  const c = $("#coverage-map"), ctx = c.getContext("2d");
  const W = m.image_size.width, H = m.image_size.height;
  c.width = 400; c.height = Math.round(400 * H / W);
  ctx.clearRect(0, 0, c.width, c.height);
  const cov = m.coverage;
  if (cov) {
    const peak = Math.max(1, ...cov.counts.flat());
    const cw = c.width / cov.cols, ch = c.height / cov.rows;
    cov.counts.forEach((row, r) => row.forEach((n, k) => {
      ctx.fillStyle = n ? `rgba(59,125,221,${0.15 + 0.6 * n / peak})` : "#f1f1f1";
      ctx.fillRect(k * cw + 1, r * ch + 1, cw - 2, ch - 2);
    }));
    $("#coverage-title").textContent = `Where the corners fell: ${fmt(100 * cov.fraction, 0)} % of the image`;
    c.setAttribute("aria-label", `Corner coverage map: ${fmt(100 * cov.fraction, 0)} % of the image`);
  }
  ctx.fillStyle = "#1d2330";
  for (const v of m.per_view || []) {
    if (v.status !== "used") continue;
    for (const p of v.corners_px || []) ctx.fillRect(p[0] * c.width / W - 1, p[1] * c.height / H - 1, 2, 2);
  }
}

// The model's projection uncertainty map (API.md "Uncertainty"): cells above one detected
// point's noise are drawn red (the lens model is extrapolated there), the rest white to blue.
function drawUncertainty(m) {
  const c = $("#uncertainty-map"), ctx = c.getContext("2d");
  const map = m.projection_u_px;
  const W = m.image_size.width, H = m.image_size.height;
  c.width = 400; c.height = Math.round(400 * H / W);
  ctx.clearRect(0, 0, c.width, c.height);
  if (!map) {
    $("#uncertainty-title").textContent = "Expected projection uncertainty: not known (imported model)";
    c.setAttribute("aria-label", "Projection uncertainty map: not known");
    $("#uncertainty-legend").textContent = "";
    return;
  }
  const cw = c.width / map.cols, ch = c.height / map.rows;
  const limit = Math.max(map.noise_px, 0.05);
  ctx.font = `${Math.max(8, Math.min(11, cw / 3.2))}px sans-serif`;
  ctx.textAlign = "center"; ctx.textBaseline = "middle";
  map.u_px.forEach((row, r) => row.forEach((u, k) => {
    if (u === null) { ctx.fillStyle = "#f1f1f1"; }
    else if (u > limit) { ctx.fillStyle = `rgba(200,40,40,${Math.min(0.85, 0.3 + 0.5 * (u / limit - 1))})`; }
    else { ctx.fillStyle = `rgba(59,125,221,${0.08 + 0.6 * u / limit})`; }
    ctx.fillRect(k * cw + 1, r * ch + 1, cw - 2, ch - 2);
    if (u !== null && cw > 20) { ctx.fillStyle = "#1d2330"; ctx.fillText(u < 0.1 ? u.toFixed(3) : u.toFixed(2), (k + 0.5) * cw, (r + 0.5) * ch); }
  }));
  const where = map.basis === "work_surface" ? `on the work surface (${fmt(map.distance_mm, 0)} mm away)` : `at the views' distance (${fmt(map.distance_mm, 0)} mm)`;
  const over = map.u_px.flat().filter((u) => u !== null && u > limit).length;
  $("#uncertainty-title").textContent = `Expected projection uncertainty ${where}: median ${fmt(map.median_px, 3)} px, worst ${fmt(map.max_px, 3)} px`;
  c.setAttribute("aria-label", `Projection uncertainty map: median ${fmt(map.median_px, 3)} px, ${over} cells poorly constrained`);
  $("#uncertainty-legend").textContent = `1 σ in px per cell; red: above one detected point's noise (${fmt(limit, 3)} px), so poorly constrained (${over} cells)`;
}

async function showView(m, i) {
  const v = m.per_view[i];
  const fig = $("#view-figure"), c = $("#view-canvas"), ctx = c.getContext("2d");
  const img = new Image();
  img.src = URL.createObjectURL(await blob(`/v1/images/${v.sha256}`));
  await img.decode().catch(() => { throw new Error(`the image of view ${i + 1} is not stored (or not displayable by the browser)`); });
  c.width = img.naturalWidth; c.height = img.naturalHeight;
  ctx.drawImage(img, 0, 0);
  const gain = 20;
  const lw = Math.max(1, c.width / 600);
  ctx.lineWidth = lw;
  (v.corners_px || []).forEach((p, k) => {
    ctx.strokeStyle = GREEN;
    ctx.beginPath(); ctx.arc(p[0], p[1], 3 * lw, 0, 2 * Math.PI); ctx.stroke();
    const q = (v.reprojected_px || [])[k];
    if (q) {
      ctx.strokeStyle = RED;
      ctx.beginPath(); ctx.moveTo(p[0], p[1]); ctx.lineTo(p[0] + gain * (p[0] - q[0]), p[1] + gain * (p[1] - q[1])); ctx.stroke();
    }
  });
  $("#view-caption").textContent = `View ${i + 1} (${v.file}): ${(v.corners_px || []).length} corners in green, residuals in red ×${gain}; ${v.status === "used" ? `RMS ${fmt(v.error_px)} px` : "rejected: " + (v.reason || "")}`;
  c.setAttribute("aria-label", `View ${i + 1} with its detected corners and residuals`);
  fig.hidden = false;
}

// ---- Pose.
const xyz = (text, what) => {
  const v = text.trim().split(/[\s,;]+/).map(Number);
  if (v.length !== 3 || v.some((x) => !Number.isFinite(x))) throw new Error(`${what} needs three numbers x y z in mm`);
  return v;
};
$("#pose-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const id = $("#pose-model").value;
    const file = $("#pose-image").files[0];
    if (!id) throw new Error("pick a model first");
    if (!file) throw new Error("choose the working-position image");
    const machine = { cnc_origin: xyz($("#pose-origin").value, "CNC at grid origin"), cnc_capture: xyz($("#pose-capture").value, "CNC at capture") };
    if ($("#pose-axes").value.trim()) machine.grid_to_machine = $("#pose-axes").value.trim();
    const form = new FormData();
    form.append("image", file, file.name);
    form.append("machine", JSON.stringify(machine));
    if ($("#pose-kind").value) {
      form.append("pattern", JSON.stringify({ kind: $("#pose-kind").value, cols: Number($("#pose-cols").value), rows: Number($("#pose-rows").value), square_mm: Number($("#pose-square").value) }));
    }
    $("#pose-status").textContent = "solving the pose…";
    try {
      const pose = await api(`/v1/models/${encodeURIComponent(id)}/extrinsics`, { method: "POST", body: form });
      $("#pose-status").textContent = `pose set: reprojection ${fmt(pose.rms_px)} px`;
      const m = await api(`/v1/models/${encodeURIComponent(id)}`);
      await showPose(m, pose, file);
      await loadModels(id);
      selectTab("pose");
    } catch (err) {
      $("#pose-status").textContent = "pose refused";
      throw err;
    }
  });
});
async function showPose(m, pose, file) {
  $("#pose-result").hidden = false;
  $("#pose-table").innerHTML = `
    <tr><th>camera in the nozzle frame, t<sub>NC</sub></th><td>${vec(pose.t_nc, 3)} mm${pose.t_nc_u_mm ? ` ± ${vec(pose.t_nc_u_mm, 3)} mm (1 σ)` : ""}</td></tr>
    <tr><th>Euler ψ, θ, φ (solution 1)</th><td>${vec(pose.euler_deg[0], 3)}°${pose.euler_u_deg ? ` ± ${vec(pose.euler_u_deg[0], 3)}°` : ""}</td></tr>
    <tr><th>Euler ψ, θ, φ (solution 2)</th><td>${vec(pose.euler_deg[1], 3)}°${pose.euler_u_deg ? ` ± ${vec(pose.euler_u_deg[1], 3)}°` : ""}</td></tr>
    <tr><th>grid origin to nozzle, t<sub>WN</sub></th><td>${vec(pose.t_wn, 3)} mm</td></tr>
    <tr><th>reprojection RMS</th><td>${fmt(pose.rms_px)} px</td></tr>
    ${(pose.warnings || []).map((w) => `<tr><th>${esc(w.code)}</th><td>${esc(w.message)}</td></tr>`).join("")}`;
  const bitmap = await createImageBitmap(file);
  const c = $("#pose-canvas"), ctx = c.getContext("2d");
  c.width = bitmap.width; c.height = bitmap.height;
  ctx.drawImage(bitmap, 0, 0);
  const pattern = m.pattern || (pose && pose.pattern);
  const L = 3 * ((pattern && pattern.square_mm) || Number($("#pose-square").value) || 10);
  const o = project(m.K, m.dist, apply(pose.R_cw, pose.t_cw, [0, 0, 0]));
  const lw = Math.max(2, c.width / 300);
  [[L, 0, 0, RED, "X"], [0, L, 0, GREEN, "Y"], [0, 0, L, BLUE, "Z"]].forEach(([x, y, z, color, name]) => {
    const q = project(m.K, m.dist, apply(pose.R_cw, pose.t_cw, [x, y, z]));
    if (!o || !q) return;
    ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = lw;
    ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
    ctx.font = `${6 * lw}px system-ui`; ctx.fillText(name, q[0] + lw, q[1] - lw);
  });
  if (o) { ctx.fillStyle = YELLOW; ctx.beginPath(); ctx.arc(o[0], o[1], 2.5 * lw, 0, 2 * Math.PI); ctx.fill(); }
  c.setAttribute("aria-label", `Grid origin and axes over ${file.name}`);
}

// ---- Live: the page sends the frames of a folder and plots what comes back.
// Width is shown in mm when the model has a pose (or the measurements carry mm), else in px;
// both are kept per frame so that the plots can switch without losing frames.
const BAND = "rgba(59,125,221,0.14)", BAND_EDGE = "rgba(59,125,221,0.45)", SECTION = "rgba(46,204,113,0.55)";
let socket = null, widthPlot = null, profilePlot = null, depthPlot = null, unit = "mm", latestWidth = null;
const widthSeries = () => ({ raw: [], filtered: [], min: [], max: [] });
const series = { seq: [], confidence: [], depth: [], mm: widthSeries(), px: widthSeries() };
const field = (w, key) => (w && w[key] != null ? w[key] : null);
const unitDigits = () => (unit === "mm" ? 3 : 1);
const plotWidth = () => Math.max(320, ($("#width-plot").clientWidth || 520) - 10);
function makePlots(model) {
  depthPlot && depthPlot.destroy();
  series.seq = []; series.confidence = []; series.depth = []; series.mm = widthSeries(); series.px = widthSeries();
  unit = model && model.pose ? "mm" : "px";
  latestWidth = null;
  makeWidthPlots();
  depthPlot = new uPlot({
    width: plotWidth(), height: 160,
    scales: { x: { time: false } },
    axes: [{ label: "frame" }, { label: "depth (mm)", size: 60 }],
    series: [{ label: "frame" }, { label: "max depth (mm)", stroke: YELLOW, width: 2 }],
  }, [[], []], $("#depth-plot"));
  for (const id of ["#width-plot", "#profile-plot", "#depth-plot"]) $(id).dataset.points = "0";
  $("#live-canvas").dataset.sections = "0";
  showWidthFigures(null);
}
/// The width plot (raw, filtered, min–max band, confidence) and the profile plot, in `unit`.
function makeWidthPlots() {
  const w = plotWidth();
  widthPlot && widthPlot.destroy();
  profilePlot && profilePlot.destroy();
  const label = unit === "mm" ? "width (mm)" : "width (px, no pose)";
  $("#width-plot").dataset.yLabel = label;
  widthPlot = new uPlot({
    width: w, height: 200,
    scales: { x: { time: false }, c: { range: [0, 1] } },
    axes: [{ label: "frame" }, { label, size: 60 }, { side: 1, scale: "c", label: "confidence", grid: { show: false } }],
    series: [{ label: "frame" },
      { label: `min (${unit})`, stroke: BAND_EDGE, width: 1, points: { show: false } },
      { label: `max (${unit})`, stroke: BAND_EDGE, width: 1, points: { show: false } },
      { label: `width (${unit})`, stroke: BLUE, width: 1.5 },
      { label: `filtered (${unit})`, stroke: GREEN, width: 2, points: { show: false } },
      { label: "confidence", stroke: "#999", scale: "c" }],
    bands: [{ series: [2, 1], fill: BAND }],
  }, widthData(), $("#width-plot"));
  profilePlot = new uPlot({
    width: w, height: 170,
    scales: { x: { time: false } },
    axes: [{ label: `along the bead from the pool (${unit})` }, { label: `width (${unit})`, size: 60 }],
    series: [{ label: `along (${unit})` }, { label: `local width, latest frame (${unit})`, stroke: BLUE, width: 1.5 }],
  }, profileData(latestWidth), $("#profile-plot"));
}
function widthData() {
  const s = series[unit];
  return [series.seq, s.min, s.max, s.raw, s.filtered, series.confidence];
}
/// One frame's local widths against the distance along the bead, in `unit`, in ascending order.
function profileData(w) {
  const pts = ((w && w.profile) || [])
    .map((p) => [unit === "mm" ? p.along_mm : p.along_px, p[unit]])
    .filter(([x, y]) => x != null && y != null)
    .sort((a, b) => a[0] - b[0]);
  return [pts.map((p) => p[0]), pts.map((p) => p[1])];
}
let redraw = false;
function schedulePlots() {
  if (redraw) return;
  redraw = true;
  requestAnimationFrame(() => {
    redraw = false;
    const profile = profileData(latestWidth);
    widthPlot.setData(widthData());
    profilePlot.setData(profile);
    depthPlot.setData([series.seq, series.depth]);
    $("#width-plot").dataset.points = String(series[unit].raw.filter((v) => v != null).length);
    $("#profile-plot").dataset.points = String(profile[0].length);
    $("#depth-plot").dataset.points = String(series.depth.filter((v) => v != null).length);
  });
}
/// The mean width and its spread (min, max, filtered, ripple) of one frame, in `unit`.
function showWidthFigures(w) {
  const d = unitDigits();
  document.querySelectorAll(".width-unit").forEach((e) => { e.textContent = unit; });
  const u = unit === "mm" ? field(w, "u_mm") : null;
  $("#stat-width").textContent = fmt(field(w, unit), d) + (u != null ? ` ± ${fmt(u, d)}` : "");
  for (const k of ["min", "max", "filtered", "ripple"]) $(`#stat-width-${k}`).textContent = fmt(field(w, `${k}_${unit}`), d);
}
function polyline(ctx, pts) {
  if (pts.length < 2) return;
  ctx.beginPath();
  ctx.moveTo(...pts[0]);
  for (const p of pts.slice(1)) ctx.lineTo(...p);
  ctx.stroke();
}
/// The measuring sections (thin, across the bead), the two edge curves through their ends, and
/// the two landmarks; returns how many sections were drawn.
function drawWidth(ctx, w, lw) {
  const sections = (w.profile || []).filter((s) => s.edges_px && s.edges_px.length === 2);
  ctx.strokeStyle = SECTION; ctx.lineWidth = Math.max(1, lw / 2);
  for (const s of sections) polyline(ctx, s.edges_px);
  ctx.strokeStyle = GREEN; ctx.lineWidth = lw;
  for (const k of [0, 1]) polyline(ctx, sections.map((s) => s.edges_px[k]));
  if (w.edges_px) {
    ctx.fillStyle = RED;
    for (const p of w.edges_px) { ctx.beginPath(); ctx.arc(p[0], p[1], 3 * lw, 0, 2 * Math.PI); ctx.fill(); }
    ctx.strokeStyle = RED; ctx.lineWidth = lw;
    polyline(ctx, w.edges_px);
  }
  return sections.length;
}
async function drawFrame(file, m, model) {
  const bitmap = await createImageBitmap(file);
  const c = $("#live-canvas"), ctx = c.getContext("2d");
  if (c.width !== bitmap.width) { c.width = bitmap.width; c.height = bitmap.height; }
  ctx.drawImage(bitmap, 0, 0);
  const lw = Math.max(1.5, c.width / 400);
  c.dataset.sections = String(m.width ? drawWidth(ctx, m.width, lw) : 0);
  const d = m.depth;
  if (d && model.pose) {
    ctx.fillStyle = YELLOW;
    for (const p of d.profile_nozzle_mm) {
      const q = project(model.K, model.dist, nozzleToCamera(model.pose, p));
      if (q) ctx.fillRect(q[0] - lw / 2, q[1] - lw / 2, lw, lw);
    }
  }
}
$("#live-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const id = $("#live-model").value;
    // The picked folder's own images, in name order (not those of its subfolders).
    const files = [...$("#live-frames").files]
      .filter((f) => /\.(png|jpe?g|bmp|tiff?)$/i.test(f.name) && (f.webkitRelativePath || f.name).split("/").length <= 2)
      .sort((a, b) => a.name.localeCompare(b.name));
    if (!id) throw new Error("pick a model first");
    if (!files.length) throw new Error("choose a folder of frames (PNG, JPEG, BMP or TIFF)");
    const measure = ["width", "depth", "pose"].filter((q) => $(`#live-${q}`).checked);
    if (!measure.length) throw new Error("tick at least one quantity to measure");
    const start = { type: "start", model_id: id, measure, mode: $("#live-mode").value };
    const seeds = $("#live-seeds").value.trim();
    if (seeds) {
      const s = seeds.split(/[\s,;]+/).map(Number);
      if (s.length !== 4 || s.some((x) => !Number.isFinite(x))) throw new Error("seeds need four numbers u1,v1,u2,v2 (px)");
      start.width = { seeds: [[s[0], s[1]], [s[2], s[3]]] };
    }
    const weldId = $("#live-weld").value.trim();
    if (weldId) {
      start.record = { weld_id: weldId };
      const part = $("#live-part").value.trim();
      if (part) start.record.part = part;
      const tol = $("#live-tol").value.trim();
      if (tol) {
        const t = tol.split(/[\s,;]+/).map(Number);
        if (t.length !== 2 || t.some((x) => !Number.isFinite(x)) || t[0] > t[1]) throw new Error("the width tolerance needs two numbers lo,hi (mm) with lo ≤ hi");
        start.record.tolerance = { width_mm: t };
      }
    }
    // A fresh status at once, so that the last run's "done" is never read as this one's.
    const status = $("#live-status");
    status.textContent = "starting…";
    const model = await api(`/v1/models/${encodeURIComponent(id)}`).catch((err) => { status.textContent = "not started"; throw err; });
    makePlots(model);
    runStream(start, files, model);
  });
});
$("#live-stop").addEventListener("click", () => socket && socket.readyState === 1 && socket.send(JSON.stringify({ type: "stop" })));

/// One measurement into the plots, the figures and the frame view.
function showMeasurement(seq, m, image, model) {
  const w = m.width;
  series.seq.push(seq);
  for (const u of ["mm", "px"]) {
    const s = series[u];
    s.raw.push(field(w, u)); s.filtered.push(field(w, `filtered_${u}`));
    s.min.push(field(w, `min_${u}`)); s.max.push(field(w, `max_${u}`));
  }
  series.confidence.push(field(w, "confidence"));
  series.depth.push(m.depth ? m.depth.max_depth_mm : null);
  if (w) latestWidth = w;
  // A model without a pose in the page's copy, but measurements in mm: the service knows better.
  if (unit === "px" && field(w, "mm") != null) { unit = "mm"; makeWidthPlots(); }
  schedulePlots();
  $("#stat-measured").textContent = String(series.seq.length);
  showWidthFigures(w);
  const du = m.depth && m.depth.u_mm;
  $("#stat-depth").textContent = fmt(m.depth && m.depth.max_depth_mm, 3) + (du != null ? ` ± ${fmt(du, 3)}` : "");
  $("#live-warnings").innerHTML = (m.warnings || []).map((x) => `<div class="warn"><b>${esc(x.code)}</b>: ${esc(x.message)}</div>`).join("");
  if (image) drawFrame(image, m, model).catch(() => {});
}

function runStream(start, files, model) {
  socket = new WebSocket(wsUrl("/v1/stream"));
  socket.binaryType = "arraybuffer";
  const sentAt = new Map(), latencies = [];
  let next = 0, measured = 0, errors = 0, t0 = 0, stopped = false;
  const status = $("#live-status");
  $("#live-start").disabled = true; $("#live-stop").disabled = false;
  $("#stat-measured").textContent = "0"; $("#stat-errors").textContent = "0"; $("#stat-skipped").textContent = "0";
  $("#live-warnings").textContent = "";
  // One send at a time, in order: a frame's bytes are read before the next frame (or the stop)
  // goes, so the stop never overtakes the last frame and frames never pass each other.
  let sending = Promise.resolve();
  const stop = () => {
    if (!stopped) { stopped = true; socket.send(JSON.stringify({ type: "stop" })); }
  };
  const sendNext = () => (sending = sending.then(async () => {
    if (next >= files.length) { stop(); return; }
    const i = next++;
    const bytes = await files[i].arrayBuffer();
    sentAt.set(i, performance.now());
    socket.send(bytes);
  }).catch((e) => {
    // A file that cannot be read ends the stream with what was sent, and says why.
    status.textContent = `stopped: frame ${next} could not be read (${e.message || e})`;
    next = files.length;
    stop();
  }));
  socket.onopen = () => { status.textContent = "connected"; socket.send(JSON.stringify(start)); };
  socket.onmessage = async (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "started") {
      status.textContent = `streaming ${files.length} frames (session ${m.session_id}, model revision ${m.model_revision})`;
      t0 = performance.now();
      await sendNext(); await sendNext(); // two in flight
    } else if (m.type === "measurement" || m.type === "error") {
      const seq = m.seq == null ? measured + errors : m.seq;
      if (sentAt.has(seq)) { latencies.push(performance.now() - sentAt.get(seq)); sentAt.delete(seq); }
      if (m.type === "error") {
        errors++;
        $("#stat-errors").textContent = String(errors);
        $("#live-warnings").innerHTML = `<div class="warn"><b>frame ${seq}</b>: ${esc(m.message)} (${esc(m.code)})</div>`;
      } else {
        measured++;
        showMeasurement(seq, m, files[seq], model);
      }
      const s = (performance.now() - t0) / 1000;
      $("#stat-fps").textContent = fmt((measured + errors) / Math.max(s, 1e-3), 1);
      const sorted = [...latencies].sort((a, b) => a - b);
      $("#stat-latency").textContent = fmt(sorted[Math.floor(sorted.length / 2)], 1);
      await sendNext();
    } else if (m.type === "summary") {
      $("#stat-skipped").textContent = String(m.skipped);
      const rec = m.record ? `; weld ${m.record.weld_id}: ${m.record.verdict}, ${m.record.events} events` : "";
      status.textContent = `done: ${m.measured} of ${m.frames} frames measured, ${m.skipped} skipped, ${m.errors} errors${rec}`;
    }
  };
  socket.onclose = (ev) => {
    $("#live-start").disabled = false; $("#live-stop").disabled = true;
    if (ev.code === 1008) showError(new Error(`the stream was refused: ${ev.reason}`));
    else if (!status.textContent.startsWith("done")) status.textContent = `closed (${ev.code}${ev.reason ? ": " + ev.reason : ""})`;
  };
  socket.onerror = () => showError(new Error("the stream's connection failed"));
}

// ---- Watch: a session another client feeds, read-only.
async function refreshSessions() {
  const list = await api("/v1/sessions");
  const sel = $("#watch-session");
  sel.innerHTML = list.length
    ? list.map((x) => `<option value="${esc(x.session_id)}" data-model="${esc(x.model_id)}">${esc(x.session_id.slice(0, 8))}… model ${esc(x.model_id.slice(0, 8))}… since ${esc(x.started_at)} (${x.frames} frames)</option>`).join("")
    : `<option value="">no session is running</option>`;
}
$("#watch-refresh").addEventListener("click", () => guarded(refreshSessions));
$("#watch-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const opt = $("#watch-session").selectedOptions[0];
    if (!opt || !opt.value) throw new Error("no session is running; refresh once a client has started one");
    const model = await api(`/v1/models/${encodeURIComponent(opt.dataset.model)}`);
    makePlots(model);
    if (socket && socket.readyState <= 1) socket.close();
    socket = new WebSocket(wsUrl(`/v1/sessions/${encodeURIComponent(opt.value)}/watch`));
    socket.binaryType = "arraybuffer";
    const images = new Map();
    let announced = null, t0 = performance.now(), errors = 0;
    const status = $("#live-status");
    socket.onmessage = (ev) => {
      if (typeof ev.data !== "string") {
        if (announced != null) images.set(announced, new Blob([ev.data]));
        for (const k of images.keys()) if (k < announced - 4) images.delete(k);
        announced = null;
        return;
      }
      const m = JSON.parse(ev.data);
      if (m.type === "watching") { status.textContent = `watching session ${m.session.session_id}`; t0 = performance.now(); }
      else if (m.type === "frame") announced = m.seq;
      else if (m.type === "measurement") {
        showMeasurement(m.seq, m, images.get(m.seq), model);
        $("#stat-fps").textContent = fmt(series.seq.length / Math.max((performance.now() - t0) / 1000, 1e-3), 1);
        $("#stat-latency").textContent = fmt(m.latency_ms, 1);
      } else if (m.type === "error") { errors++; $("#stat-errors").textContent = String(errors); }
      else if (m.type === "lagged") status.textContent = `watching (missed ${m.missed} messages: this page fell behind)`;
      else if (m.type === "summary") {
        $("#stat-skipped").textContent = String(m.skipped);
        status.textContent = `session done: ${m.measured} of ${m.frames} frames measured, ${m.skipped} skipped, ${m.errors} errors`;
      }
    };
    socket.onclose = (ev) => { if (!status.textContent.startsWith("session done")) status.textContent = `watch closed (${ev.code}${ev.reason ? ": " + ev.reason : ""})`; };
  });
});

// ---- Start.
guarded(() => loadModels());
