//! A virtual torch with known truth (PAW paper III-C): a narrow camera rigidly on the nozzle,
//! a grid on the work surface, machine Z up, and the two CNC readings. Owns the truth only.

use nalgebra::{Matrix3, Vector3};
use weldvision_api::{MachineReadings, Pattern};

use weldvision_geometry::{AxisMap, CameraModel, Rigid};

/// The rig: where the camera sits on the torch and the readings of the calibration routine.
#[derive(Debug, Clone)]
pub struct TorchRig {
    /// The torch camera's lens: intrinsics and distortion.
    pub camera: CameraModel,
    /// Image width, px.
    pub width: usize,
    /// Image height, px.
    pub height: usize,
    /// The calibration grid lying on the work surface.
    pub grid: Pattern,
    /// The grid → machine axis map parsed from [`Self::grid_to_machine`].
    pub map: AxisMap,
    /// Grid X and Y along machine axes, as text (`x,-y`: grid Y along machine −y).
    pub grid_to_machine: &'static str,
    /// The reading with the tip at the grid origin.
    pub cnc_origin: Vector3<f64>,
    /// The reading when the working-position image is taken.
    pub cnc_capture: Vector3<f64>,
    /// Camera → nozzle (nozzle axes = machine axes): the truth a calibration must recover.
    pub nc: Rigid,
}

impl TorchRig {
    /// Like the PAW paper's: 800×600, f = 8000 px, a 9×6 grid of 1.2 mm squares, the camera
    /// 200 mm from the grid centre and tilted `tilt_deg` from the vertical, machine Z up (`x,-y`).
    pub fn paw_like(tilt_deg: f64) -> Self {
        Self::paw_like_sized(tilt_deg, 800, 600)
    }

    /// [`Self::paw_like`] with a `width`×`height` sensor of the same pixel angle across: f
    /// scaled by width / 800, the principal point at the centre (for larger-frame benchmarks).
    pub fn paw_like_sized(tilt_deg: f64, width: usize, height: usize) -> Self {
        Self::paw_like_scaled(tilt_deg, width, height, 1.0)
    }

    /// [`Self::paw_like_sized`] with the focal length times `focal_scale`: the same camera
    /// position, a finer (above 1) or coarser (below 1) image scale than its ≈ 0.025 mm/px.
    pub fn paw_like_scaled(tilt_deg: f64, width: usize, height: usize, focal_scale: f64) -> Self {
        let f = 8000.0 * focal_scale * width as f64 / 800.0;
        let (cx, cy) = ((width as f64 - 1.0) / 2.0, (height as f64 - 1.0) / 2.0);
        let camera = CameraModel::new(
            Matrix3::new(f, 0.0, cx, 0.0, f, cy, 0.0, 0.0, 1.0),
            &[3.0, 0.0, 0.0, 0.0, 0.0],
        );
        let grid = Pattern::chessboard(9, 6, 1.2);
        let grid_to_machine = "x,-y";
        let map = AxisMap::parse(grid_to_machine).expect("a valid axis map");
        let cnc_origin = Vector3::new(120.0, 80.0, 5.0);
        let cnc_capture = Vector3::new(128.0, 74.0, 20.0);
        let centre_w = Vector3::new(4.0 * grid.square_mm, 2.5 * grid.square_mm, 0.0);
        let centre_m = cnc_origin + map.grid_to_machine() * centre_w;
        let tilt = tilt_deg.to_radians();
        let horizontal = Vector3::new(-0.3, 0.954, 0.0).normalize();
        let camera_m = centre_m + 200.0 * (horizontal * tilt.sin() + Vector3::z() * tilt.cos());
        let z = (centre_m - camera_m).normalize();
        let x = (Vector3::x() - z * z.x).normalize();
        let y = z.cross(&x);
        let nc = Rigid::new(Matrix3::from_columns(&[x, y, z]), camera_m - cnc_capture);
        Self {
            camera,
            width,
            height,
            grid,
            map,
            grid_to_machine,
            cnc_origin,
            cnc_capture,
            nc,
        }
    }

    /// Nozzle → grid at the capture position: x_W = R_WN · x_N + t_WN.
    pub fn wn(&self) -> Rigid {
        let g = self.map.machine_to_grid();
        Rigid::new(g, g * (self.cnc_capture - self.cnc_origin))
    }

    /// Grid → camera at the capture position.
    pub fn cw(&self) -> Rigid {
        self.nc.inverse().compose(&self.wn().inverse())
    }

    /// The two CNC readings and the axis map as the API's machine readings.
    pub fn machine(&self) -> MachineReadings {
        MachineReadings {
            cnc_origin: self.cnc_origin.into(),
            cnc_capture: self.cnc_capture.into(),
            grid_to_machine: Some(self.grid_to_machine.into()),
        }
    }
}

impl TorchRig {
    /// The rig's true camera and its true pose on the torch: the reference for measuring
    /// synthetic scenes.
    pub fn truth(&self) -> super::RigTruth {
        super::rig_truth(
            "virtual-torch",
            "virtual torch camera",
            &self.camera,
            (self.width, self.height),
            &self.cw(),
            self.machine(),
        )
    }
}
