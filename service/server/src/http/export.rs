//! Model exports other tools read: OpenCV FileStorage YAML and ROS camera_info YAML.
//! Owns the text formats only; the numbers come from the stored model unchanged.

use weldvision_api::Model;

fn list(values: impl IntoIterator<Item = f64>) -> String {
    values
        .into_iter()
        .map(|v| format!("{v:.17e}"))
        .collect::<Vec<_>>()
        .join(", ")
}

fn opencv_matrix(
    name: &str,
    rows: usize,
    cols: usize,
    data: impl IntoIterator<Item = f64>,
) -> String {
    format!(
        "{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {} ]\n",
        list(data)
    )
}

fn quoted(s: &str) -> String {
    serde_json::to_string(s).unwrap_or_else(|_| "\"\"".into())
}

/// OpenCV `FileStorage` YAML, readable by `cv::FileStorage` / `cv2.FileStorage`.
pub fn opencv_yaml(m: &Model) -> String {
    let mut s = String::from("%YAML:1.0\n---\n");
    s += &format!(
        "model_id: {}\nname: {}\nrevision: {}\ncreated_at: {}\n",
        quoted(&m.id),
        quoted(&m.name),
        m.revision,
        quoted(&m.created_at)
    );
    s += &format!(
        "image_width: {}\nimage_height: {}\n",
        m.image_size.width, m.image_size.height
    );
    s += &opencv_matrix("camera_matrix", 3, 3, m.k.iter().flatten().copied());
    s += &opencv_matrix(
        "distortion_coefficients",
        1,
        m.dist.len(),
        m.dist.iter().copied(),
    );
    if let Some(rms) = m.rms_px {
        s += &format!("avg_reprojection_error: {rms:.17e}\n");
    }
    if let Some(p) = &m.pose {
        s += "# The camera on the tool: x_C = R_cw x_W + t_cw; camera centre t_nc in the nozzle frame (mm).\n";
        s += &opencv_matrix("R_cw", 3, 3, p.R_cw.iter().flatten().copied());
        s += &opencv_matrix("t_cw", 3, 1, p.t_cw);
        s += &opencv_matrix("t_wn", 3, 1, p.t_wn);
        s += &opencv_matrix("R_nc", 3, 3, p.R_nc.iter().flatten().copied());
        s += &opencv_matrix("t_nc", 3, 1, p.t_nc);
        if let Some(g) = &p.machine.grid_to_machine {
            s += &format!("grid_to_machine: {}\n", quoted(g));
        }
    }
    if let Some(he) = &m.hand_eye {
        let (what, t) = match (&he.camera_in_flange, &he.camera_in_base) {
            (Some(t), _) => ("camera_in_flange", t),
            (None, Some(t)) => ("camera_in_base", t),
            _ => return s,
        };
        s += &format!("# Hand-eye: x_parent = R x_camera + t (mm), {what}.\n");
        s += &opencv_matrix(&format!("{what}_R"), 3, 3, t.r.iter().flatten().copied());
        s += &opencv_matrix(&format!("{what}_t"), 3, 1, t.t_mm);
    }
    s
}

/// ROS `camera_info` YAML (camera_calibration_parsers format).
pub fn ros_yaml(m: &Model) -> String {
    let k = m.k;
    let model = if m.dist.len() > 5 {
        "rational_polynomial"
    } else {
        "plumb_bob"
    };
    let mut d = m.dist.clone();
    if d.len() < 5 {
        d.resize(5, 0.0);
    }
    let p = [
        k[0][0], k[0][1], k[0][2], 0.0, k[1][0], k[1][1], k[1][2], 0.0, 0.0, 0.0, 1.0, 0.0,
    ];
    let mut text = format!(
        "image_width: {}\nimage_height: {}\ncamera_name: {}\ncamera_matrix:\n  rows: 3\n  cols: 3\n  data: [{}]\n\
         distortion_model: {model}\ndistortion_coefficients:\n  rows: 1\n  cols: {}\n  data: [{}]\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n\
         projection_matrix:\n  rows: 3\n  cols: 4\n  data: [{}]\n",
        m.image_size.width,
        m.image_size.height,
        quoted(&m.name),
        list(k.iter().flatten().copied()),
        d.len(),
        list(d.iter().copied()),
        list(p),
    );
    if let Some(he) = &m.hand_eye {
        let (parent, t) = match (&he.camera_in_flange, &he.camera_in_base) {
            (Some(t), _) => ("flange", t),
            (None, Some(t)) => ("base", t),
            _ => return text,
        };
        // As tf2's static_transform_publisher takes it: metres, quaternion x y z w.
        let r = nalgebra::Matrix3::from_fn(|i, j| t.r[i][j]);
        let q = nalgebra::UnitQuaternion::from_matrix(&r);
        text += &format!(
            "# Hand-eye: the camera in the {parent} frame (x_{parent} = R x_camera + t).\n\
             static_transform:\n  parent_frame: {parent}\n  child_frame: camera\n  translation: [{}]\n  rotation: [{}]\n",
            list(t.t_mm.map(|v| v / 1000.0)),
            list([q.i, q.j, q.k, q.w]),
        );
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{FileStorage, FileStorage_Mode, Mat};
    use opencv::prelude::*;
    use weldvision_api::{ImageSize, ModelSource};

    fn model() -> Model {
        Model {
            revision: 3,
            rms_px: Some(0.964),
            ..Model::new(
                "abc".into(),
                "cell \"7\" camera".into(),
                "2026-12-13T05:00:00Z".into(),
                ModelSource::Imported,
                ImageSize {
                    width: 800,
                    height: 600,
                },
                [[8077.7, 0.0, 399.5], [0.0, 8077.7, 299.5], [0.0, 0.0, 1.0]],
                vec![2.95, 1755.86, 0.0, 0.0, 5.31],
            )
        }
    }

    #[test]
    fn opencv_reads_back_the_exact_numbers() {
        let text = opencv_yaml(&model());
        let fs = FileStorage::new(
            &text,
            FileStorage_Mode::READ as i32 | FileStorage_Mode::MEMORY as i32,
            "",
        )
        .unwrap();
        let k: Mat = fs.get("camera_matrix").unwrap().mat().unwrap();
        assert_eq!(*k.at_2d::<f64>(0, 0).unwrap(), 8077.7);
        assert_eq!(*k.at_2d::<f64>(1, 2).unwrap(), 299.5);
        let d: Mat = fs.get("distortion_coefficients").unwrap().mat().unwrap();
        assert_eq!(*d.at_2d::<f64>(0, 1).unwrap(), 1755.86);
        assert_eq!(fs.get("image_width").unwrap().to_i32().unwrap(), 800);
        assert_eq!(
            fs.get("name").unwrap().to_string().unwrap(),
            "cell \"7\" camera"
        );
    }

    #[test]
    fn ros_export_names_the_model_and_pads_nothing_wrongly() {
        let text = ros_yaml(&model());
        assert!(text.contains("distortion_model: plumb_bob"));
        assert!(text.contains("cols: 5"));
        assert!(text.contains("camera_name: \"cell \\\"7\\\" camera\""));
        let fs = FileStorage::new(
            format!("%YAML:1.0\n---\n{text}").as_str(),
            FileStorage_Mode::READ as i32 | FileStorage_Mode::MEMORY as i32,
            "",
        )
        .unwrap();
        assert_eq!(fs.get("image_height").unwrap().to_i32().unwrap(), 600);
    }
}
