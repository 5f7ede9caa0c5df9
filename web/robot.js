// The Robot tab: grid images and a poses file (JSON or CSV, any vendor notation) sent to
// /hand-eye, the camera's transform with its u, the fixed object's scatter and warnings, each
// view's residual and verdict, and the base's and flange's axes drawn over a view. Uses app.js's
// helpers ($, api, guarded, fmt, esc, vec, project, colours); only the public API.
"use strict";

// The last request's images (in the poses' order), poses, units, model and answer.
let robotImages = [], robotPoses = [], robotUnits = "mm", robotModel = null, robotResult = null;

// One pose from a CSV row keyed by the header: m00…m33, or x y z with qw qx qy qz (ABB),
// a b c (KUKA), w p r (Fanuc) or rx ry rz (UR).
function poseFromRow(row) {
  const n = (k) => (row[k] === undefined || row[k] === "" ? undefined : Number(row[k]));
  if (n("m00") !== undefined) {
    return { matrix: [0, 1, 2, 3].map((i) => [0, 1, 2, 3].map((j) => n(`m${i}${j}`))) };
  }
  const xyz = [n("x"), n("y"), n("z")];
  if (xyz.some((v) => v === undefined)) throw new Error("a CSV pose needs x, y, z (or m00…m33)");
  if (n("qw") !== undefined) return { xyz, quat_wxyz: [n("qw"), n("qx"), n("qy"), n("qz")] };
  if (n("a") !== undefined) return { xyz, abc_deg: [n("a"), n("b"), n("c")] };
  if (n("w") !== undefined) return { xyz, wpr_deg: [n("w"), n("p"), n("r")] };
  if (n("rx") !== undefined) return { xyz, rotvec: [n("rx"), n("ry"), n("rz")] };
  throw new Error("a CSV pose needs a rotation: qw qx qy qz, a b c, w p r or rx ry rz");
}

// The poses file as [{image?, pose}] and its units (JSON may say them).
function parsePoses(text, name) {
  const strip = (p) => { const { image, ...pose } = p; return { image, pose }; };
  if (/\.csv$/i.test(name) || !/^\s*[[{]/.test(text)) {
    const lines = text.split(/\r?\n/).filter((l) => l.trim());
    const head = lines[0].split(",").map((h) => h.trim().toLowerCase());
    return { units: null, poses: lines.slice(1).map((l) => {
      const cells = l.split(",").map((c) => c.trim());
      const row = Object.fromEntries(head.map((h, i) => [h, cells[i]]));
      return { image: row.image, pose: poseFromRow(row) };
    }) };
  }
  const json = JSON.parse(text);
  const list = Array.isArray(json) ? json : json.poses;
  if (!Array.isArray(list)) throw new Error("the poses file needs an array of poses (or {\"poses\": […]})");
  return { units: Array.isArray(json) ? null : json.units || null, poses: list.map(strip) };
}

$("#robot-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const id = $("#robot-model").value;
    const images = [...$("#robot-images").files], file = $("#robot-poses").files[0];
    if (!id) throw new Error("pick a model first");
    if (!images.length || !file) throw new Error("choose the grid images and the robot's poses file");
    const { units, poses } = parsePoses(await file.text(), file.name);
    // Poses that name their image go with it; otherwise the images' order (by name) is the poses'.
    const named = poses.every((p) => p.image);
    const ordered = named
      ? poses.map((p) => {
          const img = images.find((f) => f.name === p.image);
          if (!img) throw new Error(`the poses file names ${p.image}, which is not among the images`);
          return img;
        })
      : [...images].sort((a, b) => a.name.localeCompare(b.name, undefined, { numeric: true }));
    if (ordered.length !== poses.length) throw new Error(`${ordered.length} images but ${poses.length} poses: give one pose per image`);
    const form = new FormData();
    ordered.forEach((f) => form.append("images", f, f.name));
    form.append("poses", JSON.stringify(poses.map((p) => p.pose)));
    form.append("units", $("#robot-units").value || units || "mm");
    form.append("setup", $("#robot-setup").value);
    if ($("#robot-kind").value) {
      form.append("pattern", JSON.stringify({ kind: $("#robot-kind").value, cols: Number($("#robot-cols").value), rows: Number($("#robot-rows").value), square_mm: Number($("#robot-square").value) }));
    }
    $("#robot-status").textContent = `calibrating from ${ordered.length} views…`;
    try {
      const he = await api(`/v1/models/${encodeURIComponent(id)}/hand-eye`, { method: "POST", body: form });
      $("#robot-status").textContent = `hand-eye set: ${fmt(he.rms_px, 3)} px over ${he.per_view.filter((v) => v.used).length} views`;
      robotImages = ordered;
      robotPoses = poses.map((p) => p.pose);
      robotUnits = form.get("units");
      robotModel = await api(`/v1/models/${encodeURIComponent(id)}`);
      robotResult = he;
      await showHandEye(he, form.get("units"));
      await loadModels(id);
      selectTab("robot");
    } catch (err) {
      $("#robot-status").textContent = "hand-eye refused";
      throw err;
    }
  });
});

async function showHandEye(he, units) {
  $("#robot-result").hidden = false;
  $("#robot-warnings").innerHTML = (he.warnings || []).map((w) => `<div class="warn"><b>${esc(w.code.replace(/_/g, " "))}</b>: ${esc(w.message)}</div>`).join("");
  const cam = he.camera_in_flange || he.camera_in_base, obj = he.grid_in_base || he.grid_in_flange;
  const inWhat = he.camera_in_flange ? "flange" : "base";
  $("#robot-table").innerHTML = `
    <tr><th>camera in the ${inWhat}</th><td>t = ${vec(cam.t_mm, 2)} mm ± ${vec(he.u.t_mm, 2)} mm; rotation ± ${vec(he.u.r_deg, 3)}°</td></tr>
    <tr><th>grid in the ${he.grid_in_base ? "base" : "flange"}</th><td>t = ${vec(obj.t_mm, 2)} mm</td></tr>
    <tr><th>reprojection</th><td>${fmt(he.rms_px, 3)} px</td></tr>
    <tr><th>fixed object's scatter</th><td>${fmt(he.consistency.t_rms_mm, 2)} mm, ${fmt(he.consistency.r_rms_deg, 3)}°</td></tr>
    <tr><th>method</th><td>${esc(he.method)} (poses in ${esc(units)})</td></tr>`;
  const rows = $("#robot-views");
  rows.innerHTML = he.per_view.map((v, i) => `<tr class="${v.used ? "used" : "rejected"}">
    <td><button type="button" class="link" data-view="${i}">${esc(v.file)}</button></td>
    <td class="num">${fmt(v.rms_px, 3)}</td><td class="num">${fmt(v.t_mm, 2)}</td><td class="num">${fmt(v.r_deg, 3)}</td>
    <td>${v.used ? "used" : `left out: ${esc(v.reason || "")}`}</td></tr>`).join("");
  rows.querySelectorAll("button[data-view]").forEach((b) => b.addEventListener("click", () => guarded(() => showRobotView(Number(b.dataset.view)))));
  const first = he.per_view.findIndex((v) => v.used);
  if (first >= 0) await showRobotView(first);
}

// A transform {R, t_mm} or a pose {matrix} (translation scaled to mm) as [R, t].
const rt = (t) => [t.R, t.t_mm];
const mul3 = (a, b) => [0, 1, 2].map((i) => [0, 1, 2].map((j) => a[i][0] * b[0][j] + a[i][1] * b[1][j] + a[i][2] * b[2][j]));
const rz = (d) => { const c = Math.cos(d * Math.PI / 180), s = Math.sin(d * Math.PI / 180); return [[c, -s, 0], [s, c, 0], [0, 0, 1]]; };
const ry = (d) => { const c = Math.cos(d * Math.PI / 180), s = Math.sin(d * Math.PI / 180); return [[c, 0, s], [0, 1, 0], [-s, 0, c]]; };
const rx = (d) => { const c = Math.cos(d * Math.PI / 180), s = Math.sin(d * Math.PI / 180); return [[1, 0, 0], [0, c, -s], [0, s, c]]; };
// The rotation of a pose in any notation (as API.md writes them).
function rotationOf(p) {
  if (p.quat_wxyz) {
    const [w, x, y, z] = p.quat_wxyz;
    return [[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
      [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
      [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]];
  }
  if (p.abc_deg) return mul3(mul3(rz(p.abc_deg[0]), ry(p.abc_deg[1])), rx(p.abc_deg[2]));
  if (p.wpr_deg) return mul3(mul3(rz(p.wpr_deg[2]), ry(p.wpr_deg[1])), rx(p.wpr_deg[0]));
  if (p.rotvec) {
    const [a, b, c] = p.rotvec, th = Math.hypot(a, b, c);
    if (th < 1e-12) return [[1, 0, 0], [0, 1, 0], [0, 0, 1]];
    const [x, y, z] = [a / th, b / th, c / th], co = Math.cos(th), si = Math.sin(th), v = 1 - co;
    return [[co + x * x * v, x * y * v - z * si, x * z * v + y * si],
      [y * x * v + z * si, co + y * y * v, y * z * v - x * si],
      [z * x * v - y * si, z * y * v + x * si, co + z * z * v]];
  }
  return null;
}
function flangeOf(pose, scale) {
  const m = pose.matrix;
  if (m) return [[0, 1, 2].map((i) => m[i].slice(0, 3)), [0, 1, 2].map((i) => m[i][3] * scale)];
  const r = rotationOf(pose);
  return r && pose.xyz ? [r, pose.xyz.map((v) => v * scale)] : null;
}
const compose = ([ra, ta], [rb, tb]) => [
  [0, 1, 2].map((i) => [0, 1, 2].map((j) => ra[i][0] * rb[0][j] + ra[i][1] * rb[1][j] + ra[i][2] * rb[2][j])),
  [0, 1, 2].map((i) => ra[i][0] * tb[0] + ra[i][1] * tb[1] + ra[i][2] * tb[2] + ta[i]),
];
const invert = ([r, t]) => {
  const rt = [0, 1, 2].map((i) => [0, 1, 2].map((j) => r[j][i]));
  return [rt, [0, 1, 2].map((i) => -(rt[i][0] * t[0] + rt[i][1] * t[1] + rt[i][2] * t[2]))];
};

async function showRobotView(i) {
  const he = robotResult, file = robotImages[i];
  if (!he || !file) return;
  const bitmap = await createImageBitmap(file);
  const c = $("#robot-canvas"), ctx = c.getContext("2d");
  c.width = bitmap.width; c.height = bitmap.height;
  ctx.drawImage(bitmap, 0, 0);
  const flange = flangeOf(robotPoses[i], robotUnits === "m" ? 1000 : 1);
  const lw = Math.max(2, c.width / 300);
  // Camera in base for this view, then base and flange frames into the camera.
  let cameraInBase = null;
  if (he.camera_in_flange && flange) cameraInBase = compose(flange, rt(he.camera_in_flange));
  if (he.camera_in_base) cameraInBase = rt(he.camera_in_base);
  const axes = (frameInBase, length, label) => {
    if (!cameraInBase || !frameInBase) return;
    const toCam = compose(invert(cameraInBase), frameInBase);
    const at = (p) => project(robotModel.K, robotModel.dist, [0, 1, 2].map((k) => toCam[0][k][0] * p[0] + toCam[0][k][1] * p[1] + toCam[0][k][2] * p[2] + toCam[1][k]));
    const o = at([0, 0, 0]);
    if (!o) return;
    [[length, 0, 0, RED, "x"], [0, length, 0, GREEN, "y"], [0, 0, length, BLUE, "z"]].forEach(([x, y, z, color, name]) => {
      const q = at([x, y, z]);
      if (!q) return;
      ctx.strokeStyle = color; ctx.fillStyle = color; ctx.lineWidth = lw;
      ctx.beginPath(); ctx.moveTo(o[0], o[1]); ctx.lineTo(q[0], q[1]); ctx.stroke();
      ctx.font = `${6 * lw}px system-ui`; ctx.fillText(`${label} ${name}`, q[0] + lw, q[1] - lw);
    });
  };
  const identity = [[[1, 0, 0], [0, 1, 0], [0, 0, 1]], [0, 0, 0]];
  axes(identity, 100, "base");
  axes(flange, 50, "flange");
  if (he.grid_in_base) axes(rt(he.grid_in_base), 50, "grid");
  $("#robot-figure").hidden = false;
  const v = he.per_view[i];
  $("#robot-caption").textContent = v.used
    ? `${v.file}: ${fmt(v.rms_px, 3)} px; the fixed object through it lies ${fmt(v.t_mm, 2)} mm from the others`
    : `${v.file}: left out: ${v.reason}`;
  c.setAttribute("aria-label", `Base, flange and grid axes over ${v.file}`);
  c.dataset.view = String(i);
}
