//! Wire types of the weldvision API: what crosses HTTP and the WebSocket, as serde + utoipa types.
//! Owns the JSON shapes and their OpenAPI schemas only; no OpenCV, no I/O, no maths beyond validation.

pub mod common;
pub mod digest;
pub mod laser;
pub mod model;
pub mod pattern;
pub mod pose;
pub mod position;
pub mod problem;
pub mod robot;
pub mod stream;
pub mod weld;

pub use common::*;
pub use digest::sha256_hex;
pub use laser::*;
pub use model::*;
pub use pattern::*;
pub use pose::*;
pub use position::*;
pub use problem::Problem;
pub use robot::*;
pub use stream::*;
pub use weld::*;
