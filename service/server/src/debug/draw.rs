//! Conversions from the service's geometry and images to Rerun archetypes, in one place.
//! Owns colours, units and the image encoding choice; logs nothing and decides no entity paths.

use nalgebra::{Matrix3, Vector3};
use opencv::core::{Mat, CV_16UC1, CV_8UC1};
use opencv::prelude::*;
use rerun::datatypes::Rgba32;
use rerun::{Color, EncodedImage, Image, LineStrips2D, Pinhole, Points2D, Points3D, Transform3D};
use weldvision_api::Model;

use weldvision_vision::decode::ImageFormat;
use weldvision_vision::width::coarse::WindowImages;

const fn rgb(r: u8, g: u8, b: u8) -> Color {
    Color(Rgba32::from_rgb(r, g, b))
}

pub const GREEN: Color = rgb(40, 220, 80);
pub const RED: Color = rgb(235, 60, 50);
pub const GREY: Color = rgb(150, 150, 150);
pub const YELLOW: Color = rgb(250, 210, 40);
pub const CYAN: Color = rgb(40, 200, 230);
/// The two bead edges, in seed order.
pub const EDGE: [Color; 2] = [rgb(255, 120, 40), rgb(60, 140, 255)];

/// x_parent = R · x_child + t as a Rerun transform of the child entity.
pub fn transform(r: &Matrix3<f64>, t: &Vector3<f64>) -> Transform3D {
    // Rerun's Mat3x3 is column-major: columns of R.
    let cols = [0, 1, 2].map(|c| [0, 1, 2].map(|row| r[(row, c)] as f32));
    Transform3D::from_translation_mat3x3([t.x as f32, t.y as f32, t.z as f32], cols)
}

/// The camera matrix of a model as a pinhole (OpenCV's right-down-forward axes, Rerun's default).
pub fn pinhole(model: &Model, image_plane_mm: f32) -> Pinhole {
    let k = model.k;
    let cols = [0, 1, 2].map(|c| [0, 1, 2].map(|row| k[row][c] as f32));
    Pinhole::new(cols)
        .with_resolution([
            model.image_size.width as f32,
            model.image_size.height as f32,
        ])
        .with_image_plane_distance(image_plane_mm)
}

/// A frame as received: PNG and JPEG are logged as they came (no re-encoding); anything else
/// from its decoded grey pixels.
pub enum FrameImage {
    Encoded(EncodedImage),
    Raw(Image),
}

pub fn frame_image(bytes: &[u8], grey: Option<&Mat>) -> Option<FrameImage> {
    match ImageFormat::sniff(bytes) {
        Some(ImageFormat::Png) | Some(ImageFormat::Jpeg) => Some(FrameImage::Encoded(
            EncodedImage::from_file_contents(bytes.to_vec()),
        )),
        _ => grey.and_then(grey_image).map(FrameImage::Raw),
    }
}

/// An 8-bit or 16-bit grey Mat as a Rerun image (other types are not drawn).
pub fn grey_image(m: &Mat) -> Option<Image> {
    if !(m.typ() == CV_8UC1 || m.typ() == CV_16UC1) || m.empty() {
        return None;
    }
    let owned;
    let m = if m.is_continuous() {
        m
    } else {
        owned = m.try_clone().ok()?;
        &owned
    };
    let size = [m.cols() as u32, m.rows() as u32];
    if m.typ() == CV_16UC1 {
        let px = m.data_typed::<u16>().ok()?;
        return Some(Image::from_elements(px, size, rerun::ColorModel::L));
    }
    let bytes = m.data_bytes().ok()?.to_vec();
    Some(Image::from_l8(bytes, size))
}

pub fn points2(points: &[[f64; 2]]) -> Points2D {
    Points2D::new(points.iter().map(|p| [p[0] as f32, p[1] as f32]))
}

pub fn points3(points: &[[f64; 3]]) -> Points3D {
    Points3D::new(
        points
            .iter()
            .map(|p| [p[0] as f32, p[1] as f32, p[2] as f32]),
    )
}

pub fn segments(lines: &[[[f64; 2]; 2]]) -> LineStrips2D {
    LineStrips2D::new(lines.iter().map(|l| {
        vec![
            [l[0][0] as f32, l[0][1] as f32],
            [l[1][0] as f32, l[1][1] as f32],
        ]
    }))
}

/// A square of side `2·half` on the plane n·x = d, centred on the point nearest the origin.
pub fn plane_outline(n: [f64; 3], d: f64, half: f64) -> Vec<[f32; 3]> {
    let n = Vector3::from(n)
        .try_normalize(1e-12)
        .unwrap_or(Vector3::z());
    square(&(n * d), &n, half)
}

/// A closed square of half-side `half` centred at `c` in the plane through it with normal `n`
/// (unit).
pub fn square(c: &Vector3<f64>, n: &Vector3<f64>, half: f64) -> Vec<[f32; 3]> {
    let u = n
        .cross(&Vector3::x())
        .try_normalize(1e-6)
        .unwrap_or_else(|| n.cross(&Vector3::y()).normalize());
    let v = n.cross(&u);
    [
        (-1.0, -1.0),
        (1.0, -1.0),
        (1.0, 1.0),
        (-1.0, 1.0),
        (-1.0, -1.0),
    ]
    .iter()
    .map(|(a, b)| {
        let p = c + u * (a * half) + v * (b * half);
        [p.x as f32, p.y as f32, p.z as f32]
    })
    .collect()
}

pub fn matrix(rows: &[[f64; 3]; 3]) -> Matrix3<f64> {
    Matrix3::from_fn(|r, c| rows[r][c])
}

/// The windows' filtered images side by side over their edge maps: one image, one log call.
pub fn window_mosaic(windows: &[WindowImages]) -> Option<Image> {
    mosaic(windows).map(|(px, w, h)| Image::from_l8(px, [w, h]))
}

/// [`window_mosaic`]'s pixels, width and height.
fn mosaic(windows: &[WindowImages]) -> Option<(Vec<u8>, u32, u32)> {
    const GAP: usize = 2;
    if windows.is_empty() {
        return None;
    }
    let w: usize = windows
        .iter()
        .map(|x| x.filtered.width as usize)
        .sum::<usize>()
        + GAP * (windows.len() - 1);
    let row_h = windows
        .iter()
        .map(|x| x.filtered.height.max(x.edges.height) as usize)
        .max()?;
    let h = row_h * 2 + GAP;
    let mut out = vec![0u8; w * h];
    let mut x0 = 0;
    for win in windows {
        for (patch, y0) in [(&win.filtered, 0), (&win.edges, row_h + GAP)] {
            let pw = patch.width as usize;
            for (r, row) in patch.pixels.chunks_exact(pw.max(1)).enumerate() {
                let at = (y0 + r) * w + x0;
                if let Some(dst) = out.get_mut(at..at + row.len()) {
                    dst.copy_from_slice(row);
                }
            }
        }
        x0 += win.filtered.width as usize + GAP;
    }
    Some((out, w as u32, h as u32))
}

#[cfg(test)]
mod tests {
    use super::*;
    use weldvision_vision::width::coarse::GreyPatch;

    fn patch(w: u32, h: u32, v: u8) -> GreyPatch {
        GreyPatch {
            width: w,
            height: h,
            pixels: vec![v; (w * h) as usize],
        }
    }

    #[test]
    fn the_mosaic_puts_filtered_windows_over_their_edge_maps() {
        let win = |w, h, f, e| WindowImages {
            window: [0, 0, 2 * w as i32, 2 * h as i32],
            scale: 2,
            filtered: patch(w, h, f),
            edges: patch(w, h, e),
        };
        assert!(window_mosaic(&[]).is_none());
        let (px, w, h) = mosaic(&[win(4, 3, 10, 255), win(5, 2, 20, 128)]).unwrap();
        let (w, h) = (w as usize, h as usize);
        assert_eq!((w, h), (4 + 2 + 5, 3 * 2 + 2));
        let at = |x: usize, y: usize| px[y * w + x];
        assert_eq!(at(0, 0), 10, "window 1 filtered, top left");
        assert_eq!(at(3, 5), 255, "window 1 edges, bottom row");
        assert_eq!(at(6, 1), 20, "window 2 filtered, right of the gap");
        assert_eq!(at(6, 2), 0, "window 2 is shorter: padding");
        assert_eq!(at(10, 6), 128, "window 2 edges");
        assert_eq!(at(4, 0), 0, "the gap");
    }
}
