//! `weldvision serve` and `demo`: the service's flags, tokens, model store, limits and graceful
//! shutdown, and the synthetic camera `demo` stores first.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{bail, Context};
use clap::Args;
use weldvision::debug::{Rerun, RerunConfig};
use weldvision::http::{self, AppState, Limits};
use weldvision_api::CalibrationOptions;
use weldvision_measure::calibration::{calibrate_model, Upload};
use weldvision_store::{ImageStore, ModelStore, SqlStore};
use weldvision_vision::decode::DecodeLimits;

use super::{parse_pattern, render_scene};

/// The target of this module's log lines: the binary's, as when they were logged from main.rs,
/// so log filters and JSON log readers see them unchanged.
const LOG: &str = "weldvision";

#[derive(Args, Clone)]
pub struct ServeArgs {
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
    /// API tokens, `role:token[:name]` entries (role `read`, `write` or `admin`) separated by
    /// commas or newlines. With tokens every /v1 route needs `Authorization: Bearer <token>`:
    /// `read` GETs and measures, `write` also stores (calibrations, poses, planes, imports,
    /// streams with a weld record), `admin` also deletes.
    #[arg(long, env = "WELDVISION_TOKENS", hide_env_values = true)]
    tokens: Option<String>,
    /// A file of tokens, one `role:token[:name]` per line (`#` comments).
    #[arg(long, env = "WELDVISION_TOKENS_FILE")]
    tokens_file: Option<PathBuf>,
    /// Requests per second allowed from one client address (0: no limit); the operations routes
    /// are not limited. Over it: 429 `rate_limited` with Retry-After. Behind a reverse proxy
    /// the address is the one it forwarded, when it is one of --trusted-proxies.
    #[arg(long, env = "WELDVISION_RATE_LIMIT", default_value_t = 50.0)]
    rate_limit: f64,
    /// Requests one client address may send at once above the rate.
    #[arg(long, env = "WELDVISION_RATE_BURST", default_value_t = 100.0)]
    rate_burst: f64,
    /// Requests per second allowed with one token, from all its clients together (0: no limit).
    /// Over it: 429 `rate_limited` with Retry-After.
    #[arg(long, env = "WELDVISION_TOKEN_RATE_LIMIT", default_value_t = 200.0)]
    token_rate_limit: f64,
    /// Requests one token may send at once above its rate.
    #[arg(long, env = "WELDVISION_TOKEN_RATE_BURST", default_value_t = 400.0)]
    token_rate_burst: f64,
    /// Reverse proxies (load balancers) whose forwarded client address is believed, addresses
    /// or CIDRs separated by commas, e.g. 10.0.0.0/8,127.0.0.1. From any other peer the
    /// forwarding header is ignored (a client could have written it).
    #[arg(long, env = "WELDVISION_TRUSTED_PROXIES", default_value = "")]
    trusted_proxies: String,
    /// The header the trusted proxies write the client's address in; the other is ignored.
    #[arg(
        long,
        env = "WELDVISION_FORWARDED_HEADER",
        value_enum,
        default_value = "x-forwarded-for"
    )]
    forwarded_header: weldvision::http::proxies::ForwardedHeader,
    /// Stream sessions running at once; more: 429 `too_many_streams` at the upgrade.
    #[arg(long, env = "WELDVISION_MAX_STREAMS", default_value_t = 16)]
    max_streams: usize,
    /// On SIGTERM or Ctrl-C, seconds to keep serving while stream sessions are open (each ends
    /// with its client's `stop`: its summary sent, its weld record judged); then, or at a second
    /// signal, the service stops. 0: stop at once.
    #[arg(long, env = "WELDVISION_DRAIN_SECONDS", default_value_t = 60)]
    drain_seconds: u64,
    /// Serve without tokens on an address other than loopback (anyone who reaches the port can
    /// change and delete models).
    #[arg(long, env = "WELDVISION_INSECURE_NO_AUTH")]
    insecure_no_auth: bool,
    /// MQTT broker for weld records' events, verdicts and live feed: mqtt://HOST[:PORT] (port
    /// 1883) or mqtts://HOST[:PORT] (TLS, port 8883); no user or password in it (absent:
    /// records are stored and served over REST only).
    #[arg(long, env = "WELDVISION_MQTT_URL")]
    mqtt_url: Option<String>,
    /// Topic prefix: PREFIX/welds/{weld_id}/event, …/verdict, …/live.
    #[arg(long, env = "WELDVISION_MQTT_PREFIX", default_value = "weldvision")]
    mqtt_prefix: String,
    /// With mqtts://: the CA bundle (PEM) the broker's certificate must be signed by; absent:
    /// the system's roots, /etc/ssl/certs/ca-certificates.crt (or the file SSL_CERT_FILE names).
    #[arg(long, env = "WELDVISION_MQTT_CA")]
    mqtt_ca: Option<PathBuf>,
    /// With mqtts://: a client certificate (PEM, its chain after it) for brokers that require
    /// one; needs --mqtt-client-key.
    #[arg(long, env = "WELDVISION_MQTT_CLIENT_CERT")]
    mqtt_client_cert: Option<PathBuf>,
    /// The client certificate's private key (PEM: PKCS#8, RSA or EC).
    #[arg(long, env = "WELDVISION_MQTT_CLIENT_KEY")]
    mqtt_client_key: Option<PathBuf>,
    /// User name for the broker. Its password comes from the environment variable
    /// WELDVISION_MQTT_PASSWORD or from --mqtt-password-file, never from the command line.
    #[arg(long, env = "WELDVISION_MQTT_USERNAME")]
    mqtt_username: Option<String>,
    /// A file holding the broker password (a trailing newline is dropped), e.g. a mounted
    /// Kubernetes Secret; instead of WELDVISION_MQTT_PASSWORD.
    #[arg(long, env = "WELDVISION_MQTT_PASSWORD_FILE")]
    mqtt_password_file: Option<PathBuf>,
}

/// The MQTT settings, their files read and checked (`None` without --mqtt-url).
fn mqtt_for(args: &ServeArgs) -> anyhow::Result<Option<weldvision::weld::mqtt::MqttConfig>> {
    use weldvision::weld::mqtt::{MqttConfig, MqttFlags};
    let Some(url) = &args.mqtt_url else {
        for (flag, given) in [
            ("--mqtt-ca", args.mqtt_ca.is_some()),
            ("--mqtt-client-cert", args.mqtt_client_cert.is_some()),
            ("--mqtt-client-key", args.mqtt_client_key.is_some()),
            ("--mqtt-username", args.mqtt_username.is_some()),
            ("--mqtt-password-file", args.mqtt_password_file.is_some()),
        ] {
            if given {
                bail!("{flag} is given without --mqtt-url: add the broker, mqtts://HOST[:PORT]");
            }
        }
        return Ok(None);
    };
    let flags = MqttFlags {
        url: url.clone(),
        prefix: args.mqtt_prefix.clone(),
        ca: args.mqtt_ca.clone(),
        client_cert: args.mqtt_client_cert.clone(),
        client_key: args.mqtt_client_key.clone(),
        username: args.mqtt_username.clone(),
        password: std::env::var("WELDVISION_MQTT_PASSWORD").ok(),
        password_file: args.mqtt_password_file.clone(),
        system_roots: std::env::var_os("SSL_CERT_FILE").map(PathBuf::from),
    };
    let config = MqttConfig::from_flags(&flags).map_err(|e| anyhow::anyhow!(e))?;
    if config.username.is_some() && config.tls.is_none() {
        tracing::warn!(target: LOG, broker = %config, "MQTT credentials go to the broker unencrypted over mqtt://; use mqtts:// where the broker offers TLS");
    }
    Ok(Some(config))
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
        tracing::warn!(target: LOG, addr = %args.addr, "INSECURE: serving without API tokens beyond loopback; anyone who reaches this port can change and delete models");
    }
    if !tokens.is_empty() {
        tracing::info!(target: LOG, tokens = tokens.len(), "API tokens required on /v1 routes");
    }
    Ok(tokens)
}

/// The per-client and per-token limits and the proxies believed.
fn rate_limit(args: &ServeArgs) -> anyhow::Result<weldvision::http::limits::RateLimit> {
    use weldvision::http::limits::{Buckets, RateLimit};
    let proxies = weldvision::http::proxies::TrustedProxies::parse(
        &args.trusted_proxies,
        args.forwarded_header,
    )
    .map_err(|e| anyhow::anyhow!(e))?;
    if !proxies.is_empty() {
        tracing::info!(target: LOG, proxies = %args.trusted_proxies, header = ?args.forwarded_header, "client addresses from trusted proxies' forwarding header");
    }
    Ok(RateLimit {
        per_client: Buckets::new(args.rate_limit, args.rate_burst),
        per_token: Buckets::new(args.token_rate_limit, args.token_rate_burst),
        proxies,
    })
}

async fn open_store(args: &ServeArgs) -> anyhow::Result<SqlStore> {
    let store = match &args.database_url {
        Some(url) => SqlStore::open_url(url).await?,
        None => SqlStore::open_dir(&args.data).await?,
    };
    tracing::info!(
        target: LOG,
        backend = store.backend().name(),
        images_in_db = args.images_in_db,
        "model store open"
    );
    Ok(store)
}

/// Runs the service until Ctrl-C or SIGTERM; with `demo`, first stores the demo camera if the
/// store has no models yet.
pub async fn serve(args: ServeArgs, demo: bool) -> anyhow::Result<()> {
    let tokens = tokens_for(&args)?;
    let mqtt = mqtt_for(&args)?;
    let sql = Arc::new(open_store(&args).await.context("opening the model store")?);
    let store: Arc<dyn ModelStore> = sql.clone();
    // Records whose writer died with an earlier run are judged interrupted before anything else.
    let settled = weldvision::weld::settle_stale(sql.as_ref()).await?;
    if settled > 0 {
        tracing::warn!(target: LOG, records = settled, "weld records left running by an earlier run are now interrupted");
    }
    if let Some(m) = &mqtt {
        tracing::info!(target: LOG, broker = %m, prefix = %m.prefix, login = %m.describe(), "weld records published over MQTT");
    }
    let records = weldvision::weld::Records {
        store: sql.clone(),
        mqtt: mqtt.as_ref().map(weldvision::weld::mqtt::Mqtt::start),
    };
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
    let mut rerun = Rerun::new(RerunConfig {
        dir: args.data.join("recordings"),
        url: args.rerun_url.clone(),
        record_all: args.rerun_record_all,
        keep: args.rerun_keep,
    })
    .context("setting up the Rerun sink")?;
    // Recordings go where the images go: with them in the database, any replica serves both.
    if args.images_in_db {
        rerun = rerun.with_archive(weldvision::debug::Archive::start(
            sql.clone(),
            args.rerun_keep,
        ));
    }
    // Every replica's sessions listed and watchable from any, over the shared PostgreSQL.
    let watchers = weldvision::stream::watch::Watchers::with_bus(
        weldvision::stream::Bus::start(sql.clone()).await,
    );
    let slots = weldvision::http::limits::StreamSlots::new(args.max_streams);
    let state = AppState {
        store,
        images,
        limits,
        rerun,
        watchers,
        tokens,
        rate: rate_limit(&args)?,
        streams: slots.clone(),
        records,
    };
    let listener = tokio::net::TcpListener::bind(&args.addr)
        .await
        .with_context(|| format!("cannot listen on {}", args.addr))?;
    tracing::info!(target: LOG, addr = %listener.local_addr()?, data = %args.data.display(), "weldvision listening; API docs at /docs");
    axum::serve(
        listener,
        http::router(state).into_make_service_with_connect_info::<std::net::SocketAddr>(),
    )
    .with_graceful_shutdown(shutdown_signal(
        slots,
        std::time::Duration::from_secs(args.drain_seconds),
    ))
    .await?;
    Ok(())
}

/// SIGTERM and Ctrl-C, each time one comes.
struct Signals {
    #[cfg(unix)]
    term: Option<tokio::signal::unix::Signal>,
}

impl Signals {
    fn new() -> Self {
        Self {
            #[cfg(unix)]
            term: tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok(),
        }
    }

    async fn next(&mut self) {
        let ctrl_c = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        #[cfg(unix)]
        let term = async {
            match self.term.as_mut() {
                Some(s) => {
                    s.recv().await;
                }
                None => std::future::pending::<()>().await,
            }
        };
        #[cfg(not(unix))]
        let term = std::future::pending::<()>();
        tokio::select! { _ = ctrl_c => {}, _ = term => {} }
    }
}

/// Resolves when the service should stop taking requests: at a signal once no stream session
/// is open, or when `drain` has passed since the signal, or at a second signal. While it waits
/// everything is served as before (a load balancer stops sending new clients to a pod it is
/// stopping), so open streams end as their clients end them, summaries and weld records whole.
async fn shutdown_signal(slots: weldvision::http::limits::StreamSlots, drain: std::time::Duration) {
    let mut signals = Signals::new();
    signals.next().await;
    // Draining from here: /readyz 503, no new streams or writes; open streams go on.
    slots.drain();
    let open = slots.open();
    if open > 0 && !drain.is_zero() {
        tracing::info!(target: LOG, open, drain_seconds = drain.as_secs(), "stopping: waiting for open streams to end (a second signal stops at once)");
        let deadline = tokio::time::Instant::now() + drain;
        loop {
            tokio::select! {
                _ = signals.next() => {
                    tracing::warn!(target: LOG, open = slots.open(), "second signal: stopping with streams open");
                    break;
                }
                _ = tokio::time::sleep_until(deadline) => {
                    tracing::warn!(target: LOG, open = slots.open(), "drain time over: stopping with streams open");
                    break;
                }
                _ = tokio::time::sleep(std::time::Duration::from_millis(100)) => {
                    if slots.open() == 0 {
                        break;
                    }
                }
            }
        }
    }
    tracing::info!(target: LOG, "shutting down: finishing requests in flight");
}

const DEMO_PATTERN: &str = "chessboard:9x6:20";

/// Calibrates a synthetic set so a new user has a model to look at.
async fn seed_demo(store: &dyn ModelStore, images: &ImageStore) -> anyhow::Result<()> {
    tracing::info!(
        target: LOG,
        "rendering and calibrating a synthetic demo camera (a few seconds)"
    );
    let (uploads, model) = tokio::task::spawn_blocking(|| -> anyhow::Result<_> {
        let mut uploads = render_calib_set(12, 7, DEMO_PATTERN)?;
        let model = calibrate_model(
            &mut uploads,
            &parse_pattern(DEMO_PATTERN)?,
            &CalibrationOptions::default(),
            &DecodeLimits::default(),
            weldvision::ids::model_stamp(Some("demo camera (synthetic)".into())),
        )?
        .model;
        Ok((uploads, model))
    })
    .await??;
    for u in &uploads {
        images.put(&u.bytes).await?;
    }
    store.create(&model).await?;
    tracing::info!(target: LOG, id = %model.id, rms_px = ?model.rms_px, "demo model stored");
    Ok(())
}

fn render_calib_set(views: usize, seed: u64, pattern: &str) -> anyhow::Result<Vec<Upload>> {
    Ok(render_scene(views, seed, pattern)?
        .encode_png()?
        .into_iter()
        .map(|(file, bytes)| Upload { file, bytes })
        .collect())
}
