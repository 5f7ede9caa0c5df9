//! The subcommands of the `weldvision` binary, one module each, and what several of them share:
//! `--pattern`, folders of images, the synthetic calibration scene, the stream request.

pub mod bench;
pub mod calibrate;
pub mod measure;
pub mod serve;
pub mod stream;
pub mod synth;

use std::path::Path;

use anyhow::{bail, Context};
use weldvision_api::{Pattern, PatternKind};
use weldvision_measure::calibration::Upload;
use weldvision_synth::{CalibScene, RenderOptions, Renderer};

fn parse_pattern(text: &str) -> anyhow::Result<Pattern> {
    let pattern: Pattern = if text.trim_start().starts_with('{') {
        serde_json::from_str(text).context("--pattern is not valid pattern JSON")?
    } else {
        let parts: Vec<&str> = text.split(':').collect();
        let [kind, dims, size] = parts[..] else {
            bail!("--pattern must be JSON or KIND:COLSxROWS:SIZE_MM, e.g. chessboard:9x6:1.5");
        };
        let kind: PatternKind = serde_json::from_value(serde_json::Value::String(kind.into()))
            .with_context(|| format!("unknown pattern kind {kind:?}"))?;
        let (cols, rows) = dims
            .split_once('x')
            .context("dimensions must be COLSxROWS, e.g. 9x6")?;
        Pattern {
            kind,
            cols: cols.parse().context("cols must be a whole number")?,
            rows: rows.parse().context("rows must be a whole number")?,
            square_mm: size.parse().context("the size must be a number of mm")?,
            marker_mm: None,
            dictionary: None,
        }
    };
    pattern.validate().map_err(anyhow::Error::msg)?;
    Ok(pattern)
}

fn read_images(dir: &Path) -> anyhow::Result<Vec<Upload>> {
    weldvision::offline::image_files(dir)
        .with_context(|| format!("cannot read folder {}", dir.display()))?
        .into_iter()
        .map(|p| {
            Ok(Upload {
                file: p
                    .file_name()
                    .map(|n| n.to_string_lossy().into_owned())
                    .unwrap_or_default(),
                bytes: std::fs::read(&p).with_context(|| format!("cannot read {}", p.display()))?,
            })
        })
        .collect()
}

fn render_scene(views: usize, seed: u64, pattern: &str) -> anyhow::Result<CalibScene> {
    let pattern = parse_pattern(pattern)?;
    let Some(target) = weldvision_synth::target::for_pattern(&pattern) else {
        bail!("the renderer draws chessboards and circle grids");
    };
    let (camera, w, h) = weldvision_synth::calib::wide_angle_camera();
    let scene = CalibScene::generate(
        Renderer::new(camera, w, h, 3),
        pattern,
        target.as_ref(),
        views,
        45.0,
        &RenderOptions::default(),
        seed,
    )?;
    Ok(scene)
}

/// The stream URL with the token as `?token=` (the WebSocket way of API.md).
fn with_token(url: &str, token: Option<&str>) -> String {
    match token {
        None => url.to_string(),
        Some(t) => {
            let sep = if url.contains('?') { '&' } else { '?' };
            let enc: String = t
                .bytes()
                .map(|b| {
                    if b.is_ascii_alphanumeric() || b"-_.~".contains(&b) {
                        (b as char).to_string()
                    } else {
                        format!("%{b:02X}")
                    }
                })
                .collect();
            format!("{url}{sep}token={enc}")
        }
    }
}

/// The quantities and position options of `weldvision stream`.
fn stream_quantities(
    request: &mut weldvision_api::MeasureRequest,
    measure: &[String],
    z_mm: Option<f64>,
    target: &str,
) -> anyhow::Result<()> {
    use weldvision_api::{PositionRequest, Quantity, TargetChoice};
    request.measure = measure
        .iter()
        .map(|m| match m.trim() {
            "width" => Ok(Quantity::Width),
            "depth" => Ok(Quantity::Depth),
            "pose" => Ok(Quantity::Pose),
            "position" => Ok(Quantity::Position),
            other => bail!("--measure takes width, depth, pose, position (not {other:?})"),
        })
        .collect::<anyhow::Result<_>>()?;
    if request.measure.contains(&Quantity::Position) {
        let z_mm = z_mm.context("--measure position needs --z-mm (the preset robot z, mm)")?;
        let target = match target {
            "largest" => TargetChoice::Largest,
            "nearest_centre" => TargetChoice::NearestCentre,
            other => bail!("--target must be largest or nearest_centre, not {other:?}"),
        };
        request.position = Some(PositionRequest {
            target,
            z_mm,
            template: None,
        });
    }
    Ok(())
}

fn measure_request(
    seeds: Option<Vec<f64>>,
    model_id: Option<String>,
    mode: &str,
) -> anyhow::Result<weldvision_api::MeasureRequest> {
    let mode = match mode {
        "lossless" => weldvision_api::StreamMode::Lossless,
        "live" => weldvision_api::StreamMode::Live,
        other => bail!("--mode must be lossless or live, not {other:?}"),
    };
    if let Some(s) = &seeds {
        if s.len() != 4 {
            bail!("--seeds takes four numbers u1,v1,u2,v2 (got {})", s.len());
        }
    }
    Ok(weldvision_api::MeasureRequest {
        depth: None,
        position: None,
        model_id,
        measure: vec![weldvision_api::Quantity::Width],
        width: Some(weldvision_api::WidthRequest {
            seeds: seeds.map(|s| [[s[0], s[1]], [s[2], s[3]]]),
            ..Default::default()
        }),
        mode,
        rerun: false,
        record: None,
    })
}
