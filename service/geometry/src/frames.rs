//! The frames of API.md and the PAW paper (eqs. 10–15): grid W, nozzle N, camera C, machine axes.
//! Owns grid_to_machine axis maps and the composition T_CN = T_CW · T_WN, T_NC = T_CN⁻¹; pure maths.

use nalgebra::{Matrix3, Vector3};

use super::rigid::Rigid;

/// How grid X and Y lie along the machine axes, e.g. `x,y` or `x,-y`; grid Z = X × Y.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AxisMap {
    /// Columns: grid X, Y, Z expressed in machine axes (grid → machine).
    grid_in_machine: Matrix3<f64>,
}

fn axis(name: &str) -> Option<Vector3<f64>> {
    let (sign, letter) = match name.trim().strip_prefix('-') {
        Some(rest) => (-1.0, rest),
        None => (1.0, name.trim().trim_start_matches('+')),
    };
    let v = match letter {
        "x" | "X" => Vector3::x(),
        "y" | "Y" => Vector3::y(),
        "z" | "Z" => Vector3::z(),
        _ => return None,
    };
    Some(v * sign)
}

impl AxisMap {
    /// Parses two signed machine axis names for grid X and grid Y.
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = || {
            format!(
                "grid_to_machine {text:?} must be two signed machine axes for grid X and Y, such as \"x,y\" or \"x,-y\""
            )
        };
        let (a, b) = text.split_once(',').ok_or_else(bad)?;
        let gx = axis(a).ok_or_else(bad)?;
        let gy = axis(b).ok_or_else(bad)?;
        if gx.dot(&gy) != 0.0 {
            return Err(format!(
                "grid_to_machine {text:?} puts grid X and Y on the same machine axis; name two different axes"
            ));
        }
        Ok(Self {
            grid_in_machine: Matrix3::from_columns(&[gx, gy, gx.cross(&gy)]),
        })
    }

    /// The PAW paper's layout: the grid square to the machine, `x,y`.
    pub fn identity() -> Self {
        Self {
            grid_in_machine: Matrix3::identity(),
        }
    }

    /// G: a vector in machine axes → the same vector in grid axes.
    pub fn machine_to_grid(&self) -> Matrix3<f64> {
        self.grid_in_machine.transpose()
    }

    /// Gᵀ: a vector in grid axes → the same vector in machine axes (columns: grid X, Y, Z in
    /// machine axes).
    pub fn grid_to_machine(&self) -> Matrix3<f64> {
        self.grid_in_machine
    }
}

/// The camera on the tool, from the grid pose in one view and two machine readings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolPose {
    /// Grid → camera (x_C = R_CW · x_W + t_CW), from the extrinsic view.
    pub cw: Rigid,
    /// Nozzle → grid (x_W = R_WN · x_N + t_WN): t_WN is where the tip was, in grid axes.
    pub wn: Rigid,
    /// Nozzle → camera, T_CN = T_CW · T_WN (eq. 13).
    pub cn: Rigid,
    /// Camera → nozzle, T_NC = T_CN⁻¹ (eqs. 14–15); t_NC is the camera centre in the nozzle frame.
    pub nc: Rigid,
}

impl ToolPose {
    /// `cnc_origin`: the reading with the tip at the grid origin; `cnc_capture`: the reading
    /// when the view was taken. t_WN = G · (capture − origin); the nozzle axes are the machine
    /// axes, so R_WN = G.
    pub fn new(
        cw: Rigid,
        cnc_origin: Vector3<f64>,
        cnc_capture: Vector3<f64>,
        map: &AxisMap,
    ) -> Self {
        let g = map.machine_to_grid();
        let wn = Rigid::new(g, g * (cnc_capture - cnc_origin));
        let cn = cw.compose(&wn);
        Self {
            cw,
            wn,
            cn,
            nc: cn.inverse(),
        }
    }

    /// The work surface (grid plane Z_W = 0) in the nozzle frame, as (n, d) with n·x = d and
    /// n pointing like grid Z (away from the camera, into the surface).
    pub fn work_plane_in_nozzle(&self) -> (Vector3<f64>, f64) {
        let nw = self.wn.inverse();
        let n = nw.r * Vector3::z();
        let p = nw.t; // the grid origin in the nozzle frame
        (n, n.dot(&p))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The PAW paper's worked example, eqs. 25–29.
    fn paw() -> ToolPose {
        let r = Matrix3::new(
            0.9989, 0.0135, -0.0446, 0.0018, 0.9450, 0.3270, 0.0466, -0.3268, 0.9440,
        );
        let cw = Rigid::new(r, Vector3::new(-6.46, -2.73, 219.71));
        ToolPose::new(
            cw,
            Vector3::new(180.29, 257.68, 247.33),
            Vector3::new(198.49, 266.65, 244.44),
            &AxisMap::identity(),
        )
    }

    #[test]
    fn the_paw_papers_camera_sits_where_design_md_says() {
        let p = paw();
        assert!((p.wn.t - Vector3::new(18.20, 8.97, -2.89)).norm() < 1e-9);
        let t = p.nc.t;
        assert!(
            (t - Vector3::new(-21.98, 65.50, -203.91)).norm() < 0.02,
            "t_NC = {t}"
        );
        // R_NC is the transpose of R_CW (eq. 30 as printed is not).
        assert!((p.nc.r - p.cw.r.transpose()).norm() < 1e-12);
    }

    #[test]
    fn axis_maps_parse_and_refuse_nonsense() {
        let m = AxisMap::parse("x,-y").unwrap();
        assert_eq!(
            m.grid_to_machine() * Vector3::z(),
            -Vector3::z(),
            "grid Z maps to machine −Z"
        );
        assert_eq!(
            m.machine_to_grid() * Vector3::new(1.0, 2.0, 3.0),
            Vector3::new(1.0, -2.0, -3.0)
        );
        assert!(AxisMap::parse("x,x").is_err());
        assert!(AxisMap::parse("x").is_err());
        assert!(AxisMap::parse("x,w").is_err());
        assert_eq!(
            AxisMap::parse(" +y , x ").unwrap().grid_to_machine() * Vector3::x(),
            Vector3::y()
        );
    }

    #[test]
    fn the_work_plane_holds_the_grid_origin_and_faces_grid_z() {
        let p = paw();
        let (n, d) = p.work_plane_in_nozzle();
        let origin_in_nozzle = p.wn.inverse().t;
        assert!((n.dot(&origin_in_nozzle) - d).abs() < 1e-12);
        assert!((n - Vector3::z()).norm() < 1e-12);
        assert!(
            (d - 2.89).abs() < 1e-9,
            "the surface is 2.89 mm below… along +Z of the tip: {d}"
        );
    }
}
