//! Accuracy against known truth (rendered scenes) and against references on real images: the
//! calibration, circle grids, the pose, the light plane and depth, positioning, uncertainty, the
//! bead width, frames without a bead, and partial JPEG decodes. One test binary, a module per subject.

mod calibration;
mod circles;
mod common;
mod hand_eye;
mod laser;
mod laser_board;
mod laser_rig;
mod no_bead;
mod partial_decode;
mod pose;
mod position;
mod uncertainty;
mod width;
mod width_hdr;
mod width_looks;
