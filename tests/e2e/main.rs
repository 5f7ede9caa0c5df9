//! End-to-end tests: the real `weldvision` binary on a free port with a temporary data dir,
//! driven over HTTP the way a client does. Owns no product code; only what a client can see.

mod auth;
mod bad_input;
mod circles;
mod deployment;
mod docs;
mod haproxy;
mod harness;
mod hostile;
mod laser;
mod limits;
mod manifests;
mod models;
mod mqtt;
mod mqtt_tls;
mod offline;
mod packaging;
mod pose;
mod position;
mod recording;
mod replicas;
mod robot;
mod shutdown;
mod store_open;
mod stream;
mod uncertainty;
mod view_order;
mod watch;
mod welds;
mod width;
