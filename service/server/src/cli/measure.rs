//! `weldvision measure`: frames from a folder or a video file measured offline against a model
//! (an id in the store or a JSON file), one CSV row a frame on stdout.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use weldvision_store::{ModelStore, SqlStore};

use super::measure_request;

#[derive(Args)]
pub struct MeasureArgs {
    /// A model id in the store under --data, or a JSON file: a model as GET /v1/models/{id} gives,
    /// or a camera as POST /v1/models takes (K, dist, image_size, and a pose if known).
    #[arg(long)]
    model: String,
    /// Frames: a folder of images or a video file.
    input: PathBuf,
    /// Two pixels, one on each bead edge: u1,v1,u2,v2 (default: find the bead).
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<f64>>,
    /// Data directory holding the model store.
    #[arg(long, env = "WELDVISION_DATA", default_value = "./data")]
    data: PathBuf,
}

async fn load_model(spec: &str, data: &Path) -> anyhow::Result<weldvision_api::Model> {
    let path = Path::new(spec);
    if path.is_file() {
        let text = std::fs::read_to_string(path)?;
        return model_from_file(spec, &text);
    }
    let store = SqlStore::open_dir(data).await?;
    Ok(store.get(spec, None).await?)
}

/// A model file: a stored model (it has an `id`) or a camera as `POST /v1/models` takes it, made
/// into a model here as that route would make it (its pose included).
fn model_from_file(spec: &str, text: &str) -> anyhow::Result<weldvision_api::Model> {
    let value: serde_json::Value =
        serde_json::from_str(text).with_context(|| format!("{spec} is not JSON"))?;
    if value.get("id").is_some() {
        return serde_json::from_value(value).with_context(|| {
            format!("{spec} has an id but is not a model as GET /v1/models/{{id}} gives it")
        });
    }
    let body: weldvision_api::ImportModel = serde_json::from_value(value).with_context(|| {
        format!(
            "{spec} is not a camera as POST /v1/models takes it (K, dist, image_size; name, \
             rms_px and pose optional), nor a stored model (it has no id)"
        )
    })?;
    let stamp = weldvision::ids::model_stamp(body.name.clone());
    weldvision_measure::calibration::imported_model(body, stamp)
        .with_context(|| format!("{spec} does not describe a camera"))
}

/// Measures every frame and writes the CSV to stdout, the count to stderr.
pub fn measure_offline(args: MeasureArgs) -> anyhow::Result<()> {
    let model = tokio::runtime::Runtime::new()?.block_on(load_model(&args.model, &args.data))?;
    let request = measure_request(args.seeds, None, "lossless")?;
    let frames = weldvision::offline::Frames::open(&args.input)?;
    let n =
        weldvision::offline::measure_to_csv(model, request, frames, &mut std::io::stdout().lock())?;
    eprintln!("measured {n} frames");
    Ok(())
}
