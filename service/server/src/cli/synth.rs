//! `weldvision synth calib`, `bead` and `laser`: synthetic scenes with known truth written to a
//! folder (images, truth.json, camera.json), and the image writers they use.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::{Subcommand, ValueEnum};

use super::{parse_pattern, render_scene};

#[derive(Subcommand)]
pub enum SynthCommand {
    /// Views of a chessboard by a wide-angle camera, with truth.json.
    Calib {
        /// Output folder.
        outdir: PathBuf,
        #[arg(long, default_value_t = 15)]
        views: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Pattern (as for `calibrate`); chessboard or circle grids.
        #[arg(long, default_value = "chessboard:9x6:20")]
        pattern: String,
        /// clean: the wide-angle camera (1024×768, k1 = −0.3), PNG; real (circle grids only):
        /// a 640×512 rig camera, the board before clutter, dark exposure, uneven light, sensor
        /// noise, JPEG (quality 85–90).
        #[arg(long, value_enum, default_value = "clean")]
        look: CalibLook,
    },
    /// A weld-bead sequence seen by the virtual torch camera (JPEG frames), with truth.json,
    /// camera.json (the camera and its pose, ready for POST /v1/models) and the seeds.
    Bead {
        /// Output folder.
        outdir: PathBuf,
        #[arg(long, default_value_t = 100)]
        frames: usize,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The bead's direction in the image, degrees.
        #[arg(long, default_value_t = 0.0)]
        angle: f64,
        /// easy: straight edges, high contrast; harder: rippled edges (±0.12 mm), heat tint,
        /// glare over both edges, a third of the contrast, soft toes, travel blur, vignetting;
        /// random: a look drawn from --seed (polarity, 0.01–0.1 mm/px, orientation, which
        /// overrides --angle, glare and its halo, tint, spatter, noise σ 2–20, JPEG quality
        /// 60–95, width changes up to 0.4 mm a frame), described in look.json.
        #[arg(long, value_enum, default_value = "easy")]
        look: BeadLook,
        /// Frames as a 12-bit HDR weld camera gives them: 16-bit PNGs of linear counts, the
        /// scene in the lowest eighth of full scale, the arc's glare and glow four times as
        /// bright as the 8-bit look's (the edges under them unclipped).
        #[arg(long)]
        hdr: bool,
    },
    /// Laser-line frames at the structured-light paper's geometry (PNG): `plane/` with the
    /// line on the flat surface at tool raises 0, 2, 4, 6 mm (for POST /v1/models/{id}/laser-plane,
    /// offsets [0,2,4,6]), `blocks.png` (the paper's 0.51, 1.23, 2.00, 2.23 mm blocks),
    /// `pool.png` (a 0.38 mm dip), camera.json (ready for POST /v1/models) and truth.json.
    Laser {
        /// Output folder.
        outdir: PathBuf,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The torch camera's frame size for torch/, WIDTHxHEIGHT (same view, more pixels).
        #[arg(long, default_value = "800x600", value_parser = parse_size)]
        torch_size: (usize, usize),
        /// Also write each torch/frames PNG as a JPEG (quality 95) into torch/frames-jpeg.
        #[arg(long)]
        torch_jpeg: bool,
    },
}

/// Renders the scene asked for into its output folder.
pub fn run(command: SynthCommand) -> anyhow::Result<()> {
    match command {
        SynthCommand::Bead {
            outdir,
            frames,
            seed,
            angle,
            look,
            hdr,
        } => synth_bead(&outdir, frames, seed, angle, look, hdr),
        SynthCommand::Laser {
            outdir,
            seed,
            torch_size,
            torch_jpeg,
        } => synth_laser(&outdir, seed, torch_size, torch_jpeg),
        SynthCommand::Calib {
            outdir,
            views,
            seed,
            pattern,
            look,
        } => synth_calib(&outdir, views, seed, &pattern, look),
    }
}

/// How synthetic calibration views look.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum CalibLook {
    Clean,
    Real,
}

fn synth_calib(
    outdir: &Path,
    views: usize,
    seed: u64,
    pattern: &str,
    look: CalibLook,
) -> anyhow::Result<()> {
    let (truth, files) = match look {
        CalibLook::Clean => {
            let scene = render_scene(views, seed, pattern)?;
            (scene.truth(), scene.encode_png()?)
        }
        CalibLook::Real => {
            use weldvision_synth::circle_look::{generate, CircleLook};
            let set = generate(
                &parse_pattern(pattern)?,
                views,
                &CircleLook::default(),
                seed,
            )?;
            (set.scene.truth(), set.jpeg)
        }
    };
    std::fs::create_dir_all(outdir)?;
    for (name, bytes) in files {
        std::fs::write(outdir.join(name), bytes)?;
    }
    std::fs::write(
        outdir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    eprintln!("wrote {views} views and truth.json to {}", outdir.display());
    Ok(())
}

/// How a synthetic bead looks.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum BeadLook {
    Easy,
    Harder,
    Random,
}

/// One frame's truth: the nominal width, the true edges' lines, and the local widths every
/// 0.5 mm over the stretch where both edges are in view, with their mean, min and max.
fn bead_truth(
    scene: &weldvision_synth::bead::BeadScene,
    k: usize,
    name: &str,
) -> serde_json::Value {
    let f = &scene.frames[k];
    let mut v =
        serde_json::json!({"file": name, "width_mm": f.width_mm, "edges_grid_mm": f.edges_grid_mm});
    if let Some((from, to)) = scene.visible_along_mm(k, 10.0) {
        let (mean, min, max) = f.truth.stats(from, to, 0.05);
        let n = ((to - from) / 0.5).floor() as usize;
        let local: Vec<serde_json::Value> = (0..=n)
            .map(|i| {
                let a = from + 0.5 * i as f64;
                serde_json::json!({"along_mm": a, "mm": f.truth.local_width_mm(a)})
            })
            .collect();
        v["visible_along_mm"] = serde_json::json!([from, to]);
        v["mean_mm"] = mean.into();
        v["min_mm"] = min.into();
        v["max_mm"] = max.into();
        v["local_widths"] = local.into();
    }
    v
}

fn synth_bead(
    outdir: &Path,
    frames: usize,
    seed: u64,
    angle: f64,
    look: BeadLook,
    hdr: bool,
) -> anyhow::Result<()> {
    use weldvision_synth::bead::{BeadOptions, BeadScene, HdrSensor};
    use weldvision_synth::bead_random::RandomLook;
    let random = matches!(look, BeadLook::Random).then(|| RandomLook::draw(seed));
    let (mut opts, angle, quality) = match (look, &random) {
        (_, Some(r)) => (r.options.clone(), r.angle_deg, r.jpeg_quality),
        (BeadLook::Harder, None) => (BeadOptions::harder(), angle, 92),
        _ => (BeadOptions::default(), angle, 92),
    };
    if hdr {
        opts.sensor = Some(HdrSensor::default());
    }
    let scene = BeadScene::generate(frames, seed, angle, &opts)?;
    std::fs::create_dir_all(outdir)?;
    let mut truth = Vec::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let name = if hdr {
            let name = format!("frame{i:04}.png");
            write_png(&outdir.join(&name), &f.image)?;
            name
        } else {
            let name = format!("frame{i:04}.jpg");
            write_jpeg(&outdir.join(&name), &f.image, quality)?;
            name
        };
        truth.push(bead_truth(&scene, i, &name));
    }
    if let Some(r) = &random {
        let o = &r.options;
        let look = serde_json::json!({
            "seed": seed,
            "family": r.family,
            "mm_per_px": r.mm_per_px,
            "angle_deg": r.angle_deg,
            "jpeg_quality": r.jpeg_quality,
            "max_width_step_mm": r.max_width_step_mm,
            "width_mm": [o.width_mm.0, o.width_mm.1],
            "base_reflectance": o.base,
            "bead_reflectance": o.bead,
            "noise_grey": o.render.noise,
            "blur_px": o.render.blur_px,
            "travel_blur_px": o.travel_blur_px,
            "glare": o.glare,
            "glow_radius": o.edge_glare.then_some(o.glow_radius),
            "pool_mm": o.pool_mm,
            "heat_tint": o.heat_tint,
            "spatter": o.spatter,
            "vignetting": o.vignetting,
        });
        std::fs::write(
            outdir.join("look.json"),
            serde_json::to_string_pretty(&look)?,
        )?;
    }
    let rig = &scene.rig;
    let (cw, k) = (rig.cw(), rig.camera.k);
    let rows = |m: &nalgebra::Matrix3<f64>| [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]);
    let camera = serde_json::json!({
        "name": "virtual torch camera",
        "image_size": {"width": rig.width, "height": rig.height},
        "K": rows(&k),
        "dist": &rig.camera.dist[..5],
        "pose": {"R_cw": rows(&cw.r), "t_cw": [cw.t.x, cw.t.y, cw.t.z], "machine": rig.machine()},
    });
    std::fs::write(
        outdir.join("camera.json"),
        serde_json::to_string_pretty(&camera)?,
    )?;
    std::fs::write(
        outdir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    // For setting the pose by hand: the camera without it, the grid seen at the working
    // position, and the two CNC readings (POST /v1/models/{id}/extrinsics).
    let intrinsics = serde_json::json!({
        "name": "virtual torch camera (no pose)",
        "image_size": {"width": rig.width, "height": rig.height},
        "K": rows(&k),
        "dist": &rig.camera.dist[..5],
    });
    std::fs::write(
        outdir.join("intrinsics.json"),
        serde_json::to_string_pretty(&intrinsics)?,
    )?;
    let pose_dir = outdir.join("pose");
    std::fs::create_dir_all(&pose_dir)?;
    let grid = weldvision_synth::target::for_pattern(&rig.grid).context("a drawable grid")?;
    let working = weldvision_synth::Renderer::new(rig.camera.clone(), rig.width, rig.height, 2)
        .render(
            grid.as_ref(),
            &cw,
            &weldvision_synth::RenderOptions::default(),
        )?;
    write_png(&pose_dir.join("working.png"), &working)?;
    std::fs::write(
        pose_dir.join("machine.json"),
        serde_json::to_string_pretty(&rig.machine())?,
    )?;
    std::fs::write(
        pose_dir.join("pattern.json"),
        serde_json::to_string(&rig.grid)?,
    )?;
    let seeds = scene
        .edge_midpoints_px(0)
        .context("the bead edges are out of view")?;
    std::fs::write(
        outdir.join("seeds.txt"),
        format!(
            "{},{},{},{}\n",
            seeds[0][0], seeds[0][1], seeds[1][0], seeds[1][1]
        ),
    )?;
    eprintln!(
        "wrote {frames} frames, truth.json, camera.json, seeds.txt, intrinsics.json and pose/ to {}",
        outdir.display()
    );
    Ok(())
}

fn synth_laser(
    outdir: &Path,
    seed: u64,
    torch_size: (usize, usize),
    torch_jpeg: bool,
) -> anyhow::Result<()> {
    use weldvision_synth::laser::{render, HeightField, LaserLook, LaserRig};
    let rig = LaserRig::paper_like();
    std::fs::create_dir_all(outdir.join("plane"))?;
    let write = |path: PathBuf, field: &HeightField, s: u64| -> anyhow::Result<()> {
        write_png(&path, &render(&rig, field, &LaserLook::default(), s)?.image)
    };
    let offsets = [0.0, 2.0, 4.0, 6.0];
    for (i, h) in offsets.iter().enumerate() {
        write(
            outdir.join(format!("plane/raise{i}.png")),
            &HeightField::Level(-h),
            seed + i as u64,
        )?;
    }
    let blocks = vec![
        (-11.0, -6.5, 0.51),
        (-5.0, -0.5, 1.23),
        (1.0, 5.5, 2.00),
        (7.0, 11.5, 2.23),
    ];
    write(
        outdir.join("blocks.png"),
        &HeightField::Blocks(blocks.clone()),
        seed + 10,
    )?;
    let pool = HeightField::Pool {
        cx: 0.0,
        cy: 0.38 / 25f64.to_radians().tan(),
        radius: 3.0,
        depth: 0.38,
    };
    write(outdir.join("pool.png"), &pool, seed + 11)?;
    write_rig_camera(outdir, "virtual laser sensor", &rig)?;
    let plane = rig.light_plane_nozzle();
    let truth = serde_json::json!({
        "light_plane_nozzle": {"n": [plane.n.x, plane.n.y, plane.n.z], "d": plane.d},
        "plane_offsets_mm": offsets,
        "blocks": blocks.iter().map(|b| serde_json::json!({"x0_mm": b.0, "x1_mm": b.1, "height_mm": b.2})).collect::<Vec<_>>(),
        "pool_depth_mm": 0.38,
    });
    std::fs::write(
        outdir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    synth_bead_line(&outdir.join("torch"), seed, torch_size, torch_jpeg)?;
    eprintln!(
        "wrote plane/raise0..3.png, blocks.png, pool.png, camera.json and truth.json to {}, \
         and the torch camera seeing bead and line together to torch/",
        outdir.display()
    );
    Ok(())
}

/// The torch camera of the bead scenes with a laser line across the bead dipping into a pool:
/// raises for the light plane, then frames where width and depth are both measured.
fn synth_bead_line(
    outdir: &Path,
    seed: u64,
    size: (usize, usize),
    jpeg: bool,
) -> anyhow::Result<()> {
    use weldvision_synth::bead::{BeadOptions, BeadScene};
    use weldvision_synth::laser::{overlay, render, HeightField, LaserLook, LaserRig};
    std::fs::create_dir_all(outdir.join("plane"))?;
    std::fs::create_dir_all(outdir.join("frames"))?;
    let png = |path: PathBuf, image: &opencv::core::Mat| write_png(&path, image);
    let options = BeadOptions {
        size,
        ..BeadOptions::default()
    };
    let scene = BeadScene::generate(10, seed, 0.0, &options)?;
    let rig = LaserRig::on_torch(&scene, -4.0);
    if jpeg {
        std::fs::create_dir_all(outdir.join("frames-jpeg"))?;
    }
    let offsets = [0.0, 1.0, 2.0, 3.0];
    for (i, h) in offsets.iter().enumerate() {
        let frame = render(
            &rig,
            &HeightField::Level(-h),
            &LaserLook::default(),
            seed + i as u64,
        )?;
        png(outdir.join(format!("plane/raise{i}.png")), &frame.image)?;
    }
    let depth = 0.30;
    let pool = HeightField::Pool {
        cx: 0.0,
        cy: depth / 25f64.to_radians().tan(),
        radius: 2.0,
        depth,
    };
    let look = LaserLook {
        amplitude: 80.0,
        noise: 0.0,
        ..Default::default()
    };
    let mut widths = Vec::new();
    for (k, f) in scene.frames.iter().enumerate() {
        let frame = overlay(&rig, &pool, &look, &f.image, seed + 20 + k as u64)?;
        png(outdir.join(format!("frames/{k:03}.png")), &frame.image)?;
        if jpeg {
            write_jpeg(
                &outdir.join(format!("frames-jpeg/{k:03}.jpg")),
                &frame.image,
                95,
            )?;
        }
        widths.push(f.width_mm);
    }
    write_rig_camera(outdir, "virtual torch camera with laser", &rig)?;
    let plane = rig.light_plane_nozzle();
    let truth = serde_json::json!({
        "light_plane_nozzle": {"n": [plane.n.x, plane.n.y, plane.n.z], "d": plane.d},
        "plane_offsets_mm": offsets,
        "seeds_px": scene.edge_midpoints_px(0),
        "width_mm": widths,
        "pool_depth_mm": depth,
    });
    std::fs::write(
        outdir.join("truth.json"),
        serde_json::to_string_pretty(&truth)?,
    )?;
    Ok(())
}

/// Writes an 8-bit image as PNG.
fn write_png(path: &Path, image: &opencv::core::Mat) -> anyhow::Result<()> {
    write_encoded(path, image, ".png", &[])
}

/// Writes an 8-bit image as JPEG of the given quality (0–100).
fn write_jpeg(path: &Path, image: &opencv::core::Mat, quality: i32) -> anyhow::Result<()> {
    write_encoded(
        path,
        image,
        ".jpg",
        &[opencv::imgcodecs::IMWRITE_JPEG_QUALITY, quality],
    )
}

fn write_encoded(
    path: &Path,
    image: &opencv::core::Mat,
    ext: &str,
    params: &[i32],
) -> anyhow::Result<()> {
    let mut buf = opencv::core::Vector::<u8>::new();
    opencv::imgcodecs::imencode(
        ext,
        image,
        &mut buf,
        &opencv::core::Vector::from_slice(params),
    )?;
    std::fs::write(path, buf.as_slice())?;
    Ok(())
}

/// Writes a laser rig's camera with its pose as `camera.json`, ready for `POST /v1/models`.
fn write_rig_camera(
    outdir: &Path,
    name: &str,
    rig: &weldvision_synth::laser::LaserRig,
) -> anyhow::Result<()> {
    let truth = rig.truth();
    let model = weldvision_measure::tool_pose::posed(truth.model, truth.pose)?;
    let pose = model.pose.as_ref().context("the rig has a pose")?;
    let camera = serde_json::json!({
        "name": name,
        "image_size": model.image_size,
        "K": model.k,
        "dist": model.dist,
        "pose": {"R_cw": pose.R_cw, "t_cw": pose.t_cw, "machine": pose.machine},
    });
    std::fs::write(
        outdir.join("camera.json"),
        serde_json::to_string_pretty(&camera)?,
    )?;
    Ok(())
}

fn parse_size(text: &str) -> Result<(usize, usize), String> {
    let bad = || format!("{text:?} is not WIDTHxHEIGHT, e.g. 1528x1200");
    let (w, h) = text.split_once(['x', '×']).ok_or_else(bad)?;
    let (w, h): (usize, usize) = (
        w.trim().parse().map_err(|_| bad())?,
        h.trim().parse().map_err(|_| bad())?,
    );
    if !(64..=8192).contains(&w) || !(64..=8192).contains(&h) {
        return Err(format!("{w}×{h}: each side must be 64 to 8192 pixels"));
    }
    Ok((w, h))
}
