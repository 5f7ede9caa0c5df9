//! Synthetic scenes with known truth: targets rendered through an exact OpenCV camera model.
//! Owns rendering and the truth that goes with it; used by tests, the demo and benchmarks, never by measuring.

pub mod bead;
pub mod calib;
pub mod laser;
pub mod render;
pub mod rng;
pub mod target;
pub mod torch;

pub use calib::{CalibScene, SynthView};
pub use render::{RenderOptions, Renderer};
pub use target::Target;
