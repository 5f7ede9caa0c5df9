// The Light plane tab: board photos (with or without their laser-off twins) sent to the board
// method, the plane and its uncertainty, each pose's verdict, and the board's outline and the
// fitted line drawn over a pose's photo. Uses app.js's helpers ($, api, guarded, fmt, esc, vec,
// colours); only the public API.
"use strict";

let planePhotos = [];

$("#plane-form").addEventListener("submit", (e) => {
  e.preventDefault();
  guarded(async () => {
    const id = $("#plane-model").value;
    const lasers = [...$("#plane-lasers").files], boards = [...$("#plane-boards").files];
    if (!id) throw new Error("pick a model first");
    if (!lasers.length) throw new Error("choose the photos with the laser line");
    if (boards.length && boards.length !== lasers.length) {
      throw new Error(`${lasers.length} photos with the line but ${boards.length} laser-off photos: give one laser-off photo per pose, or none`);
    }
    const form = new FormData();
    form.append("method", "board");
    lasers.forEach((f, i) => {
      form.append("images", f, f.name);
      if (boards[i]) form.append("boards", boards[i], boards[i].name);
    });
    if ($("#plane-kind").value) {
      form.append("pattern", JSON.stringify({ kind: $("#plane-kind").value, cols: Number($("#plane-cols").value), rows: Number($("#plane-rows").value), square_mm: Number($("#plane-square").value) }));
    }
    $("#plane-status").textContent = `fitting the plane from ${lasers.length} poses…`;
    try {
      const plane = await api(`/v1/models/${encodeURIComponent(id)}/laser-plane`, { method: "POST", body: form });
      $("#plane-status").textContent = `plane fitted: RMS ${fmt(plane.rms_mm, 3)} mm over ${plane.points} points`;
      planePhotos = lasers;
      await showPlane(plane);
      await loadModels(id);
      selectTab("plane");
    } catch (err) {
      $("#plane-status").textContent = "plane refused";
      throw err;
    }
  });
});

async function showPlane(plane) {
  $("#plane-result").hidden = false;
  $("#plane-warnings").innerHTML = (plane.warnings || []).map((w) => `<div class="warn"><b>${esc(w.code.replace(/_/g, " "))}</b>: ${esc(w.message)}</div>`).join("");
  const u = plane.u;
  $("#plane-table").innerHTML = `
    <tr><th>camera frame</th><td>n = ${vec(plane.n_c, 5)}, d = ${fmt(plane.d_c, 3)} mm</td></tr>
    <tr><th>uncertainty (1 σ)</th><td>${u ? `normal ${fmt(u.angle_deg, 4)}°, d ${fmt(u.d_mm, 3)} mm` : "–"}</td></tr>
    <tr><th>nozzle frame</th><td>${plane.n ? `n = ${vec(plane.n, 5)}, d = ${fmt(plane.d, 3)} mm, ${fmt(plane.elevation_deg, 2)}° to the work surface` : "when the model has a pose (Pose tab)"}</td></tr>
    <tr><th>rays to the plane</th><td>${fmt(plane.ray_angle_deg, 1)}°</td></tr>
    <tr><th>fit</th><td>RMS ${fmt(plane.rms_mm, 4)} mm over ${plane.points} points, ${plane.outliers} left out</td></tr>`;
  const rows = $("#plane-poses");
  rows.innerHTML = plane.per_image.map((r, i) => `<tr class="${r.reason ? "rejected" : "used"}">
    <td><button type="button" class="link" data-pose="${i}">${esc(r.file)}</button></td><td>${esc(r.board_file || "–")}</td>
    <td class="num">${r.used}</td><td class="num">${fmt(r.offset_mm, 3)}</td><td class="num">${fmt(r.residual_mm, 3)}</td>
    <td>${esc(r.line_source || "–")}</td><td>${r.reason ? `left out: ${esc(r.reason)}` : "used"}</td></tr>`).join("");
  rows.querySelectorAll("button[data-pose]").forEach((b) => b.addEventListener("click", () => guarded(() => showPlanePose(plane, Number(b.dataset.pose)))));
  const first = plane.per_image.findIndex((r) => r.line_px);
  if (first >= 0) await showPlanePose(plane, first);
}

async function showPlanePose(plane, i) {
  const r = plane.per_image[i], file = planePhotos[i];
  if (!file) return;
  const bitmap = await createImageBitmap(file);
  const c = $("#plane-canvas"), ctx = c.getContext("2d");
  c.width = bitmap.width; c.height = bitmap.height;
  ctx.drawImage(bitmap, 0, 0);
  const lw = Math.max(2, c.width / 400);
  if (r.board_outline_px) {
    ctx.strokeStyle = BLUE; ctx.lineWidth = lw;
    ctx.beginPath();
    r.board_outline_px.forEach(([x, y], k) => (k ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
    ctx.closePath(); ctx.stroke();
  }
  if (r.line_px) {
    ctx.strokeStyle = GREEN; ctx.lineWidth = lw;
    ctx.beginPath(); ctx.moveTo(...r.line_px[0]); ctx.lineTo(...r.line_px[1]); ctx.stroke();
  }
  $("#plane-figure").hidden = false;
  $("#plane-caption").textContent = r.reason
    ? `${r.file}: left out: ${r.reason}`
    : `${r.file}: ${r.used} points on the board, ${fmt(r.offset_mm, 3)} mm from the plane (line from the ${r.line_source})`;
  c.setAttribute("aria-label", `Board outline and fitted line over ${r.file}`);
  c.dataset.pose = String(i);
}
