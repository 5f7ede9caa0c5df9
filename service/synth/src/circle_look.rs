//! Real-looking circle-grid calibration sets: a small stereo-rig camera (640×512) looking at a
//! board held before a static cluttered background, dark exposure, uneven light, slight blur,
//! sensor noise and JPEG files, with the truth kept.
//! Owns that look and the poses of such sets; the board comes from target.rs, the lens image from render.rs.

use nalgebra::{Matrix3, Point2, Rotation3, Unit, Vector3};
use opencv::core::{Mat, Point, Scalar, Size, Vector, BORDER_REFLECT, CV_32F, CV_8U, CV_8UC1};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use weldvision_api::{Pattern, PatternKind};

use super::calib::{fits, CalibScene, SynthView};
use super::render::{RenderOptions, Renderer};
use super::target::{self, Target};
use weldvision_geometry::rng::Rng;
use weldvision_geometry::{CameraModel, Rigid};

/// The rig's camera: 640×512, f ≈ 810 px, a modest barrel distortion (k1 = −0.16: 16 px at the
/// corners).
pub fn rig_camera() -> (CameraModel, usize, usize) {
    let k = Matrix3::new(812.0, 0.0, 323.6, 0.0, 810.4, 251.3, 0.0, 0.0, 1.0);
    (
        CameraModel::new(k, &[-0.16, 0.08, 0.0005, -0.0004, 0.0]),
        640,
        512,
    )
}

/// How a real-looking set is drawn. Ranges are drawn uniformly per view.
#[derive(Debug, Clone)]
pub struct CircleLook {
    /// Apparent dot diameter at the board's centre before tilt, pixels.
    pub dot_px: (f64, f64),
    /// Largest tilt of the board from facing the camera, degrees (each view's: 0.2–1 of it).
    pub max_tilt_deg: f64,
    /// The image's mean grey level (the exposure is set to reach it).
    pub mean_grey: (f64, f64),
    /// Gaussian blur sigma, pixels (focus and a little motion).
    pub blur_px: (f64, f64),
    /// Read-noise sigma, grey levels.
    pub read_noise: f64,
    /// Shot-noise gain: each pixel's noise variance grows by `shot` times its grey level.
    pub shot: f64,
    /// Least and greatest JPEG quality, inclusive.
    pub jpeg_quality: (i32, i32),
    /// Renderer samples per pixel along each axis.
    pub supersample: usize,
}

impl Default for CircleLook {
    fn default() -> Self {
        Self {
            dot_px: (11.0, 19.0),
            max_tilt_deg: 45.0,
            mean_grey: (50.0, 60.0),
            blur_px: (0.55, 1.0),
            read_noise: 2.0,
            shot: 0.06,
            jpeg_quality: (85, 90),
            supersample: 3,
        }
    }
}

/// A rendered set: the scene (views hold the decoded JPEG pixels, the truth is the scene's) and
/// the JPEG files themselves.
pub struct CircleSet {
    /// The scene: camera, pattern, and views holding the decoded JPEG pixels and true poses.
    pub scene: CalibScene,
    /// Each view's JPEG file as (file name, bytes), in view order.
    pub jpeg: Vec<(String, Vec<u8>)>,
}

/// Dot diameter in mm of the circle grids target.rs draws (radius 0.3 of the spacing for
/// symmetric grids, 0.4 for asymmetric ones).
fn dot_mm(pattern: &Pattern) -> f64 {
    let r = if pattern.kind == PatternKind::AsymmetricCircles {
        0.4
    } else {
        0.3
    };
    2.0 * r * pattern.square_mm
}

/// Renders `n` views of the circle grid `pattern` by [`rig_camera`], all before one background.
pub fn generate(
    pattern: &Pattern,
    n: usize,
    look: &CircleLook,
    seed: u64,
) -> opencv::Result<CircleSet> {
    let bad = |m: &str| opencv::Error::new(opencv::core::StsBadArg, m.to_string());
    if !matches!(
        pattern.kind,
        PatternKind::Circles | PatternKind::AsymmetricCircles
    ) {
        return Err(bad("the real look draws circle grids only"));
    }
    let board = target::for_pattern(pattern).ok_or_else(|| bad("no target for the pattern"))?;
    let (camera, w, h) = rig_camera();
    let renderer = Renderer::new(camera, w, h, look.supersample);
    let mut rng = Rng::new(seed);
    let background = clutter(w, h, &mut rng)?;
    let mut views = Vec::with_capacity(n);
    let mut jpeg = Vec::with_capacity(n);
    for i in 0..n {
        let pose = pose(&renderer, board.as_ref(), dot_mm(pattern), look, &mut rng)
            .ok_or_else(|| bad("the board does not fit in the image at any pose tried"))?;
        let name = format!("view{i:02}.jpg");
        let bytes = view(
            &renderer,
            board.as_ref(),
            &pose,
            &background,
            look,
            &mut rng,
        )?;
        let image = imgcodecs::imdecode(&Vector::from_slice(&bytes), imgcodecs::IMREAD_GRAYSCALE)?;
        views.push(SynthView {
            name: name.clone(),
            grid_to_camera: pose,
            image,
        });
        jpeg.push((name, bytes));
    }
    Ok(CircleSet {
        scene: CalibScene {
            renderer,
            pattern: pattern.clone(),
            views,
        },
        jpeg,
    })
}

/// A pose with the dots `dot_px` across, tilted up to `max_tilt_deg`, anywhere in the image.
fn pose(
    renderer: &Renderer,
    board: &dyn Target,
    dot_mm: f64,
    look: &CircleLook,
    rng: &mut Rng,
) -> Option<Rigid> {
    let camera = &renderer.camera;
    let size = (renderer.width, renderer.height);
    let (w, h) = (size.0 as f64, size.1 as f64);
    let (x0, y0, x1, y1) = board.extent();
    let centre = Vector3::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0);
    for _ in 0..2000 {
        let z = camera.fx() * dot_mm / rng.range(look.dot_px.0, look.dot_px.1);
        let tilt = rng.range(0.2, 1.0) * look.max_tilt_deg.to_radians();
        let dir = rng.range(0.0, std::f64::consts::TAU);
        let axis = Unit::new_normalize(Vector3::new(dir.cos(), dir.sin(), 0.0));
        // Boards are held roughly upright, a little turned.
        let roll = rng.range(-0.45, 0.45);
        let r = Rotation3::from_axis_angle(&axis, tilt)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        let px = Point2::new(rng.range(0.12 * w, 0.88 * w), rng.range(0.12 * h, 0.88 * h));
        let ray = camera.undistort(px)?;
        let c = Vector3::new(ray.x * z, ray.y * z, z);
        let pose = Rigid::new(*r.matrix(), c - r * centre);
        if fits(camera, size, board, &pose) {
            return Some(pose);
        }
    }
    None
}

/// The static background behind the board, as radiance (0–255 before the light): a dim room
/// with boxes, cables, labels, stray dots and a perforated plate.
fn clutter(w: usize, h: usize, rng: &mut Rng) -> opencv::Result<Mat> {
    let (wi, hi) = (w as i32, h as i32);
    // A smooth base: walls and desk in shadow.
    let mut coarse = Mat::new_rows_cols_with_default(6, 8, CV_8UC1, Scalar::all(0.0))?;
    for v in coarse.data_typed_mut::<u8>()? {
        *v = rng.range(35.0, 110.0) as u8;
    }
    let mut img = Mat::default();
    imgproc::resize(
        &coarse,
        &mut img,
        Size::new(wi, hi),
        0.0,
        0.0,
        imgproc::INTER_CUBIC,
    )?;
    let grey = |rng: &mut Rng, lo: f64, hi: f64| Scalar::all(rng.range(lo, hi));
    let at = |rng: &mut Rng| {
        Point::new(
            rng.range(0.0, w as f64) as i32,
            rng.range(0.0, h as f64) as i32,
        )
    };
    // Boxes and panels, turned.
    for _ in 0..14 {
        let c = at(rng);
        let (a, b) = (rng.range(15.0, 110.0), rng.range(10.0, 80.0));
        let t = rng.range(0.0, std::f64::consts::PI);
        let (ct, st) = (t.cos(), t.sin());
        let corners: Vector<Point> = [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(sx, sy)| {
                let (x, y) = (sx * a / 2.0, sy * b / 2.0);
                Point::new(
                    c.x + (x * ct - y * st) as i32,
                    c.y + (x * st + y * ct) as i32,
                )
            })
            .collect();
        let polys = Vector::<Vector<Point>>::from_iter([corners]);
        imgproc::fill_poly(
            &mut img,
            &polys,
            grey(rng, 10.0, 140.0),
            imgproc::LINE_AA,
            0,
            Point::default(),
        )?;
        if rng.uniform() < 0.5 {
            imgproc::polylines(
                &mut img,
                &polys,
                true,
                grey(rng, 0.0, 200.0),
                1,
                imgproc::LINE_AA,
                0,
            )?;
        }
    }
    // Round things: knobs, cups, lamps.
    for _ in 0..8 {
        let c = at(rng);
        let axes = Size::new(rng.range(8.0, 45.0) as i32, rng.range(6.0, 35.0) as i32);
        let angle = rng.range(0.0, 180.0);
        imgproc::ellipse(
            &mut img,
            c,
            axes,
            angle,
            0.0,
            360.0,
            grey(rng, 5.0, 170.0),
            -1,
            imgproc::LINE_AA,
            0,
        )?;
    }
    // Cables and edges.
    for _ in 0..12 {
        let (a, b) = (at(rng), at(rng));
        let thick = 1 + (rng.uniform() * 3.0) as i32;
        imgproc::line(
            &mut img,
            a,
            b,
            grey(rng, 0.0, 170.0),
            thick,
            imgproc::LINE_AA,
            0,
        )?;
    }
    // Labels and printed text.
    const WORDS: [&str; 12] = [
        "CAL", "M6x20", "STEREO L", "40-11", "WARNING", "No.7", "QC OK", "24V", "ABB", "X-17",
        "LOT 3315", "oo",
    ];
    for _ in 0..20 {
        let word = WORDS[(rng.uniform() * WORDS.len() as f64) as usize % WORDS.len()];
        let scale = rng.range(0.35, 0.9);
        let thick = 1 + usize::from(rng.uniform() < 0.4) as i32;
        imgproc::put_text(
            &mut img,
            word,
            at(rng),
            imgproc::FONT_HERSHEY_SIMPLEX,
            scale,
            grey(rng, 0.0, 210.0),
            thick,
            imgproc::LINE_AA,
            false,
        )?;
    }
    // Stray dots, dark and bright, as large as the board's.
    for _ in 0..45 {
        let r = rng.range(2.5, 10.0) as i32;
        let g = if rng.uniform() < 0.6 {
            grey(rng, 0.0, 20.0)
        } else {
            grey(rng, 140.0, 230.0)
        };
        imgproc::circle(&mut img, at(rng), r, g, -1, imgproc::LINE_AA, 0)?;
    }
    // Specks: screw heads, holes, dirt.
    for _ in 0..90 {
        let r = rng.range(1.0, 3.0) as i32;
        let g = if rng.uniform() < 0.7 {
            grey(rng, 0.0, 30.0)
        } else {
            grey(rng, 150.0, 240.0)
        };
        imgproc::circle(&mut img, at(rng), r, g, -1, imgproc::LINE_AA, 0)?;
    }
    // A perforated plate: a regular array of small holes (under OpenCV's default blob area,
    // over the relaxed one) on a lighter sheet.
    let (cols, rows) = (
        5 + (rng.uniform() * 4.0) as i32,
        4 + (rng.uniform() * 3.0) as i32,
    );
    let step = rng.range(9.0, 13.0);
    let o = at(rng);
    imgproc::rectangle(
        &mut img,
        opencv::core::Rect::new(
            o.x - step as i32 / 2,
            o.y - step as i32 / 2,
            (cols as f64 * step) as i32,
            (rows as f64 * step) as i32,
        ),
        grey(rng, 90.0, 150.0),
        -1,
        imgproc::LINE_8,
        0,
    )?;
    for j in 0..rows {
        for i in 0..cols {
            let p = Point::new(
                o.x + (i as f64 * step) as i32,
                o.y + (j as f64 * step) as i32,
            );
            imgproc::circle(&mut img, p, 2, Scalar::all(8.0), -1, imgproc::LINE_AA, 0)?;
        }
    }
    let mut out = Mat::default();
    img.convert_to(&mut out, CV_32F, 1.0, 0.0)?;
    // A fine texture (carpet, paint) over everything.
    let data = out.data_typed_mut::<f32>()?;
    for v in data.iter_mut() {
        *v = (*v + 5.0 * rng.normal() as f32).max(0.0);
    }
    let mut soft = Mat::default();
    imgproc::gaussian_blur(&out, &mut soft, Size::new(0, 0), 0.8, 0.8, BORDER_REFLECT)?;
    Ok(soft)
}

/// The board's outline in the image as a coverage mask (0–1), anti-aliased.
fn coverage(renderer: &Renderer, board: &dyn Target, pose: &Rigid) -> opencv::Result<Mat> {
    let (x0, y0, x1, y1) = board.extent();
    let n = 48;
    let mut outline = Vector::<Point>::new();
    let shift = 4;
    let mut push = |x: f64, y: f64| {
        if let Some(q) = renderer
            .camera
            .project(&pose.apply(&Vector3::new(x, y, 0.0)))
        {
            // fill_poly's pixel centres are at integer coordinates, as ours are.
            outline.push(Point::new(
                (q.x * 16.0).round() as i32,
                (q.y * 16.0).round() as i32,
            ));
        }
    };
    for i in 0..n {
        push(x0 + (x1 - x0) * i as f64 / n as f64, y0);
    }
    for i in 0..n {
        push(x1, y0 + (y1 - y0) * i as f64 / n as f64);
    }
    for i in 0..n {
        push(x1 - (x1 - x0) * i as f64 / n as f64, y1);
    }
    for i in 0..n {
        push(x0, y1 - (y1 - y0) * i as f64 / n as f64);
    }
    let mut mask = Mat::new_rows_cols_with_default(
        renderer.height as i32,
        renderer.width as i32,
        CV_8UC1,
        Scalar::all(0.0),
    )?;
    let polys = Vector::<Vector<Point>>::from_iter([outline]);
    imgproc::fill_poly(
        &mut mask,
        &polys,
        Scalar::all(255.0),
        imgproc::LINE_AA,
        shift,
        Point::default(),
    )?;
    let mut out = Mat::default();
    mask.convert_to(&mut out, CV_32F, 1.0 / 255.0, 0.0)?;
    Ok(out)
}

/// One view: the board over the background, the light, blur, noise, JPEG bytes.
fn view(
    renderer: &Renderer,
    board: &dyn Target,
    pose: &Rigid,
    background: &Mat,
    look: &CircleLook,
    rng: &mut Rng,
) -> opencv::Result<Vec<u8>> {
    let clean = RenderOptions {
        blur_px: 0.0,
        noise: 0.0,
        background: 0.0,
        exposure: 1.0,
        seed: 0,
    };
    let mut lit = Mat::default();
    renderer
        .render(board, pose, &clean)?
        .convert_to(&mut lit, CV_32F, 1.0, 0.0)?;
    let cov = coverage(renderer, board, pose)?;
    let (w, h) = (renderer.width, renderer.height);
    // Uneven light: a slope, vignetting and a broad spot (a lamp), different in every view.
    let slope = rng.range(0.15, 0.45);
    let phi = rng.range(0.0, std::f64::consts::TAU);
    let vignette = rng.range(0.2, 0.4);
    let spot = rng.range(0.0, 0.7);
    let spot_at = (rng.range(0.0, w as f64), rng.range(0.0, h as f64));
    let spot_sigma = rng.range(0.15, 0.35) * w as f64;
    {
        let bg = background.data_typed::<f32>()?;
        let cv = cov.data_typed::<f32>()?;
        let px = lit.data_typed_mut::<f32>()?;
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let (x, y) = (
                    (u as f64 - w as f64 / 2.0) / (w as f64 / 2.0),
                    (v as f64 - h as f64 / 2.0) / (w as f64 / 2.0),
                );
                let d2 = (u as f64 - spot_at.0).powi(2) + (v as f64 - spot_at.1).powi(2);
                let gain = (1.0 + slope * (x * phi.cos() + y * phi.sin()))
                    * (1.0 - vignette * (x * x + y * y))
                    * (1.0 + spot * (-d2 / (2.0 * spot_sigma * spot_sigma)).exp());
                px[i] = (gain.max(0.05) as f32) * (px[i] + (1.0 - cv[i]) * bg[i]);
            }
        }
    }
    let mut blurred = Mat::default();
    let sigma = rng.range(look.blur_px.0, look.blur_px.1);
    imgproc::gaussian_blur(
        &lit,
        &mut blurred,
        Size::new(0, 0),
        sigma,
        sigma,
        BORDER_REFLECT,
    )?;
    // The exposure that gives this view its mean grey level.
    let mean = opencv::core::mean(&blurred, &opencv::core::no_array())?[0].max(1.0);
    let exposure = rng.range(look.mean_grey.0, look.mean_grey.1) / mean;
    let data = blurred.data_typed_mut::<f32>()?;
    for p in data.iter_mut() {
        let g = (*p as f64 * exposure).max(0.0);
        let sd = (look.read_noise * look.read_noise + look.shot * g).sqrt();
        *p = (g + sd * rng.normal()) as f32;
    }
    // A few hot pixels.
    for _ in 0..40 {
        let i = (rng.uniform() * data.len() as f64) as usize % data.len();
        data[i] += rng.range(30.0, 120.0) as f32;
    }
    let mut grey = Mat::default();
    blurred.convert_to(&mut grey, CV_8U, 1.0, 0.0)?;
    let quality = rng.range(look.jpeg_quality.0 as f64, look.jpeg_quality.1 as f64 + 1.0) as i32;
    let params = Vector::<i32>::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, quality]);
    let mut buf = Vector::<u8>::new();
    imgcodecs::imencode(".jpg", &grey, &mut buf, &params)?;
    Ok(buf.to_vec())
}
