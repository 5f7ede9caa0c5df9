//! Test helpers for weldvision: where the real image sets are, and the loud skip when one is
//! missing.
//!
//! The one place that knows where real images are. Sets whose licence allows it are in the
//! repository (`service/testkit/data/`, e.g. the MIT udacity chessboard); sets that may not be
//! redistributed are looked for in `$WELDVISION_TEST_DATA`, then in `shared/data` beside the
//! repository. A test whose set is absent says so loudly on stderr (`SKIPPED <test>: <reason>`,
//! also appended to `$WELDVISION_SKIP_LOG`, which scripts/test prints at the end) and skips,
//! except under CI (`CI` set), which has the data: there it fails. A dev-dependency only.
#![warn(missing_docs)]

use std::path::{Path, PathBuf};

/// The repository's root: two levels above the manifest folder of the crate under test, which
/// cargo gives the test process (`CARGO_MANIFEST_DIR` at run time), else two above this
/// crate's as compiled. Run time comes first: builds of several clones that share one target
/// directory reuse this crate's build, and with it the path of whichever clone compiled it.
fn repo_root() -> PathBuf {
    let run = std::env::var_os("CARGO_MANIFEST_DIR").map(PathBuf::from);
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    run.into_iter()
        .chain([built.clone()])
        .filter_map(|m| m.ancestors().nth(2).map(Path::to_path_buf))
        .find(|root| root.join("service/testkit").is_dir())
        .unwrap_or_else(|| built.ancestors().nth(2).unwrap_or(&built).to_path_buf())
}

/// The real sets kept in the repository: `service/testkit/data/`.
pub fn repo_data_dir() -> PathBuf {
    repo_root().join("service/testkit/data")
}

/// The udacity chessboard photos (MIT, in the repository: always there).
pub fn udacity() -> PathBuf {
    repo_data_dir().join("chessboard-udacity")
}

/// Where a set that is not in the repository may be: `$WELDVISION_TEST_DATA/NAME`, then
/// `shared/data/NAME` beside the repository.
fn candidates(name: &str) -> Vec<PathBuf> {
    let mut dirs = Vec::new();
    if let Some(root) = std::env::var_os("WELDVISION_TEST_DATA") {
        dirs.push(PathBuf::from(root).join(name));
    }
    // shared/ sits beside REPO.
    let root = repo_root();
    let beside = root.parent().unwrap_or(&root);
    dirs.push(beside.join("shared/data").join(name));
    dirs
}

/// The folder of the real set `name` for `test`, or `None` after saying on stderr which test was
/// skipped and why. Under CI a missing set fails the test instead: CI has every set.
pub fn real_data(test: &str, name: &str) -> Option<PathBuf> {
    let in_repo = repo_data_dir().join(name);
    if in_repo.is_dir() {
        return Some(in_repo);
    }
    let dirs = candidates(name);
    if let Some(dir) = dirs.iter().find(|d| d.is_dir()) {
        return Some(dir.clone());
    }
    let looked: Vec<String> = dirs.iter().map(|d| d.display().to_string()).collect();
    let reason = format!(
        "the real image set {name}/ is not here (looked in {}); it may not be redistributed, so \
         the repository does not carry it: set WELDVISION_TEST_DATA to the folder holding {name}/",
        looked.join(", ")
    );
    assert!(
        std::env::var_os("CI").is_none(),
        "{test}: {reason} (CI is set, and CI must have every real set)"
    );
    eprintln!("SKIPPED {test}: {reason}");
    // cargo test hides a passing test's stderr: scripts/test names the skips again at the end.
    if let Some(log) = std::env::var_os("WELDVISION_SKIP_LOG") {
        use std::io::Write;
        if let Ok(mut f) = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(log)
        {
            let _ = writeln!(f, "SKIPPED {test}: {reason}");
        }
    }
    None
}

/// The `.jpg` files of a folder, sorted by name.
pub fn jpgs(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "jpg"))
        .collect();
    files.sort();
    files
}

/// What `shared/data/README.md` says of `lightplane-dots` (a real line-laser rig: a 7×7 dot board
/// at six poses, each photographed with the laser off and on, 1920×1080 colour JPEG).
pub mod lightplane_dots {
    /// The folder's name under the real data root.
    pub const NAME: &str = "lightplane-dots";
    /// The laser-off photos, in pose order.
    pub const BOARDS: [&str; 6] = [
        "board0.jpg",
        "board1.jpg",
        "board2.jpg",
        "board3.jpg",
        "board4.jpg",
        "board5.jpg",
    ];
    /// The photos with the line, in the same order.
    pub const LASERS: [&str; 6] = [
        "laser0.jpg",
        "laser1.jpg",
        "laser2.jpg",
        "laser3.jpg",
        "laser4.jpg",
        "laser5.jpg",
    ];
    /// The grid: dots per row, rows, centre spacing (mm); a symmetric circle grid.
    pub const GRID: (u32, u32, f64) = (7, 7, 37.5);
}

/// What `shared/data/laser-plane-board/README.md` says of that set (six 640×480 photos of an
/// 8×6 chessboard with 40 mm squares and a green laser line): the source's own lens and the
/// reference light plane, for the suites that check the board method against it.
pub mod laser_plane_board {
    /// The folder's name under the real data root.
    pub const NAME: &str = "laser-plane-board";
    /// The photos, in pose order.
    pub const FILES: [&str; 6] = [
        "0_right.jpg",
        "1_right.jpg",
        "2_right.jpg",
        "3_right.jpg",
        "4_right.jpg",
        "5_right.jpg",
    ];
    /// Image size, px (width, height).
    pub const SIZE: (u32, u32) = (640, 480);
    /// The board's inner corners (along the long side, along the short) and square, mm.
    pub const BOARD: (u32, u32, f64) = (8, 6, 40.0);
    /// The source's camera matrix (non-square pixels).
    pub const K: [[f64; 3]; 3] = [
        [514.41205, 0.0, 329.83671],
        [0.0, 685.92876, 237.71471],
        [0.0, 0.0, 1.0],
    ];
    /// The source's distortion (k1, k2, p1, p2, k3).
    pub const DIST: [f64; 5] = [-0.350373, 0.158447, 0.000735, -0.000231, 0.0];
    /// The reference fit's plane normal in camera coordinates (not of unit length as printed).
    pub const REFERENCE_N: [f64; 3] = [-0.9999, -0.0151, -0.0052];
    /// The reference fit's distance of the plane from the camera centre, mm.
    pub const REFERENCE_D_MM: f64 = 39.4;
    /// The reference fit's residual, RMS mm (over about 1200 stripe points).
    pub const REFERENCE_RMS_MM: f64 = 0.29;
}
