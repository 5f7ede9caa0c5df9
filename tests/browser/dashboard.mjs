// The dashboard in headless Chromium (Debian's, driven by playwright-core): the real binary
// serves it; the test calibrates through the page, streams bead frames without a pose (width in
// px), sets the pose, streams them again (mm), and finds every control by its role and
// accessible name. Screenshots go to $WELDVISION_TEST_OUT.
//
// Usage: WELDVISION_BIN=target/debug/weldvision node tests/browser/dashboard.mjs
import { chromium } from "playwright-core";
import { spawn, execFileSync } from "node:child_process";
import { existsSync, mkdtempSync, mkdirSync, readdirSync, readFileSync, rmSync } from "node:fs";
import { tmpdir } from "node:os";
import { join, resolve } from "node:path";
import assert from "node:assert/strict";

const BIN = resolve(process.env.WELDVISION_BIN || "target/debug/weldvision");
const OUT = resolve(process.env.WELDVISION_TEST_OUT || "out/browser");
const CHROMIUM = process.env.CHROMIUM || "/usr/bin/chromium";
mkdirSync(OUT, { recursive: true });
const work = mkdtempSync(join(tmpdir(), "weldvision-browser-"));
const step = (what) => console.log(`-- ${what}`);

// The dashboard renders after the event the test waits for: the plots on the next animation
// frame, the frame view once its bitmap decodes, lists and details once their fetch returns. An
// assertion about what the page shows therefore runs again until it holds or `ms` pass (never a
// fixed sleep); past the deadline it fails with its own message and values, the state it last saw,
// and what `context` (if given) reads then. Only assertion failures are retried.
async function eventually(check, { ms = 15000, context } = {}) {
  const deadline = Date.now() + ms;
  for (;;) {
    try {
      return await check();
    } catch (e) {
      if (!(e instanceof assert.AssertionError) || Date.now() >= deadline) {
        if (e instanceof assert.AssertionError) {
          const seen = `\n(still so after waiting ${ms} ms${context ? `; ${await context().catch((c) => c.message)}` : ""})`;
          e.message += seen;
          // The stack (what the error prints) was written with the message before this.
          if (e.stack) e.stack = e.stack.replace(/\n    at /, `${seen}\n    at `);
        }
        throw e;
      }
    }
    await new Promise((r) => setTimeout(r, 50));
  }
}

// Synthetic data with known truth: 12 chessboard views, 12 bead frames with their torch camera.
const VIEWS = 12, FRAMES = 12;
execFileSync(BIN, ["synth", "calib", join(work, "calib"), "--views", String(VIEWS)], { stdio: "inherit" });
execFileSync(BIN, ["synth", "bead", join(work, "bead"), "--frames", String(FRAMES)], { stdio: "inherit" });

const port = 21000 + Math.floor(Math.random() * 20000);
const base = `http://127.0.0.1:${port}`;
const server = spawn(BIN, ["serve", "--addr", `127.0.0.1:${port}`, "--data", join(work, "data")], {
  stdio: ["ignore", "inherit", "inherit"],
  env: { ...process.env, RUST_LOG: "warn" },
});
let browser, page;
const cleanup = async () => {
  if (browser) await browser.close().catch(() => {});
  server.kill();
  rmSync(work, { recursive: true, force: true });
};

try {
  for (let i = 0; ; i++) {
    try { if ((await fetch(`${base}/readyz`)).ok) break; } catch { /* not up yet */ }
    if (i > 200) throw new Error("the service did not become ready");
    await new Promise((r) => setTimeout(r, 100));
  }
  // The torch camera's intrinsics (its pose is set through the page below).
  const intrinsics = readFileSync(join(work, "bead", "intrinsics.json"), "utf8");
  const torch = await (await fetch(`${base}/v1/models`, { method: "POST", headers: { "content-type": "application/json" }, body: intrinsics })).json();
  assert.ok(torch.id, JSON.stringify(torch));

  browser = await chromium.launch({
    executablePath: CHROMIUM,
    headless: true,
    args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
  });
  page = await browser.newPage({ viewport: { width: 1280, height: 800 } });
  const consoleErrors = [];
  page.on("pageerror", (e) => consoleErrors.push(e.message));
  page.on("console", (m) => m.type() === "error" && consoleErrors.push(m.text()));
  await page.goto(base + "/");
  await page.getByRole("heading", { name: "Camera models" }).waitFor();

  step("an API refusal is shown as its problem detail");
  await page.getByRole("tab", { name: "Calibrate" }).click();
  const calib = page.getByRole("tabpanel", { name: "Calibrate" });
  const images = readdirSync(join(work, "calib")).filter((f) => f.endsWith(".png")).sort().map((f) => join(work, "calib", f));
  assert.equal(images.length, VIEWS);
  await calib.getByLabel("Calibration images").setInputFiles(images.slice(0, 1));
  await calib.getByRole("button", { name: "Calibrate" }).click();
  const alert = page.getByRole("alert");
  await alert.waitFor({ state: "visible" });
  const refusal = await alert.textContent();
  assert.match(refusal, /view|image/i, refusal);
  assert.doesNotMatch(refusal, /at .*\.js|TypeError|undefined/, refusal);

  step("calibrate through the page");
  await calib.getByLabel("Calibration images").setInputFiles(images);
  await calib.getByLabel("Inner corners across").fill("9");
  await calib.getByLabel("Inner corners down").fill("6");
  await calib.getByLabel("Square size (mm)").fill("20");
  await calib.getByLabel("Model name").fill("synthetic wide-angle");
  await calib.getByRole("button", { name: "Calibrate" }).click();
  await calib.getByRole("status").filter({ hasText: "calibrated" }).waitFor({ timeout: 120000 });
  // "calibrated" shows before the page reloads the model list and shows the new model, which
  // draws its calibration again (and hides the view figure): wait for that before clicking a view.
  await eventually(async () => {
    const shown = await page.evaluate(() => document.querySelector("#model-detail h2")?.textContent ?? "(no model shown)");
    assert.match(shown, /^synthetic wide-angle /, `the model list reloaded with the new model shown (${shown})`);
  });
  assert.equal(await alert.isVisible(), false, "no error after a good calibration");
  const chart = calib.getByRole("img", { name: /Reprojection error per view/ });
  await chart.locator("canvas").first().waitFor();
  assert.equal(await chart.getAttribute("data-views"), String(VIEWS), "one bar per view");
  const coverage = calib.getByRole("img", { name: /Corner coverage map: \d+ %/ });
  await coverage.waitFor();
  // The calibration's expected projection uncertainty, cell by cell (API.md "Uncertainty").
  await calib.getByRole("img", { name: /Projection uncertainty map: median \d+\.\d+ px, \d+ cells poorly constrained/ }).waitFor();
  await eventually(async () =>
    assert.equal(await calib.getByRole("table", { name: "Calibration views" }).locator("tbody tr").count(), VIEWS, "one row per view"));
  // Each view says which detector found it (a chessboard set: the classic detector or SB).
  assert.match(await calib.getByRole("table", { name: "Calibration views" }).locator("tbody tr").first().innerText(), /chessboard_(classic|sb)/);
  await calib.getByRole("button", { name: "view 1", exact: true }).click();
  await calib.getByRole("img", { name: "View 1 with its detected corners and residuals" }).waitFor();
  await page.screenshot({ path: join(OUT, "calibrate.png"), fullPage: true });

  step("stream the bead frames to the torch camera before its pose is set: width in px, edge curves drawn");
  await page.getByRole("tab", { name: "Live" }).click();
  const live = page.getByRole("tabpanel", { name: "Live" });
  const frames = readdirSync(join(work, "bead")).filter((f) => f.endsWith(".jpg")).sort().map((f) => join(work, "bead", f));
  assert.equal(frames.length, FRAMES);
  const seeds = readFileSync(join(work, "bead", "seeds.txt"), "utf8").trim();
  assert.equal((await (await fetch(`${base}/v1/models/${torch.id}`)).json()).pose ?? null, null, "imported from intrinsics only: no pose yet");
  await live.getByLabel("Model", { exact: true }).selectOption(torch.id);
  await live.getByLabel("Frames", { exact: true }).setInputFiles(join(work, "bead"));
  await live.getByLabel("Seeds u1,v1,u2,v2 (px)").fill(seeds);
  await live.getByRole("button", { name: "Start" }).click();
  await live.getByRole("status").filter({ hasText: "done" }).waitFor({ timeout: 60000 });
  const pxPlot = live.getByRole("img", { name: "Width and confidence over frames" });
  // What the stream says about itself, for a failure message.
  const liveState = async () => `status "${await live.locator("#live-status").textContent()}", `
    + `frames measured ${await live.locator("#stat-measured").textContent()}, errors ${await live.locator("#stat-errors").textContent()}`;
  // The plots redraw on the animation frame after the last measurement, which may come after
  // "done" shows: wait for the plot to hold every frame's point.
  // Every synthetic frame shows the bead, so every frame gives a width in pixels.
  await eventually(async () => {
    const pxPoints = Number(await pxPlot.getAttribute("data-points"));
    assert.equal(pxPoints, FRAMES, `every frame gave a width point in px without a pose (${pxPoints})`);
  }, { context: liveState });
  const yLabel = await pxPlot.getAttribute("data-y-label");
  assert.match(yLabel, /\bpx\b/, `the width axis says px (${yLabel})`);
  assert.match(await pxPlot.locator(".u-legend").textContent(), /width \(px\)/, "the legend says px");
  await live.locator("#live-warnings").filter({ hasText: "no_pose" }).waitFor();
  assert.equal(await live.locator("#stat-width-unit").textContent(), "px");
  const figure = async (id) => Number((await live.locator(id).textContent()).split("±")[0]);
  const [pxMean, pxMin, pxMax] = [await figure("#stat-width"), await figure("#stat-width-min"), await figure("#stat-width-max")];
  assert.ok(pxMean > 10 && pxMin <= pxMean && pxMean <= pxMax, `width ${pxMean} px within ${pxMin}–${pxMax} px`);
  assert.ok(Number.isFinite(await figure("#stat-width-ripple")), "a ripple in px");
  // The frame view draws once the frame's bitmap decodes, after its measurement: wait for it.
  await eventually(async () => {
    const sections = Number(await live.locator("#live-canvas").getAttribute("data-sections"));
    assert.ok(sections > 5, `the edge curves and their measuring sections were drawn (${sections} sections)`);
  });
  // The profile plot redraws on the same animation frame as the width plot.
  await eventually(async () => {
    const profilePoints = Number(await live.getByRole("img", { name: "Width profile of the latest frame" }).getAttribute("data-points"));
    assert.ok(profilePoints > 5, `the latest frame's width profile was plotted (${profilePoints} points)`);
  });
  await page.screenshot({ path: join(OUT, "live-px.png"), fullPage: true });

  step("set the pose of the torch camera through the page");
  await page.getByRole("tab", { name: "Pose" }).click();
  const pose = page.getByRole("tabpanel", { name: "Pose" });
  await pose.getByLabel("Model", { exact: true }).selectOption(torch.id);
  await pose.getByLabel("Working-position image").setInputFiles(join(work, "bead", "pose", "working.png"));
  const machine = JSON.parse(readFileSync(join(work, "bead", "pose", "machine.json"), "utf8"));
  const pattern = JSON.parse(readFileSync(join(work, "bead", "pose", "pattern.json"), "utf8"));
  await pose.getByLabel("CNC at grid origin, x y z (mm)").fill(machine.cnc_origin.join(" "));
  await pose.getByLabel("CNC at capture, x y z (mm)").fill(machine.cnc_capture.join(" "));
  await pose.getByLabel("Grid to machine axes").fill(machine.grid_to_machine || "");
  await pose.getByLabel("Pattern", { exact: true }).selectOption(pattern.kind);
  await pose.getByLabel("Inner corners across").fill(String(pattern.cols));
  await pose.getByLabel("Inner corners down").fill(String(pattern.rows));
  await pose.getByLabel("Square size (mm)").fill(String(pattern.square_mm));
  await pose.getByRole("button", { name: "Set pose" }).click();
  await pose.getByRole("status").filter({ hasText: "pose set" }).waitFor({ timeout: 60000 });
  // "pose set" shows before the page fetches the model and fills the pose table.
  await eventually(async () => {
    const poseText = await pose.getByRole("table", { name: "Pose" }).textContent();
    assert.match(poseText, /Euler/);
  });
  await pose.getByRole("img", { name: /Grid origin and axes over working\.png/ }).waitFor();
  // Then it reloads the model list, shows this model with its pose and selects the Pose tab once
  // more: wait for that before leaving the tab, or the late switch hides the Live tab again.
  await eventually(async () => {
    const shown = await page.evaluate(() => {
      const pose = [...document.querySelectorAll("#model-detail th")].find((th) => th.textContent === "pose");
      return `${document.querySelector("#model-detail h2")?.textContent ?? "(no model shown)"}; pose: ${pose?.nextElementSibling?.textContent ?? "(none)"}`;
    });
    assert.ok(shown.startsWith(`${torch.name} `) && shown.includes("; pose: camera at"), `the model list reloaded with the posed model shown (${shown})`);
  });
  await page.screenshot({ path: join(OUT, "pose.png"), fullPage: true });

  step("stream the bead frames and watch the width plot fill");
  await page.getByRole("tab", { name: "Live" }).click();
  await live.getByLabel("Model", { exact: true }).selectOption(torch.id);
  await live.getByLabel("Frames", { exact: true }).setInputFiles(join(work, "bead"));
  await live.getByLabel("Seeds u1,v1,u2,v2 (px)").fill(seeds);
  await live.getByRole("button", { name: "Start" }).click();
  await live.getByRole("status").filter({ hasText: "done" }).waitFor({ timeout: 60000 });
  const plot = live.getByRole("img", { name: "Width and confidence over frames" });
  // The plot redraws on the animation frame after the last measurement, which may come after
  // "done" shows. The figures below are written with each measurement, so they are final by then.
  await eventually(async () => {
    const points = Number(await plot.getAttribute("data-points"));
    assert.equal(points, FRAMES, `every frame gave a width point (${points})`);
  }, { context: liveState });
  // "5.82 ± 0.004" when the model carries its uncertainty, "5.82" when not.
  const [width, u] = (await live.locator("#stat-width").textContent()).split("±").map(Number);
  const truth = JSON.parse(readFileSync(join(work, "bead", "truth.json"), "utf8"));
  assert.ok(Math.abs(width - truth[FRAMES - 1].width_mm) < 0.05, `last width ${width} vs ${truth[FRAMES - 1].width_mm}`);
  assert.ok(u === undefined || (u >= 0 && u < 0.1), `the width's ± ${u} mm`);
  assert.equal(await live.locator("#stat-width-unit").textContent(), "mm", "with a pose the figures are in mm");
  assert.equal(await plot.getAttribute("data-y-label"), "width (mm)");
  await page.screenshot({ path: join(OUT, "live.png"), fullPage: true });

  step("keep a stream as a weld record and read it in the Welds tab");
  await live.getByLabel("Weld id").fill("P-1/seam-1");
  await live.getByLabel("Part").fill("P-1");
  // Every true width is above 5 mm: one event over the whole weld, verdict fail.
  assert.ok(truth.every((t) => t.width_mm > 5.1), "the bead is wider than the band");
  await live.getByLabel("Width tolerance lo,hi (mm)").fill("4,5");
  await live.getByRole("button", { name: "Start" }).click();
  await live.getByRole("status").filter({ hasText: "weld P-1/seam-1: fail, 1 events" }).waitFor({ timeout: 60000 });
  await page.getByRole("tab", { name: "Welds" }).click();
  const welds = page.getByRole("tabpanel", { name: "Welds" });
  await welds.getByRole("button", { name: "P-1/seam-1" }).click();
  const weldPlot = welds.getByRole("img", { name: "Width along the seam with its tolerance band" });
  // The record's detail draws once its frames are fetched.
  await eventually(async () => {
    const weldPoints = Number(await weldPlot.getAttribute("data-points"));
    assert.equal(weldPoints, FRAMES, `one point per frame (${weldPoints})`);
  }, { context: async () => `the record says "${await welds.locator("#weld-title").textContent()}"` });
  await eventually(async () => assert.equal(await weldPlot.getAttribute("data-events"), "1", "the event shaded"));
  await eventually(async () => assert.match(await welds.getByRole("table", { name: "Weld statistics" }).textContent(), /width_mm/));
  await eventually(async () =>
    assert.equal(await welds.getByRole("table", { name: "Out-of-tolerance events" }).locator("tbody tr").count(), 1, "one event row"));
  await page.screenshot({ path: join(OUT, "welds.png"), fullPage: true });
  await page.getByRole("tab", { name: "Live" }).click();
  for (const field of ["Weld id", "Part", "Width tolerance lo,hi (mm)"]) await live.getByLabel(field).fill("");

  step("watch a session another client feeds");
  const feeder = spawn(BIN, ["bench-stream", "--url", `ws://127.0.0.1:${port}/v1/stream`, "--model", torch.id,
    "--seeds", readFileSync(join(work, "bead", "seeds.txt"), "utf8").trim(), "--count", "200", "--rate", "20", join(work, "bead")],
    { stdio: ["ignore", "ignore", "inherit"] });
  try {
    let fed;
    for (let i = 0; ; i++) {
      [fed] = await (await fetch(`${base}/v1/sessions`)).json();
      if (fed) break;
      if (i > 100) throw new Error("the feeding client did not start a session");
      await new Promise((r) => setTimeout(r, 100));
    }
    await live.getByRole("button", { name: "Refresh sessions" }).click();
    // The list refills once its fetch returns; until then it holds the Live tab's earlier answer
    // ("no session is running"), and watching that would be refused.
    const sessionChoice = live.getByLabel("Running session");
    await eventually(async () => {
      const offered = await sessionChoice.locator("option").evaluateAll((os) => os.map((o) => o.value));
      assert.equal(offered[0], fed.session_id, `the running session is offered first (${JSON.stringify(offered)})`);
    });
    await sessionChoice.selectOption({ index: 0 });
    await live.getByRole("button", { name: "Watch" }).click();
    await live.getByRole("status").filter({ hasText: "watching" }).waitFor();
    await eventually(async () => {
      const watched = Number(await live.getByRole("img", { name: "Width and confidence over frames" }).getAttribute("data-points"));
      assert.ok(watched >= 10, `the watched session's widths were plotted (${watched} points)`);
    }, { ms: 30000, context: liveState });
    await page.screenshot({ path: join(OUT, "watch.png"), fullPage: true });
  } finally {
    feeder.kill();
  }

  step("fit the light plane from real board photos, no pose: the plane, its uncertainty, each pose's line drawn");
  // ../shared/data beside the repository (or $WELDVISION_TEST_DATA): the green-line chessboard set.
  const boardSet = [process.env.WELDVISION_TEST_DATA, resolve("../shared/data"), resolve("../../../shared/data")]
    .filter(Boolean).map((d) => join(d, "laser-plane-board")).find((d) => existsSync(d));
  if (!boardSet) {
    if (process.env.CI) throw new Error("laser-plane-board is missing (set WELDVISION_TEST_DATA)");
    console.log("== SKIPPED the light-plane step: laser-plane-board not found (set WELDVISION_TEST_DATA)");
  } else {
    const rig = await (await fetch(`${base}/v1/models`, { method: "POST", headers: { "content-type": "application/json" }, body: JSON.stringify({
      name: "green line rig", image_size: { width: 640, height: 480 },
      K: [[514.41205, 0, 329.83671], [0, 685.92876, 237.71471], [0, 0, 1]], dist: [-0.350373, 0.158447, 0.000735, -0.000231, 0],
    }) })).json();
    // Made through the API, not the page: read the model list again.
    await page.reload();
    await page.getByRole("heading", { name: "Camera models" }).waitFor();
    await page.getByRole("tab", { name: "Light plane" }).click();
    const lp = page.getByRole("tabpanel", { name: "Light plane" });
    await lp.getByLabel("Model").selectOption(rig.id);
    await lp.getByLabel("Photos with the line").setInputFiles([0, 1, 2, 3, 4, 5].map((i) => join(boardSet, `${i}_right.jpg`)));
    await lp.getByLabel("Pattern").selectOption("chessboard");
    await lp.getByLabel("Corners (dots) across").fill("8");
    await lp.getByLabel("Corners (dots) down").fill("6");
    await lp.getByLabel("Square (spacing), mm").fill("40");
    await lp.getByRole("button", { name: "Fit the light plane" }).click();
    await lp.getByRole("status").filter({ hasText: "plane fitted" }).waitFor({ timeout: 60000 });
    const table = lp.getByRole("table", { name: "Light plane", exact: true });
    await eventually(async () => {
      const text = await table.textContent();
      assert.match(text, /normal [0-9.]+°, d [0-9.]+ mm/, "the plane's uncertainty is shown");
      assert.match(text, /when the model has a pose/, "no pose: no nozzle frame yet");
    });
    const poses = lp.getByRole("table", { name: "Board poses" }).locator("tbody tr");
    await eventually(async () => assert.equal(await poses.count(), 6, "one row per pose"));
    await eventually(async () => assert.match(await lp.getByRole("img", { name: /Board outline and fitted line over 0_right.jpg/ }).getAttribute("aria-label"), /0_right/));
    await lp.getByRole("button", { name: "3_right.jpg" }).click();
    await eventually(async () => assert.equal(await page.locator("#plane-canvas").getAttribute("data-pose"), "3"));
    await page.screenshot({ path: join(OUT, "light-plane.png"), fullPage: true });
    assert.equal((await fetch(`${base}/v1/models/${rig.id}`, { method: "DELETE" })).status, 204);
    // The page's model list was read before the delete: read it again.
    await page.reload();
    await page.getByRole("heading", { name: "Camera models" }).waitFor();
  }

  step("calibrate a camera on a robot from real images and its poses file: the views, the rejected ones, the axes drawn");
  const handEyeSet = [process.env.WELDVISION_TEST_DATA, resolve("../shared/data"), resolve("../../../shared/data")]
    .filter(Boolean).map((d) => join(d, "handeye-webcam")).find((d) => existsSync(d));
  if (!handEyeSet) {
    if (process.env.CI) throw new Error("handeye-webcam is missing (set WELDVISION_TEST_DATA)");
    console.log("== SKIPPED the robot step: handeye-webcam not found (set WELDVISION_TEST_DATA)");
  } else {
    const names = readdirSync(handEyeSet).filter((f) => f.endsWith(".png")).sort();
    const form = new FormData();
    for (const n of names) form.append("images", new Blob([readFileSync(join(handEyeSet, n))]), n);
    form.append("pattern", JSON.stringify({ kind: "chessboard", cols: 4, rows: 7, square_mm: 33 }));
    form.append("name", "arm webcam");
    const cam = await (await fetch(`${base}/v1/models/calibrate`, { method: "POST", body: form })).json();
    assert.ok(cam.id, JSON.stringify(cam));
    await page.reload();
    await page.getByRole("heading", { name: "Camera models" }).waitFor();
    await page.getByRole("tab", { name: "Robot" }).click();
    const rb = page.getByRole("tabpanel", { name: "Robot" });
    await rb.getByLabel("Model").selectOption(cam.id);
    await rb.getByLabel("Grid images").setInputFiles(names.map((n) => join(handEyeSet, n)));
    await rb.getByLabel("Robot poses (JSON or CSV)").setInputFiles(join(handEyeSet, "poses.json"));
    await rb.getByRole("button", { name: "Calibrate hand-eye" }).click();
    await rb.getByRole("status").filter({ hasText: "hand-eye set" }).waitFor({ timeout: 60000 });
    const views = rb.getByRole("table", { name: "Hand-eye views" }).locator("tbody tr");
    await eventually(async () => assert.equal(await views.count(), names.length, "one row per view"));
    await eventually(async () => assert.equal(await views.filter({ hasText: "left out" }).count(), 2, "views 007 and 008 left out"));
    await eventually(async () => assert.match(await rb.getByRole("table", { name: "Hand-eye result" }).textContent(), /camera in the flange/));
    await eventually(async () => assert.match(await page.locator("#robot-canvas").getAttribute("aria-label"), /axes over color_image001.png/));
    await page.screenshot({ path: join(OUT, "robot.png"), fullPage: true });
    assert.equal((await fetch(`${base}/v1/models/${cam.id}`, { method: "DELETE" })).status, 204);
    await page.reload();
    await page.getByRole("heading", { name: "Camera models" }).waitFor();
  }

  step("the same page on a 1024×768 tablet");
  await page.setViewportSize({ width: 1024, height: 768 });
  await page.screenshot({ path: join(OUT, "live-tablet.png"), fullPage: true });
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  assert.ok(overflow <= 0, `no sideways scrolling at 1024 px (${overflow} px too wide)`);

  step("models: detail with the pose, exports, delete with confirmation");
  await page.setViewportSize({ width: 1280, height: 800 });
  await page.getByRole("tab", { name: "Models" }).click();
  const models = page.getByRole("tabpanel", { name: "Models" });
  await models.getByRole("button", { name: "virtual torch camera (no pose)" }).click();
  await models.getByRole("table", { name: /Model virtual torch/ }).filter({ hasText: "camera at" }).waitFor();
  for (const name of ["Export JSON", "Export OpenCV YAML", "Export ROS YAML"]) {
    const href = await models.getByRole("button", { name }).getAttribute("href");
    assert.equal((await fetch(base + href)).status, 200, name);
  }
  await models.getByRole("button", { name: "synthetic wide-angle" }).click();
  await models.getByRole("heading", { name: /synthetic wide-angle/ }).waitFor();
  page.once("dialog", (d) => d.dismiss());
  await models.getByRole("button", { name: "Delete model" }).click();
  assert.equal(await models.getByRole("table", { name: "Camera models" }).locator("tbody tr").count(), 2, "dismissed: kept");
  page.once("dialog", (d) => d.accept());
  await models.getByRole("button", { name: "Delete model" }).click();
  await eventually(async () =>
    assert.equal(await models.getByRole("table", { name: "Camera models" }).locator("tbody tr").count(), 1, "accepted: deleted"));
  await page.screenshot({ path: join(OUT, "models.png"), fullPage: true });

  step("a service with tokens: the page asks for one, then works with it");
  const port2 = port + 1;
  const TOKEN = "admin-browser-0123456789abcdef";
  const guarded = spawn(BIN, ["serve", "--addr", `127.0.0.1:${port2}`, "--data", join(work, "data2"), `--tokens=admin:${TOKEN}`],
    { stdio: ["ignore", "inherit", "inherit"], env: { ...process.env, RUST_LOG: "warn" } });
  try {
    for (let i = 0; ; i++) {
      try { if ((await fetch(`http://127.0.0.1:${port2}/readyz`)).ok) break; } catch { /* not up yet */ }
      if (i > 200) throw new Error("the second service did not become ready");
      await new Promise((r) => setTimeout(r, 100));
    }
    await page.evaluate(() => localStorage.removeItem("weldvision-token"));
    await page.goto(`http://127.0.0.1:${port2}/`);
    await page.getByRole("alert").filter({ hasText: "needs a token" }).waitFor();
    await page.getByLabel("API token").fill(TOKEN);
    await page.getByLabel("API token").press("Enter");
    await page.getByLabel("API token").blur();
    await page.getByText("No models yet").waitFor();
    assert.equal(await page.getByRole("alert").isVisible(), false, "the token was accepted");
  } finally {
    guarded.kill();
  }

  assert.deepEqual(consoleErrors.filter((e) => !/400|401|422|Bad Request|Unauthorized|Unprocessable/.test(e)), [], "no script errors");
  console.log(`browser test passed; screenshots in ${OUT}`);
  await cleanup();
} catch (e) {
  console.error(e);
  // What the page showed when it failed.
  if (page) await page.screenshot({ path: join(OUT, "failure.png"), fullPage: true }).catch(() => {});
  await cleanup();
  process.exit(1);
}
