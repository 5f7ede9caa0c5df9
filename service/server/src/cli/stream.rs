//! `weldvision stream`: a folder of frames sent to a running service over one stream, each answer
//! printed as a JSON line.

use std::path::PathBuf;

use clap::Args;

use super::{measure_request, read_images, stream_quantities, with_token};

#[derive(Args)]
pub struct StreamArgs {
    /// The service, e.g. ws://127.0.0.1:8080/v1/stream.
    #[arg(long, default_value = "ws://127.0.0.1:8080/v1/stream")]
    url: String,
    /// Model id.
    #[arg(long)]
    model: String,
    /// Folder of frames (sent in name order).
    input: PathBuf,
    /// Two pixels, one on each bead edge: u1,v1,u2,v2.
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<f64>>,
    /// lossless or live.
    #[arg(long, default_value = "lossless")]
    mode: String,
    /// Record the session to Rerun; its .rrd is then at /v1/sessions/{session_id}/recording.
    #[arg(long)]
    rerun: bool,
    /// What to measure: width, depth, pose, position (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "width")]
    measure: Vec<String>,
    /// With position: the preset robot z, mm.
    #[arg(long)]
    z_mm: Option<f64>,
    /// With position: the target blob, largest or nearest_centre.
    #[arg(long, default_value = "largest")]
    target: String,
    /// API token (read role is enough), sent as `?token=`.
    #[arg(long, env = "WELDVISION_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

/// Streams the frames, prints `started`, every answer and the summary; rates go to stderr.
pub async fn stream_client(args: StreamArgs) -> anyhow::Result<()> {
    let frames: Vec<Vec<u8>> = read_images(&args.input)?
        .into_iter()
        .map(|u| u.bytes)
        .collect();
    let mut request = measure_request(args.seeds, Some(args.model), &args.mode)?;
    request.rerun = args.rerun;
    stream_quantities(&mut request, &args.measure, args.z_mm, &args.target)?;
    let run = weldvision::client::run(
        &with_token(&args.url, args.token.as_deref()),
        request,
        &frames,
        None,
        None,
    )
    .await?;
    println!("{}", serde_json::to_string(&run.started)?);
    for a in run.answers.iter().chain(run.summary.iter()) {
        println!("{}", serde_json::to_string(a)?);
    }
    eprintln!(
        "{} frames in {:.2} s: {:.1} frames/s, round trip p50 {:.2} ms, p99 {:.2} ms",
        frames.len(),
        run.elapsed.as_secs_f64(),
        frames.len() as f64 / run.elapsed.as_secs_f64(),
        weldvision::client::percentile(&run.round_trip_ms, 50.0),
        weldvision::client::percentile(&run.round_trip_ms, 99.0)
    );
    Ok(())
}
