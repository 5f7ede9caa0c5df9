//! The weldvision service: HTTP and WebSocket routes, streams, weld records, MQTT, Rerun
//! recordings and the command line, over the library crates.
//!
//! The top layer: the only crate with axum, Rerun, MQTT, clocks and ids. `main.rs` is a thin
//! dispatcher over `cli/`; everything below it is one of the library crates (geometry, vision,
//! measure, store, synth), which never import this one.

pub mod client;
pub mod debug;
pub mod http;
pub mod ids;
pub mod offline;
pub mod remedy;
pub mod stream;
pub mod telemetry;
pub mod weld;
