//! `weldvision calibrate`: a folder of calibration images calibrated offline, the model printed as
//! JSON. The calibration is the service's own (`calibration::calibrate_model`).

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use weldvision::ids::model_stamp;
use weldvision_api::CalibrationOptions;
use weldvision_measure::calibration::calibrate_model;
use weldvision_vision::decode::DecodeLimits;

use super::{parse_pattern, read_images};

#[derive(Args)]
pub struct CalibrateArgs {
    /// Folder of calibration images (PNG, JPEG, BMP, TIFF).
    dir: PathBuf,
    /// Pattern as JSON (as the API takes it) or KIND:COLSxROWS:SIZE_MM, e.g. chessboard:9x6:1.5.
    #[arg(long)]
    pattern: String,
    /// Options as JSON, e.g. '{"fix_aspect_ratio":true}'.
    #[arg(long)]
    options: Option<String>,
    /// Model name.
    #[arg(long)]
    name: Option<String>,
}

/// Calibrates the folder and prints the model as pretty JSON on stdout.
pub fn calibrate_offline(args: CalibrateArgs) -> anyhow::Result<()> {
    let pattern = parse_pattern(&args.pattern)?;
    let options: CalibrationOptions = match &args.options {
        Some(o) => serde_json::from_str(o).context("--options is not valid options JSON")?,
        None => CalibrationOptions::default(),
    };
    let mut uploads = read_images(&args.dir)?;
    let model = calibrate_model(
        &mut uploads,
        &pattern,
        &options,
        &DecodeLimits::default(),
        model_stamp(args.name),
    )?
    .model;
    println!("{}", serde_json::to_string_pretty(&model)?);
    Ok(())
}
