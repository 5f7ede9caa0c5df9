// The Welds tab: weld records with their verdicts, one record's width (and depth) along the seam
// with the tolerance band and the out-of-tolerance events shaded, its statistics, its CSV.
// Uses app.js's helpers ($, api, guarded, fmt, esc, withAuth, colours) and uPlot; only the public API.
"use strict";

let weldsCursor = null, weldPlot = null, weldDepthPlot = null;

/// The list, from the first page (or the next one with `more`).
async function loadWelds(more = false) {
  const q = new URLSearchParams({ limit: "50" });
  const part = $("#welds-part").value.trim(), verdict = $("#welds-verdict").value;
  if (part) q.set("part", part);
  if (verdict) q.set("verdict", verdict);
  if (more && weldsCursor) q.set("cursor", weldsCursor);
  const page = await api(`/v1/welds?${q}`);
  weldsCursor = page.next;
  const rows = page.items.map((w) => `<tr class="${esc(w.verdict || w.status)}">
    <td><button type="button" class="link" data-weld="${esc(w.weld_id)}">${esc(w.weld_id)}</button></td>
    <td>${esc(w.part || "")}</td><td>${esc(w.started_at)}</td><td>${esc(w.status)}</td>
    <td>${esc(w.verdict || "–")}</td><td class="num">${w.frames}</td><td class="num">${w.events.length}</td></tr>`).join("");
  const body = $("#weld-rows");
  body.innerHTML = more ? body.innerHTML + rows : rows;
  $("#no-welds").hidden = body.children.length > 0;
  $("#welds-more").hidden = !weldsCursor;
  body.querySelectorAll("button[data-weld]").forEach((b) =>
    b.addEventListener("click", () => guarded(() => showWeld(b.dataset.weld))));
}
$("#welds-form").addEventListener("submit", (e) => { e.preventDefault(); guarded(() => loadWelds()); });
$("#welds-more").addEventListener("click", () => guarded(() => loadWelds(true)));

const weldPath = (id) => `/v1/welds/${encodeURIComponent(id)}`;

/// Every stored frame of a record, page by page.
async function weldFrames(id) {
  const frames = [];
  let from = 0;
  for (;;) {
    const page = await api(`${weldPath(id)}/measurements?from_seq=${from}&limit=10000`);
    frames.push(...page.items);
    if (page.next_seq == null) return frames;
    from = page.next_seq;
  }
}

/// Position along the seam of each frame: the machine path from the first reading (mm), or the
/// frame number when the frames carried no `cnc`.
function seamPositions(frames) {
  if (!frames.length || frames.some((f) => !f.cnc)) return { xs: frames.map((f, i) => i), label: "frame" };
  let along = 0;
  const xs = frames.map((f, i) => {
    if (i > 0) along += Math.hypot(...f.cnc.map((v, k) => v - frames[i - 1].cnc[k]));
    return along;
  });
  return { xs, label: "along the seam (mm, machine path)" };
}

/// uPlot plugin shading [x0, x1] ranges over the plot area.
function shade(ranges) {
  return {
    hooks: {
      drawSeries: [(u, si) => {
        if (si !== 1) return;
        const ctx = u.ctx;
        ctx.save();
        ctx.fillStyle = "rgba(217, 83, 79, 0.18)";
        for (const [a, b] of ranges) {
          const x0 = u.valToPos(a, "x", true), x1 = u.valToPos(b, "x", true);
          ctx.fillRect(x0, u.bbox.top, Math.max(x1 - x0, 2), u.bbox.height);
        }
        ctx.restore();
      }],
    },
  };
}

function plotAlong(el, xs, label, ys, unit, band, events) {
  const lo = band ? xs.map(() => band[0]) : [], hi = band ? xs.map(() => band[1]) : [];
  const series = [{ label }, { label: unit, stroke: BLUE, width: 1.5 }];
  const data = [xs, ys];
  if (band) {
    series.push({ label: "tolerance low", stroke: RED, dash: [6, 4], points: { show: false } },
      { label: "tolerance high", stroke: RED, dash: [6, 4], points: { show: false } });
    data.push(lo, hi);
  }
  el.innerHTML = "";
  el.dataset.points = String(ys.filter((y) => y != null).length);
  el.dataset.events = String(events.length);
  return new uPlot({
    width: Math.min(900, el.parentElement.clientWidth - 20 || 800), height: 220,
    scales: { x: { time: false } },
    axes: [{ label }, { label: unit, size: 60 }],
    series,
    bands: band ? [{ series: [3, 2], fill: "rgba(46, 204, 113, 0.10)" }] : [],
    plugins: [shade(events)],
  }, data, el);
}

async function showWeld(id) {
  const w = await api(weldPath(id));
  const frames = await weldFrames(id);
  $("#weld-detail").hidden = false;
  $("#weld-title").textContent = `${w.weld_id}${w.part ? ` (part ${w.part})` : ""}: ${w.verdict || w.status}, ${w.frames} frames (${w.doubtful} doubtful), model revision ${w.model_revision}`;
  const { xs, label } = seamPositions(frames);
  const xOf = (seq) => { const i = frames.findIndex((f) => f.seq === seq); return i < 0 ? null : xs[i]; };
  const ranges = (q) => w.events.filter((e) => e.quantity === q)
    .map((e) => [xOf(e.from_seq), xOf(e.to_seq == null ? frames[frames.length - 1].seq : e.to_seq)])
    .filter(([a, b]) => a != null && b != null);
  weldPlot && weldPlot.destroy();
  weldPlot = plotAlong($("#weld-plot"), xs, label, frames.map((f) => (f.doubtful ? null : f.width_mm)), "width (mm)", w.tolerance.width_mm, ranges("width_mm"));
  weldDepthPlot && weldDepthPlot.destroy();
  weldDepthPlot = null;
  const depth = frames.map((f) => (f.doubtful ? null : f.max_depth_mm));
  $("#weld-depth-plot").hidden = depth.every((d) => d == null);
  if (!$("#weld-depth-plot").hidden) {
    weldDepthPlot = plotAlong($("#weld-depth-plot"), xs, label, depth, "max depth (mm)", w.tolerance.max_depth_mm, ranges("max_depth_mm"));
  }
  $("#weld-stats").innerHTML = `<tr><th>quantity</th><th class="num">n</th><th class="num">mean</th><th class="num">min</th><th class="num">max</th><th class="num">std</th><th class="num">p05</th><th class="num">p95</th></tr>` +
    Object.entries(w.stats).map(([q, s]) => `<tr><th>${esc(q)}</th><td class="num">${s.n}</td>${["mean", "min", "max", "std", "p05", "p95"].map((k) => `<td class="num">${fmt(s[k], 3)}</td>`).join("")}</tr>`).join("");
  const unitOf = label === "frame" ? "frame index" : "mm along";
  $("#event-from").textContent = `from (${unitOf})`;
  $("#event-to").textContent = `to (${unitOf})`;
  $("#event-rows").innerHTML = w.events.map((e) => `<tr><td>${esc(e.quantity)}</td><td class="num">${e.from_seq}</td><td class="num">${e.to_seq == null ? "open" : e.to_seq}</td>
    <td class="num">${fmt(xOf(e.from_seq), 1)}</td><td class="num">${fmt(e.to_seq == null ? null : xOf(e.to_seq), 1)}</td><td class="num">${fmt(e.worst, 3)}</td></tr>`).join("");
  const csv = $("#weld-csv");
  csv.setAttribute("download", `weld-${w.weld_id.replace(/[/:]/g, "_")}.csv`);
  csv.onclick = (ev) => {
    // The token goes in a header, so the file is fetched here rather than by the link.
    ev.preventDefault();
    guarded(async () => {
      const r = await fetch(`${weldPath(id)}/measurements?format=csv`, withAuth());
      if (!r.ok) throw new Error(`the CSV: ${r.status} ${r.statusText}`);
      const url = URL.createObjectURL(await r.blob());
      const a = document.createElement("a");
      a.href = url; a.download = csv.getAttribute("download");
      document.body.appendChild(a); a.click(); a.remove();
      setTimeout(() => URL.revokeObjectURL(url), 10000);
    });
  };
}
