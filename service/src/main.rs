//! The `weldvision` command line: serve, demo, calibrate and measure offline, stream, synth.
//! Owns argument parsing and process setup only; every operation is a library call.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::{Args, Parser, Subcommand, ValueEnum};
use weldvision::calibration::{calibrate_model, Upload};
use weldvision::debug::{Rerun, RerunConfig};
use weldvision::http::{self, AppState, Limits};
use weldvision::store::{ImageStore, ModelStore, SqlStore};
use weldvision::synth::{self, CalibScene, RenderOptions, Renderer};
use weldvision::vision::decode::DecodeLimits;
use weldvision_api::{CalibrationOptions, Pattern, PatternKind};

#[derive(Parser)]
#[command(name = "weldvision", version, about = "Weld vision measuring service")]
struct Cli {
    /// Log format.
    #[arg(
        long,
        global = true,
        value_enum,
        default_value = "text",
        env = "WELDVISION_LOG_FORMAT"
    )]
    log_format: LogFormat,
    #[command(subcommand)]
    command: Command,
}

#[derive(Clone, Copy, ValueEnum)]
enum LogFormat {
    Text,
    Json,
}

#[derive(Subcommand)]
enum Command {
    /// Run the HTTP service.
    Serve(ServeArgs),
    /// Run the service with a synthetic demo camera stored, if the store has no models yet.
    Demo(ServeArgs),
    /// Calibrate offline from a folder of images and print the model as JSON.
    Calibrate(CalibrateArgs),
    /// Render synthetic scenes with known truth.
    #[command(subcommand)]
    Synth(SynthCommand),
    /// Measure frames offline (a folder of images or a video file), printing CSV.
    Measure(MeasureArgs),
    /// Stream a folder of frames to a running service and print each answer as a JSON line.
    Stream(StreamArgs),
    /// Load generator: N concurrent streams of the same frames; frames/s and latency percentiles.
    BenchStream(BenchArgs),
    /// Print the OpenAPI document.
    Openapi,
}

#[derive(Args)]
struct BenchArgs {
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
    /// API token (read role is enough), sent as `?token=`.
    #[arg(long, env = "WELDVISION_TOKEN", hide_env_values = true)]
    token: Option<String>,
}

#[derive(Args)]
struct MeasureArgs {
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

#[derive(Args)]
struct StreamArgs {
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
        }),
        mode,
        rerun: false,
    })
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

async fn bench_stream(args: BenchArgs) -> anyhow::Result<()> {
    let files: Vec<Vec<u8>> = read_images(&args.frames)?
        .into_iter()
        .map(|u| u.bytes)
        .collect();
    if files.is_empty() {
        bail!("no frames in {}", args.frames.display());
    }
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
    let runs = futures_util::future::join_all(
        (0..args.streams)
            .map(|_| weldvision::client::run(&url, request.clone(), &frames, args.rate)),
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

fn measure_offline(args: MeasureArgs) -> anyhow::Result<()> {
    let model = tokio::runtime::Runtime::new()?.block_on(load_model(&args.model, &args.data))?;
    let request = measure_request(args.seeds, None, "lossless")?;
    let frames = weldvision::offline::Frames::open(&args.input)?;
    let n =
        weldvision::offline::measure_to_csv(model, request, frames, &mut std::io::stdout().lock())?;
    eprintln!("measured {n} frames");
    Ok(())
}

async fn stream_client(args: StreamArgs) -> anyhow::Result<()> {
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

#[derive(Args, Clone)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "WELDVISION_ADDR", default_value = "127.0.0.1:8080")]
    addr: String,
    /// Data directory: the SQLite database and the stored calibration images.
    #[arg(long, env = "WELDVISION_DATA", default_value = "./data")]
    data: PathBuf,
    /// Database URL: `postgres://USER:PASSWORD@HOST:PORT/DB` or `sqlite:PATH`; default: SQLite
    /// in the data directory. Several instances may share one PostgreSQL.
    #[arg(long, env = "DATABASE_URL", hide_env_values = true)]
    database_url: Option<String>,
    /// Keep calibration images in the database instead of DATA/images, so that replicas
    /// sharing one PostgreSQL serve each other's images.
    #[arg(long, env = "WELDVISION_IMAGES_IN_DB")]
    images_in_db: bool,
    /// Largest request body, MiB.
    #[arg(long, env = "WELDVISION_MAX_BODY_MB", default_value_t = 256)]
    max_body_mb: usize,
    /// Most images in one calibration request.
    #[arg(long, env = "WELDVISION_MAX_IMAGES", default_value_t = 200)]
    max_images: usize,
    /// Largest image side decoded, pixels.
    #[arg(long, env = "WELDVISION_MAX_IMAGE_SIDE", default_value_t = 16_384)]
    max_image_side: u32,
    /// Largest image decoded, pixels in all.
    #[arg(
        long,
        env = "WELDVISION_MAX_IMAGE_PIXELS",
        default_value_t = 64_000_000
    )]
    max_image_pixels: u64,
    /// Largest stream frame message, MiB.
    #[arg(long, env = "WELDVISION_MAX_FRAME_MB", default_value_t = 64)]
    max_frame_mb: usize,
    /// Frames per second one stream may send (0: no limit). A faster sender is not refused: the
    /// service reads its frames at this rate, so TCP backpressure slows it and nothing is lost.
    #[arg(long, env = "WELDVISION_MAX_STREAM_FPS", default_value_t = 1000.0)]
    max_stream_fps: f64,
    /// A running Rerun viewer every stream and calibration is logged to, e.g.
    /// rerun+http://127.0.0.1:9876/proxy (start one with `rerun`).
    #[arg(long, env = "WELDVISION_RERUN_URL")]
    rerun_url: Option<String>,
    /// Record every stream to an .rrd under DATA/recordings, not only those started with
    /// "rerun": true.
    #[arg(long, env = "WELDVISION_RERUN_RECORD_ALL")]
    rerun_record_all: bool,
    /// Finished recordings kept under DATA/recordings; older ones are deleted.
    #[arg(long, env = "WELDVISION_RERUN_KEEP", default_value_t = 50)]
    rerun_keep: usize,
    /// API tokens, `role:token[:name]` entries (role `read` or `admin`) separated by commas or
    /// newlines. With tokens every /v1 route needs `Authorization: Bearer <token>`.
    #[arg(long, env = "WELDVISION_TOKENS", hide_env_values = true)]
    tokens: Option<String>,
    /// A file of tokens, one `role:token[:name]` per line (`#` comments).
    #[arg(long, env = "WELDVISION_TOKENS_FILE")]
    tokens_file: Option<PathBuf>,
    /// Requests per second allowed from one client IP (0: no limit); the operations routes are
    /// not limited. Over it: 429 `rate_limited` with Retry-After.
    #[arg(long, env = "WELDVISION_RATE_LIMIT", default_value_t = 50.0)]
    rate_limit: f64,
    /// Requests one client IP may send at once above the rate.
    #[arg(long, env = "WELDVISION_RATE_BURST", default_value_t = 100.0)]
    rate_burst: f64,
    /// Stream sessions running at once; more: 429 `too_many_streams` at the upgrade.
    #[arg(long, env = "WELDVISION_MAX_STREAMS", default_value_t = 16)]
    max_streams: usize,
    /// Serve without tokens on an address other than loopback (anyone who reaches the port can
    /// change and delete models).
    #[arg(long, env = "WELDVISION_INSECURE_NO_AUTH")]
    insecure_no_auth: bool,
}

/// The configured tokens; refuses to expose an unauthenticated service beyond loopback.
fn tokens_for(args: &ServeArgs) -> anyhow::Result<weldvision::http::auth::Tokens> {
    use weldvision::http::auth::Tokens;
    let mut text = args.tokens.clone().unwrap_or_default();
    if let Some(path) = &args.tokens_file {
        let file = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the tokens file {}", path.display()))?;
        text.push('\n');
        text.push_str(&file);
    }
    let tokens = Tokens::parse(&text).map_err(|e| anyhow::anyhow!("tokens: {e}"))?;
    let loopback = args
        .addr
        .parse::<std::net::SocketAddr>()
        .map(|a| a.ip().is_loopback())
        .unwrap_or(args.addr.starts_with("localhost:"));
    if tokens.is_empty() && !loopback {
        if !args.insecure_no_auth {
            bail!(
                "refusing to listen on {} without API tokens: set WELDVISION_TOKENS (e.g. admin:$(openssl rand -hex 24)) or --tokens-file, or pass --insecure-no-auth to serve an open API on purpose",
                args.addr
            );
        }
        tracing::warn!(addr = %args.addr, "INSECURE: serving without API tokens beyond loopback; anyone who reaches this port can change and delete models");
    }
    if !tokens.is_empty() {
        tracing::info!(tokens = tokens.len(), "API tokens required on /v1 routes");
    }
    Ok(tokens)
}

#[derive(Args)]
struct CalibrateArgs {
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

#[derive(Subcommand)]
enum SynthCommand {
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

fn init_logs(format: LogFormat) {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info,tower_http=info,sqlx=warn"));
    let builder = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr);
    match format {
        LogFormat::Text => builder.init(),
        LogFormat::Json => builder.json().init(),
    }
}

async fn shutdown_signal() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        if let Ok(mut s) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
        {
            s.recv().await;
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    tracing::info!("shutting down: finishing requests in flight");
}

async fn open_store(args: &ServeArgs) -> anyhow::Result<SqlStore> {
    let store = match &args.database_url {
        Some(url) => SqlStore::open_url(url).await?,
        None => SqlStore::open_dir(&args.data).await?,
    };
    tracing::info!(
        backend = store.backend().name(),
        images_in_db = args.images_in_db,
        "model store open"
    );
    Ok(store)
}

async fn serve(args: ServeArgs, demo: bool) -> anyhow::Result<()> {
    let tokens = tokens_for(&args)?;
    let store: Arc<dyn ModelStore> =
        Arc::new(open_store(&args).await.context("opening the model store")?);
    let images = if args.images_in_db {
        ImageStore::in_database(store.clone())
    } else {
        ImageStore::new(&args.data)
    };
    if demo && store.list().await?.is_empty() {
        seed_demo(store.as_ref(), &images).await?;
    }
    let limits = Limits {
        max_body_bytes: args.max_body_mb * 1024 * 1024,
        max_images: args.max_images,
        decode: DecodeLimits {
            max_side: args.max_image_side,
            max_pixels: args.max_image_pixels,
        },
        max_frame_bytes: args.max_frame_mb * 1024 * 1024,
        max_stream_fps: args.max_stream_fps,
    };
    let rerun = Rerun::new(RerunConfig {
        dir: args.data.join("recordings"),
        url: args.rerun_url.clone(),
        record_all: args.rerun_record_all,
        keep: args.rerun_keep,
    })
    .context("setting up the Rerun sink")?;
    let state = AppState {
        store,
        images,
        limits,
        rerun,
        watchers: Default::default(),
        tokens,
        rate: weldvision::http::limits::RateLimit::new(args.rate_limit, args.rate_burst),
        streams: weldvision::http::limits::StreamSlots::new(args.max_streams),
    };
    let listener = tokio::net::TcpListener::bind(&args.addr)
        .await
        .with_context(|| format!("cannot listen on {}", args.addr))?;
    tracing::info!(addr = %listener.local_addr()?, data = %args.data.display(), "weldvision listening; API docs at /docs");
    axum::serve(
        listener,
        http::router(state).into_make_service_with_connect_info::<std::net::SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown_signal())
    .await?;
    Ok(())
}

const DEMO_PATTERN: &str = "chessboard:9x6:20";

/// Calibrates a synthetic set so a new user has a model to look at.
async fn seed_demo(store: &dyn ModelStore, images: &ImageStore) -> anyhow::Result<()> {
    tracing::info!("rendering and calibrating a synthetic demo camera (a few seconds)");
    let (uploads, model) = tokio::task::spawn_blocking(|| -> anyhow::Result<_> {
        let uploads = render_calib_set(12, 7, DEMO_PATTERN)?;
        let model = calibrate_model(
            &uploads,
            &parse_pattern(DEMO_PATTERN)?,
            &CalibrationOptions::default(),
            &DecodeLimits::default(),
            Some("demo camera (synthetic)".into()),
        )?;
        Ok((uploads, model))
    })
    .await??;
    for u in &uploads {
        images.put(&u.bytes).await?;
    }
    store.create(&model).await?;
    tracing::info!(id = %model.id, rms_px = ?model.rms_px, "demo model stored");
    Ok(())
}

fn render_scene(views: usize, seed: u64, pattern: &str) -> anyhow::Result<CalibScene> {
    let pattern = parse_pattern(pattern)?;
    let Some(target) = synth::target::for_pattern(&pattern) else {
        bail!("the renderer draws chessboards and circle grids");
    };
    let (camera, w, h) = synth::calib::wide_angle_camera();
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

fn render_calib_set(views: usize, seed: u64, pattern: &str) -> anyhow::Result<Vec<Upload>> {
    Ok(render_scene(views, seed, pattern)?
        .encode_png()?
        .into_iter()
        .map(|(file, bytes)| Upload { file, bytes })
        .collect())
}

fn read_images(dir: &Path) -> anyhow::Result<Vec<Upload>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                ["png", "jpg", "jpeg", "bmp", "tif", "tiff"]
                    .contains(&e.to_ascii_lowercase().as_str())
            })
        })
        .collect();
    files.sort();
    files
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

fn calibrate_offline(args: CalibrateArgs) -> anyhow::Result<()> {
    let pattern = parse_pattern(&args.pattern)?;
    let options: CalibrationOptions = match &args.options {
        Some(o) => serde_json::from_str(o).context("--options is not valid options JSON")?,
        None => CalibrationOptions::default(),
    };
    let uploads = read_images(&args.dir)?;
    let model = calibrate_model(
        &uploads,
        &pattern,
        &options,
        &DecodeLimits::default(),
        args.name,
    )?;
    println!("{}", serde_json::to_string_pretty(&model)?);
    Ok(())
}

fn synth_calib(outdir: &Path, views: usize, seed: u64, pattern: &str) -> anyhow::Result<()> {
    let scene = render_scene(views, seed, pattern)?;
    std::fs::create_dir_all(outdir)?;
    for (name, bytes) in scene.encode_png()? {
        std::fs::write(outdir.join(name), bytes)?;
    }
    std::fs::write(
        outdir.join("truth.json"),
        serde_json::to_string_pretty(&scene.truth())?,
    )?;
    eprintln!("wrote {views} views and truth.json to {}", outdir.display());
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
    rig: &weldvision::synth::laser::LaserRig,
) -> anyhow::Result<()> {
    let model = rig.posed_model()?;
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

fn synth_laser(
    outdir: &Path,
    seed: u64,
    torch_size: (usize, usize),
    torch_jpeg: bool,
) -> anyhow::Result<()> {
    use weldvision::synth::laser::{render, HeightField, LaserLook, LaserRig};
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
    use weldvision::synth::bead::{BeadOptions, BeadScene};
    use weldvision::synth::laser::{overlay, render, HeightField, LaserLook, LaserRig};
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

fn synth_bead(outdir: &Path, frames: usize, seed: u64, angle: f64) -> anyhow::Result<()> {
    use weldvision::synth::bead::{BeadOptions, BeadScene};
    let scene = BeadScene::generate(frames, seed, angle, &BeadOptions::default())?;
    std::fs::create_dir_all(outdir)?;
    let mut truth = Vec::new();
    for (i, f) in scene.frames.iter().enumerate() {
        let name = format!("frame{i:04}.jpg");
        write_jpeg(&outdir.join(&name), &f.image, 92)?;
        truth.push(serde_json::json!({"file": name, "width_mm": f.width_mm, "edges_grid_mm": f.edges_grid_mm}));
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
    let grid = weldvision::synth::target::for_pattern(&rig.grid).context("a drawable grid")?;
    let working = weldvision::synth::Renderer::new(rig.camera.clone(), rig.width, rig.height, 2)
        .render(
            grid.as_ref(),
            &cw,
            &weldvision::synth::RenderOptions::default(),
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

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logs(cli.log_format);
    // Every command runs its OpenCV work the way the service does (calibrate and measure
    // offline share its code): parallel across images and frames, OpenCV's pool off.
    weldvision::vision::own_the_threads().context("configuring OpenCV's threads")?;
    match cli.command {
        Command::Serve(args) => tokio::runtime::Runtime::new()?.block_on(serve(args, false)),
        Command::Demo(args) => tokio::runtime::Runtime::new()?.block_on(serve(args, true)),
        Command::Calibrate(args) => calibrate_offline(args),
        Command::Synth(SynthCommand::Bead {
            outdir,
            frames,
            seed,
            angle,
        }) => synth_bead(&outdir, frames, seed, angle),
        Command::Synth(SynthCommand::Laser {
            outdir,
            seed,
            torch_size,
            torch_jpeg,
        }) => synth_laser(&outdir, seed, torch_size, torch_jpeg),
        Command::Synth(SynthCommand::Calib {
            outdir,
            views,
            seed,
            pattern,
        }) => synth_calib(&outdir, views, seed, &pattern),
        Command::Measure(args) => measure_offline(args),
        Command::Stream(args) => tokio::runtime::Runtime::new()?.block_on(stream_client(args)),
        Command::BenchStream(args) => tokio::runtime::Runtime::new()?.block_on(bench_stream(args)),
        Command::Openapi => {
            println!("{}", http::openapi().to_pretty_json()?);
            Ok(())
        }
    }
}
