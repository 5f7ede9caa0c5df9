//! End-to-end tests: the real `weldvision` binary on a free port with a temporary data dir,
//! driven over HTTP the way a client does. Owns no product code; only what a client can see.

mod auth;
mod bad_input;
mod circles;
// Where the real image sets are (shared with service/tests).
#[path = "../../service/tests/common/mod.rs"]
mod common;
mod docs;
mod harness;
mod laser;
mod limits;
mod models;
mod mqtt;
mod offline;
mod packaging;
mod pose;
mod position;
mod recording;
mod replicas;
mod shutdown;
mod store_open;
mod stream;
mod uncertainty;
mod view_order;
mod watch;
mod welds;
mod width;
