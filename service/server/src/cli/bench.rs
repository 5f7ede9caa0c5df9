//! `weldvision bench-stream`: the load generator. N concurrent streams of the same frames;
//! frames/s, round-trip percentiles, and the client's and the server's CPU per frame.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use weldvision_api::RawFormat;

use super::{measure_request, read_images, stream_quantities, with_token};

#[derive(Args)]
pub struct BenchArgs {
    /// The service, e.g. ws://127.0.0.1:8080/v1/stream.
    #[arg(long, default_value = "ws://127.0.0.1:8080/v1/stream")]
    url: String,
    /// Model id.
    #[arg(long)]
    model: String,
    /// Folder of frames, read and encoded once up front, sent round-robin.
    frames: PathBuf,
    /// Frames per stream.
    #[arg(long, default_value_t = 1000)]
    count: usize,
    /// Concurrent streams.
    #[arg(long, default_value_t = 1)]
    streams: usize,
    /// Two pixels, one on each bead edge: u1,v1,u2,v2.
    #[arg(long, value_delimiter = ',')]
    seeds: Option<Vec<f64>>,
    /// lossless or live.
    #[arg(long, default_value = "lossless")]
    mode: String,
    /// Pace each stream at this many frames/s (default: as fast as the service takes them).
    #[arg(long)]
    rate: Option<f64>,
    /// Ask the service to record every step of every frame to Rerun ("rerun": true).
    #[arg(long)]
    rerun: bool,
    /// What to measure: width, depth, pose, position (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "width")]
    measure: Vec<String>,
    /// With position: the preset robot z, mm.
    #[arg(long)]
    z_mm: Option<f64>,
    /// Keep each stream as a weld record: weld ids PREFIX-<run>-<stream>, a width band of
    /// 0–100 mm (the cost of recording, not a judgement).
    #[arg(long)]
    record: Option<String>,
    /// API token (read role is enough), sent as `?token=`.
    #[arg(long, env = "WELDVISION_TOKEN", hide_env_values = true)]
    token: Option<String>,
    /// Send each frame as its raw grey pixels in the envelope (`gray16` for 16-bit files,
    /// little-endian; `gray8` otherwise) instead of its file: what a camera SDK sends.
    #[arg(long)]
    raw: bool,
}

/// The frames' raw grey pixels and their layout (all frames must have one size and depth).
fn raw_frames(files: &[Vec<u8>]) -> anyhow::Result<(Vec<Vec<u8>>, RawFormat)> {
    use opencv::prelude::*;
    let limits = weldvision_vision::decode::DecodeLimits::default();
    let mut layout: Option<RawFormat> = None;
    let mut out = Vec::with_capacity(files.len());
    for (i, f) in files.iter().enumerate() {
        let m =
            weldvision_vision::decode::decode_grey_any_depth(&format!("frame {i}"), f, &limits)?;
        let deep = m.depth() == opencv::core::CV_16U;
        let this = RawFormat {
            width: m.cols() as u32,
            height: m.rows() as u32,
            format: if deep { "gray16" } else { "gray8" }.into(),
        };
        if layout.as_ref().is_some_and(|l| *l != this) {
            bail!(
                "frame {i} is {}×{} {}, unlike the first; raw frames must share one layout",
                this.width,
                this.height,
                this.format
            );
        }
        out.push(if deep {
            m.data_typed::<u16>()?
                .iter()
                .flat_map(|c| c.to_le_bytes())
                .collect()
        } else {
            m.data_bytes()?.to_vec()
        });
        layout = Some(this);
    }
    Ok((out, layout.ok_or_else(|| anyhow::anyhow!("no frames"))?))
}

/// Runs the streams at once and prints one summary line, and the server's when its /metrics
/// answers.
pub async fn bench_stream(args: BenchArgs) -> anyhow::Result<()> {
    let files: Vec<Vec<u8>> = read_images(&args.frames)?
        .into_iter()
        .map(|u| u.bytes)
        .collect();
    if files.is_empty() {
        bail!("no frames in {}", args.frames.display());
    }
    let (files, raw) = if args.raw {
        let (f, layout) = raw_frames(&files)?;
        (f, Some(layout))
    } else {
        (files, None)
    };
    let frames: Vec<Vec<u8>> = (0..args.count)
        .map(|i| files[i % files.len()].clone())
        .collect();
    let mut request = measure_request(args.seeds, Some(args.model), &args.mode)?;
    request.rerun = args.rerun;
    stream_quantities(&mut request, &args.measure, args.z_mm, "largest")?;
    let url = with_token(&args.url, args.token.as_deref());
    let cpu0 = weldvision::telemetry::process_cpu_seconds();
    let server0 = weldvision::client::server_metrics(&args.url, args.token.as_deref()).await;
    let t0 = std::time::Instant::now();
    let run_id = &weldvision::ids::new_id()[..8];
    let requests: Vec<_> = (0..args.streams)
        .map(|i| {
            let mut r = request.clone();
            r.record = args
                .record
                .as_ref()
                .map(|prefix| weldvision_api::RecordRequest {
                    weld_id: format!("{prefix}-{run_id}-{i}"),
                    part: None,
                    tolerance: weldvision_api::Tolerance {
                        width_mm: Some([0.0, 100.0]),
                        max_depth_mm: None,
                    },
                    min_frames: 3,
                    min_confidence: 0.5,
                    append: false,
                });
            r
        })
        .collect();
    let runs = futures_util::future::join_all(
        requests
            .into_iter()
            .map(|r| weldvision::client::run(&url, r, &frames, args.rate, raw.clone())),
    )
    .await;
    let wall = t0.elapsed().as_secs_f64();
    let (mut rtt, mut measured, mut skipped, mut errors) = (Vec::new(), 0u64, 0u64, 0u64);
    for run in runs {
        let run = run?;
        rtt.extend(run.round_trip_ms);
        if let Some(weldvision_api::ServerMessage::Summary {
            measured: m,
            skipped: s,
            errors: e,
            ..
        }) = run.summary
        {
            measured += m;
            skipped += s;
            errors += e;
        }
    }
    let p = |q| weldvision::client::percentile(&rtt, q);
    println!(
        "{} stream(s) × {} frames, {}{}{}: {:.1} frames/s measured ({measured} measured, {skipped} skipped, {errors} errors) in {wall:.2} s; \
         round trip p50 {:.2} ms, p95 {:.2} ms, p99 {:.2} ms, max {:.2} ms; client CPU {:.2} ms/frame",
        args.streams,
        args.count,
        args.mode,
        args.rate.map_or(String::new(), |r| format!(" paced at {r} frames/s")),
        if args.rerun { ", Rerun on" } else { "" },
        measured as f64 / wall,
        p(50.0),
        p(95.0),
        p(99.0),
        p(100.0),
        (weldvision::telemetry::process_cpu_seconds() - cpu0) * 1e3 / (args.streams * args.count) as f64,
    );
    // The server's side, when its /metrics answers (it is on the same host as the stream).
    let server1 = weldvision::client::server_metrics(&args.url, args.token.as_deref()).await;
    if let (Some(a), Some(b)) = (server0, server1) {
        let cpu = b.get("weldvision_process_cpu_seconds") - a.get("weldvision_process_cpu_seconds");
        println!(
            "server: CPU {:.2} ms/frame ({:.0} % of one core over the run), peak RSS {:.1} MiB, {} frames skipped",
            cpu * 1e3 / measured.max(1) as f64,
            100.0 * cpu / wall,
            b.get("weldvision_process_peak_resident_bytes") / 1048576.0,
            b.get("weldvision_stream_skipped_frames_total") - a.get("weldvision_stream_skipped_frames_total"),
        );
    }
    Ok(())
}
