//! The `weldvision` command line: serve, demo, calibrate and measure offline, stream, synth.
//! Owns argument parsing, process setup and the dispatch: each command is a module of `cli/`.

mod cli;

use anyhow::Context;
use clap::{Parser, Subcommand, ValueEnum};
use cli::{bench, calibrate, measure, serve, stream, synth};
use weldvision::http;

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
    Serve(serve::ServeArgs),
    /// Run the service with a synthetic demo camera stored, if the store has no models yet.
    Demo(serve::ServeArgs),
    /// Calibrate offline from a folder of images and print the model as JSON.
    Calibrate(calibrate::CalibrateArgs),
    /// Render synthetic scenes with known truth.
    #[command(subcommand)]
    Synth(synth::SynthCommand),
    /// Measure frames offline (a folder of images or a video file), printing CSV.
    Measure(measure::MeasureArgs),
    /// Stream a folder of frames to a running service and print each answer as a JSON line.
    Stream(stream::StreamArgs),
    /// Load generator: N concurrent streams of the same frames; frames/s and latency percentiles.
    BenchStream(bench::BenchArgs),
    /// Print the OpenAPI document.
    Openapi,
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

/// Every command's failure ends the process as one line on stderr (the causes joined by `: `)
/// and exit status 1.
fn main() -> std::process::ExitCode {
    match run() {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

fn run() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_logs(cli.log_format);
    // Every command runs its OpenCV work the way the service does (calibrate and measure
    // offline share its code): parallel across images and frames, OpenCV's pool off.
    weldvision_vision::own_the_threads().context("configuring OpenCV's threads")?;
    match cli.command {
        Command::Serve(args) => tokio::runtime::Runtime::new()?.block_on(serve::serve(args, false)),
        Command::Demo(args) => tokio::runtime::Runtime::new()?.block_on(serve::serve(args, true)),
        Command::Calibrate(args) => calibrate::calibrate_offline(args),
        Command::Synth(command) => synth::run(command),
        Command::Measure(args) => measure::measure_offline(args),
        Command::Stream(args) => {
            tokio::runtime::Runtime::new()?.block_on(stream::stream_client(args))
        }
        Command::BenchStream(args) => {
            tokio::runtime::Runtime::new()?.block_on(bench::bench_stream(args))
        }
        Command::Openapi => {
            println!("{}", http::openapi().to_pretty_json()?);
            Ok(())
        }
    }
}
