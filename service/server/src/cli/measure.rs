//! `weldvision measure`: frames from a folder or a video file measured offline against a model
//! (an id in the store or a JSON file), one CSV row a frame on stdout.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use weldvision_store::{ModelStore, SqlStore};

use super::measure_request;

#[derive(Args)]
pub struct MeasureArgs {
    /// A model id in the store under --data, or a model JSON file (as GET /v1/models/{id} gives).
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
        return serde_json::from_str(&text)
            .with_context(|| format!("{spec} is not a model JSON file"));
    }
    let store = SqlStore::open_dir(data).await?;
    Ok(store.get(spec, None).await?)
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
